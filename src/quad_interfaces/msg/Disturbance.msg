# External disturbance acting on the plant during one exchange period (zero-order hold).
std_msgs/Header header      # stamp: simulation time it applies from; frame_id: "world"
uint64 sequence             # 0, 1, 2, ... per publisher; a gap means a lost message
float64[4] lumped           # paper's Delta: z (m/s^2), then p, q, r angular accelerations (rad/s^2)
float64[3] wind_velocity    # air velocity in world ENU, m/s (the plant applies drag on v - wind)
