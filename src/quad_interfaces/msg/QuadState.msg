# Full rigid-body state of one quadrotor, as the plant integrates it (or as an estimator sees it).
# Frames: world is ENU (z up, REP-103), body is FLU; Euler angles are ZYX (yaw, pitch, roll).
std_msgs/Header header      # stamp: simulation time of this state; frame_id: "world"
uint64 sequence             # 0, 1, 2, ... per publisher; a gap means a lost message
float64[3] position         # x, y, z in world ENU, m
float64[3] velocity         # vx, vy, vz in world ENU, m/s
float64[3] euler            # roll phi, pitch theta, yaw psi, rad
float64[3] euler_rates      # d/dt of (phi, theta, psi), rad/s
float64[3] body_rates       # p, q, r about body x, y, z (FLU), rad/s
float64[4] rotor_speeds     # w1..w4, rad/s (plus layout: 1 front, 2 left, 3 back, 4 right)
