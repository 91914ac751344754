# Case 2 of the paper (Table 4): the references of case 1 held unchanged (z_d = 20 m, the
# attitude sinusoids keep running through the gust), plus
#  - a vertical step gust of 2 m/s at t = 8 s: air velocity (0, 0, -2) m/s (a downdraft: the
#    paper reports a dip). How it acts is the plant's wind_coupling: in the paper profile the
#    vehicle's vertical velocity steps by -2 m/s at t = 8 s (advection, no drag); in the
#    physical profile it acts through the drag on v - wind;
#  - the lumped Delta(t) = sin(t) + 1.5 cos(t + pi/4) added to all four channels
#    (m/s^2 on z, rad/s^2 on p, q, r) for the whole run.
reference_node:
  ros__parameters:
    reference:
      shape: climb
      initial: [0.0, 0.0, 0.0, 0.0]
      final: [20.0, 0.0, 0.0, 0.0]
      step_time: 0.0
      attitude_amplitude: [0.15, 0.1, 0.2]
      attitude_frequency: [0.8, 0.6, 0.4]
      attitude_envelope: 1.0
disturbance_node:
  ros__parameters:
    gust:
      start_time: 8.0                        # s
      velocity: [0.0, 0.0, -2.0]             # world ENU, m/s
    lumped:
      a: 1.0                                 # sin amplitude
      b: 1.5                                 # cos amplitude
      omega: 1.0                             # rad/s
      phase: 0.7853981633974483              # pi/4
      channels: [1.0, 1.0, 1.0, 1.0]         # z, phi, theta, psi
plant_node:
  ros__parameters:
    duration: 20.0
    initial_position: [0.0, 0.0, 0.0]
    initial_euler: [0.0, 0.0, 0.0]
