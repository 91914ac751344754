# Overlay: sensor noise and bias on the state every controller measures
# (quad_control.core.noise; seeded by noise.seed, or the Monte Carlo seed).
# Use: --overlay sensor_noise
/**:
  ros__parameters:
    noise:
      position_std: 0.01                 # m
      velocity_std: 0.02                 # m/s
      euler_std: 0.002                   # rad
      rate_std: 0.01                     # rad/s
      position_bias: [0.0, 0.0, 0.0]     # m
      velocity_bias: [0.0, 0.0, 0.0]     # m/s
      euler_bias: [0.002, -0.002, 0.0]   # rad
      rate_bias: [0.0, 0.0, 0.0]         # rad/s
      seed: 0
