# Overlay: realistic rotors: 30 ms speed lag with an ESC/motor slew limit, and rotor speeds
# clamped with attitude-priority allocation. With 1500 rad/s^2 a rotor needs >= 62 ms from hover
# (~226 rad/s) to w_max (~319 rad/s); the 30 ms lag alone would start that change at
# 3100 rad/s^2, so the limit binds on large requests. Use: --overlay rotor_slew
/**:
  ros__parameters:
    vehicle:
      actuator_mode: rotor_limited
plant_node:
  ros__parameters:
    motor_time_constant: 0.03    # s
    rotor_rate_limit: 1500.0     # rad/s^2
