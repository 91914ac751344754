# Case 1 with a thrust-aware altitude reference (docs/reference_shaping.md): the same
# attitude sinusoids and the same 0 -> 20 m move as case1_climb, but z_d follows a smoothed
# bang-bang plan that the rotor limits allow (shape shaped_climb), instead of a step.
# The reference.shaping.{mass, gravity, max_thrust, drag_*} keys are the planner's vertical
# model, printed from config/vehicle.yaml, plant.yaml and profiles/physical.yaml by
#   python -m quad_control.experiments.shaping_table model
# (test_shaping.py checks they match). Use with --profile physical (rotor limits and drag).
reference_node:
  ros__parameters:
    reference:
      shape: shaped_climb
      initial: [0.0, 0.0, 0.0, 0.0]          # z (m), phi, theta, psi (rad)
      final: [20.0, 0.0, 0.0, 0.0]           # target of the planned climb
      step_time: 0.0                         # s, start of the climb and of the sinusoids
      attitude_amplitude: [0.15, 0.1, 0.2]   # rad
      attitude_frequency: [0.8, 0.6, 0.4]    # rad/s
      attitude_envelope: 1.0                 # s
      shaping:
        mass: 0.65                           # kg
        gravity: 9.81                        # m/s^2
        max_thrust: 12.753000000000002       # N (thrust_to_weight m g)
        drag_linear: 0.47                    # N*s/m
        drag_quadratic: 0.037                # N*s^2/m^2
        thrust_range: [0.1, 0.95]            # planned thrust levels, fractions of T_max
        ramp_time: 0.1                       # s, full slew between the two levels
# disturbance_node: no component listed, no disturbance (docs/model.md, Disturbances).
plant_node:
  ros__parameters:
    duration: 20.0
    initial_position: [0.0, 0.0, 0.0]
    initial_euler: [0.0, 0.0, 0.0]
