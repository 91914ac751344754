# Plant integrator, motor lag and air drag (ROS params format). Vehicle data: vehicle.yaml.
# Drag defaults are estimates for a 0.65 kg, 0.23 m-arm (F450-class, 10-inch props)
# quadrotor; their derivation is in docs/model.md.
plant_node:
  ros__parameters:
    dt: 0.001                             # RK4 step, s (read-only)
    motor_time_constant: 0.0              # rotor speed lag, s (0 = none, the paper's model)
    rotor_rate_limit: 0.0                 # |rotor acceleration| limit, rad/s^2 (0 = none; needs a lag)
    input_delay: 0.0                      # control-loop delay of U, s (multiple of the control period)
    drag_linear: [0.22, 0.22, 0.47]       # N*s/m per world axis on v - wind
    drag_quadratic: [0.009, 0.009, 0.037] # N*s^2/m^2 per world axis on |v - wind|(v - wind)
    duration: 20.0                        # s
    initial_position: [0.0, 0.0, 0.0]     # world ENU, m
    initial_euler: [0.0, 0.0, 0.0]        # roll, pitch, yaw, rad
