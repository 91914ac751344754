# Overlay: realistic actuators. Rotor speeds clamped to [min_rotor_speed, max_rotor_speed]
# (thrust-to-weight 2 by default) with attitude-priority allocation, for the plant and for the
# controllers' actuator model (anti-windup). Use: --overlay rotor_limited
/**:
  ros__parameters:
    vehicle:
      actuator_mode: rotor_limited
