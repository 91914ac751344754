# The paper's virtual inputs U1..U4 for one control step.
std_msgs/Header header      # stamp: stamp of the QuadState this input answers; frame_id: "base_link"
uint64 sequence             # 0, 1, 2, ... per publisher; a gap means a lost message
float64 u1                  # collective thrust along body z, N
float64 u2                  # roll torque about body x, N*m
float64 u3                  # pitch torque about body y, N*m
float64 u4                  # yaw torque about body z, N*m
string controller           # name of the law that produced it: one of the law registry, or the user's own
bool saturated              # true when the actuator model limited the requested input
