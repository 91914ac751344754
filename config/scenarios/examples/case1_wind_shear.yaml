# Case 1 (climb 0 -> 20 m with the attitude sinusoids of case1_climb) through a wind shear:
# horizontal wind growing linearly with altitude, 0.1 (m/s)/m along world x from the ground up
# (2 m/s at 20 m), the position-dependent disturbance component wind_shear
# (src/quad_sim/quad_sim/core/disturbance/components/wind_shear.py). Not one of the paper's
# cases, so it lives outside config/scenarios/*.yaml (the cases every study and script runs);
# copy it there to run it as a case. test/core/test_disturbance.py runs it in-process and
# test/ros/test_nodes.py through disturbance_node.
reference_node:
  ros__parameters:
    reference:
      shape: climb
      initial: [0.0, 0.0, 0.0, 0.0]
      final: [20.0, 0.0, 0.0, 0.0]
      step_time: 0.0
      attitude_amplitude: [0.15, 0.1, 0.2]
      attitude_frequency: [0.8, 0.6, 0.4]
      attitude_envelope: 1.0
disturbance_node:
  ros__parameters:
    wind_shear:
      gradient: [0.1, 0.0]                   # (m/s)/m along world x, y
      base_height: 0.0                       # m, no wind below
plant_node:
  ros__parameters:
    duration: 20.0
    initial_position: [0.0, 0.0, 0.0]
    initial_euler: [0.0, 0.0, 0.0]
