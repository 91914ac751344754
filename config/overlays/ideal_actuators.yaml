# Overlay: ideal actuators (any U1..U4, negative thrust included, as in the paper), for the
# plant and the controllers' actuator model. Lifts the rotor limits of a profile such as
# physical. Use: --overlay ideal_actuators (run_comparison.sh: --actuators ideal)
/**:
  ros__parameters:
    vehicle:
      actuator_mode: ideal
