# Case 1 of the paper (Table 3): climb 0 -> 20 m from rest plus time-varying attitude
# references, no disturbance. The altitude reference is a step at t = 0 (z_d = 20 m from
# t = 0 on, z_d_dot = z_d_ddot = 0: the paper's rise times are step-response figures); the
# attitude references (not given in the paper) fade in from zero value and rate:
#   x_d(t) = A sin(w t) (1 - exp(-t/T)),  A = (0.15, 0.1, 0.2) rad, w = (0.8, 0.6, 0.4) rad/s,
#   T = 1 s, for phi, theta, psi (src/quad_control/quad_control/core/reference.py).
reference_node:
  ros__parameters:
    reference:
      shape: climb
      initial: [0.0, 0.0, 0.0, 0.0]          # z (m), phi, theta, psi (rad) before the step
      final: [20.0, 0.0, 0.0, 0.0]           # from step_time on
      step_time: 0.0                         # s
      attitude_amplitude: [0.15, 0.1, 0.2]   # rad
      attitude_frequency: [0.8, 0.6, 0.4]    # rad/s
      attitude_envelope: 1.0                 # s
# disturbance_node: no component listed, no disturbance (docs/model.md, Disturbances).
plant_node:
  ros__parameters:
    duration: 20.0                           # s
    initial_position: [0.0, 0.0, 0.0]        # world ENU, m (the paper: zero initial conditions)
    initial_euler: [0.0, 0.0, 0.0]           # rad
