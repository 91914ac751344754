# Health counters of plant_node, published every status_period of simulation time and once
# more when the run ends (docs/interfaces.md, docs/reliability.md). Counters are totals since
# step 0 and never decrease. In lockstep every field is a function of the simulation schedule
# only (late_steps, stale_inputs, failsafe_steps and real_time_factor stay 0), so two
# identical lockstep runs give byte-identical messages.
std_msgs/Header header      # stamp: simulation time of the newest published state (the final message: the end of the run, steps * control period); frame_id: "world"
uint64 sequence             # 0, 1, 2, ... per publisher; a gap means a lost message
uint8 MODE_LOCKSTEP=0
uint8 MODE_REALTIME=1
uint8 mode                  # time mode of the plant: MODE_LOCKSTEP (0) or MODE_REALTIME (1)
uint64 steps                # control periods integrated so far, 1 (the simulation time reached is steps * control period)
uint64 late_steps           # real time: periods integrated without a state published for them (a wall tick came late), 1
uint64 stale_inputs         # real time: ticks whose held control input did not answer the last published state, 1
uint64 failsafe_steps       # real time: periods integrated with the failsafe input (held input older than failsafe.input_deadline), 1
uint64 rejected_messages    # control_input and disturbance messages refused (malformed, foreign to the run, non-finite or implausible), both modes, 1
bool in_failsafe            # real time: the failsafe input is applied now (the last integrated period used it)
float64 real_time_factor    # simulated s / wall s since step 0, 1; always 0 in lockstep (keeps bags deterministic)
