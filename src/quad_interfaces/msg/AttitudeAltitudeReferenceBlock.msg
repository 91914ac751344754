# A block of consecutive AttitudeAltitudeReference samples on the control grid (interface
# version 2, docs/interfaces.md): reference_node with output block publishes one per
# lookahead steps instead of one message per step.
uint32 CAPACITY=50          # most samples one block carries
std_msgs/Header header      # stamp: simulation time of sample 0; frame_id: "world"
uint64 sequence             # grid step of sample 0: sample i is step sequence + i (the sequence a per-step AttitudeAltitudeReference carries)
int64 period_ns             # time between two samples (the control period), ns; sample i is stamped header.stamp + i * period_ns
uint32 count                # samples carried, 1..CAPACITY; rows count..CAPACITY-1 are zero
float64[600] samples        # row i (12 values) = sample i: z, z_dot, z_ddot, phi, phi_dot, phi_ddot, theta, theta_dot, theta_ddot, psi, psi_dot, psi_ddot (m, m/s, m/s^2, rad, rad/s, rad/s^2)
