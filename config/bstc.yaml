# BSTC gains: Table 2 of the paper (c, lambda, k1, k2, Phi per channel), plus the common
# controller parameters. Units: c, lambda 1/s; k2 m/s^3 (z) or rad/s^3; boundary m/s or rad/s.
bstc_node:
  ros__parameters:
    z: {c: 4.0, lambda: 10.0, k1: 33.0, k2: 5.0, boundary: 0.01}
    phi: {c: 5.0, lambda: 12.0, k1: 8.0, k2: 5.0, boundary: 0.01}
    theta: {c: 8.0, lambda: 18.0, k1: 12.0, k2: 18.0, boundary: 0.01}
    psi: {c: 8.0, lambda: 10.0, k1: 15.0, k2: 18.0, boundary: 0.01}
    control_period: 0.001      # s, forward-Euler step of the internal states
    anti_windup: true          # conditional integration when the actuator model limits U
    tilt_limit: 1.0            # rad, cos(phi)cos(theta) floored at cos(tilt_limit)
