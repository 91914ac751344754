# Plant integrator, motor lag, air drag and wind coupling (ROS params format). Vehicle data:
# vehicle.yaml. These are the paper's model: no drag, no lag, no delay; the air velocity of a
# gust changes the vehicle's velocity directly (wind_coupling advection, docs/model.md).
# A plant profile (config/profiles/*.yaml, e.g. physical) comes after this file.
plant_node:
  ros__parameters:
    dt: 0.001                             # RK4 step, s (read-only)
    motor_time_constant: 0.0              # rotor speed lag, s (0 = none, the paper's model)
    rotor_rate_limit: 0.0                 # |rotor acceleration| limit, rad/s^2 (0 = none; needs a lag)
    input_delay: 0.0                      # control-loop delay of U, s (multiple of the control period)
    input_drop_probability: 0.0           # chance a period's U request is lost (zero-order hold; testing)
    input_drop_seed: 0                    # seed of the loss draws
    wind_coupling: advection              # advection | drag (how the air velocity acts)
    drag_linear: [0.0, 0.0, 0.0]          # N*s/m per world axis on v - wind (paper: none)
    drag_quadratic: [0.0, 0.0, 0.0]       # N*s^2/m^2 per world axis on |v - wind|(v - wind)
    duration: 20.0                        # s
    initial_position: [0.0, 0.0, 0.0]     # world ENU, m
    initial_euler: [0.0, 0.0, 0.0]        # roll, pitch, yaw, rad
