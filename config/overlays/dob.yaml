# Overlay: disturbance observer on (src/quad_control/quad_control/core/observer.py,
# docs/observer.md) for every controller: d_hat of each channel is subtracted from the law's
# acceleration. Bandwidth L per channel z, phi, theta, psi (1/s). Use: --overlay dob
bstc_node:
  ros__parameters:
    observer:
      enabled: true
      bandwidth: [20.0, 20.0, 20.0, 20.0]
bsmc_node:
  ros__parameters:
    observer:
      enabled: true
      bandwidth: [20.0, 20.0, 20.0, 20.0]
pid_node:
  ros__parameters:
    observer:
      enabled: true
      bandwidth: [20.0, 20.0, 20.0, 20.0]
