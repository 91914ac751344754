# Desired altitude and attitude with their first and second time derivatives.
std_msgs/Header header      # stamp: simulation time the reference is for; frame_id: "world"
uint64 sequence             # 0, 1, 2, ... per publisher; a gap means a lost message
float64 z                   # desired altitude (world ENU z), m
float64 z_dot               # m/s
float64 z_ddot              # m/s^2
float64 phi                 # desired roll, rad
float64 phi_dot             # rad/s
float64 phi_ddot            # rad/s^2
float64 theta               # desired pitch, rad
float64 theta_dot           # rad/s
float64 theta_ddot          # rad/s^2
float64 psi                 # desired yaw, rad
float64 psi_dot             # rad/s
float64 psi_ddot            # rad/s^2
