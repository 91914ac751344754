# Overlay: disturbance observer on (src/quad_control/quad_control/core/observer.py,
# docs/observer.md) for every controller: d_hat of each channel is subtracted from the law's
# acceleration. Bandwidth L per channel z, phi, theta, psi (1/s). Use: --overlay dob
# (a /** section: every law's node reads observer.*, the other nodes do not declare it).
/**:
  ros__parameters:
    observer:
      enabled: true
      bandwidth: [20.0, 20.0, 20.0, 20.0]
