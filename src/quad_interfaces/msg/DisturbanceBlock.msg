# A block of consecutive Disturbance samples on the control grid (interface version 2,
# docs/interfaces.md): disturbance_node with output block publishes one per
# lookahead steps (one per state answered for a state-reading component).
uint32 CAPACITY=50          # most samples one block carries
std_msgs/Header header      # stamp: simulation time sample 0 applies from; frame_id: "world"
uint64 sequence             # grid step of sample 0: sample i is step sequence + i (the sequence a per-step Disturbance carries)
int64 period_ns             # time between two samples (the control period), ns; sample i is stamped header.stamp + i * period_ns
uint32 count                # samples carried, 1..CAPACITY; rows count..CAPACITY-1 are zero
float64[350] samples        # row i (7 values) = sample i: lumped Delta z (m/s^2), p, q, r (rad/s^2), then wind velocity x, y, z (world ENU, m/s)
