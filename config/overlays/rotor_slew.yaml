# Overlay: realistic rotors: 30 ms speed lag with an ESC/motor slew limit, and rotor speeds
# clamped with attitude-priority allocation. 5000 rad/s^2: a rotor needs >= 19 ms from hover
# (~226 rad/s) to w_max (~319 rad/s) and >= 64 ms from rest; the 30 ms lag alone would start
# those changes at 3100 and 10600 rad/s^2. Below ~3000 rad/s^2 the laws, which do not model
# the limit, lose the 20 m climb (docs/robustness.md: python -m quad_control.robustness slew).
# Use: --overlay rotor_slew
/**:
  ros__parameters:
    vehicle:
      actuator_mode: rotor_limited
plant_node:
  ros__parameters:
    motor_time_constant: 0.03    # s
    rotor_rate_limit: 5000.0     # rad/s^2
