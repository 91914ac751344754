# Controller internals for one control step. Channel order in every array: z, phi, theta, psi.
std_msgs/Header header      # stamp: stamp of the QuadState answered; frame_id: "base_link"
uint64 sequence             # 0, 1, 2, ... per publisher; a gap means a lost message
string controller           # name of the law: one of the law registry (python -m quad_control.experiments.laws list)
float64[4] tracking_error   # e = reference - measured: m, rad, rad, rad
float64[4] velocity_error   # backstepping z_j = measured rate - virtual control: m/s, rad/s x3 (PID: error rate)
float64[4] sliding_surface  # s_j = z_j + lambda_j * integral(z_j): m/s, rad/s x3 (PID: 0)
float64[4] surface_integral # integral(z_j) (PID: integral of e): m, rad x3
float64[4] sta_state        # super-twisting v_j (BSTC), 0 for the laws without one: m/s^2, rad/s^2 x3
float64 compute_time_us     # wall time spent computing this step, microseconds
uint8 mode                  # 0 nominal, 1 hold (fallback: the last safe U), 2 hover (fallback: level hover); quad_control.core.safety MODE_NAMES, docs/reliability.md
bool saturated              # the actuator model limited the requested input this step
