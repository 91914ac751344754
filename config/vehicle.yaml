# Vehicle parameters shared by the plant and the controllers' model (ROS params format).
# Table 1 of the paper, plus the rotor limits the paper does not give (see docs/model.md).
/**:
  ros__parameters:
    vehicle:
      mass: 0.65              # m, kg
      gravity: 9.81           # g, m/s^2
      arm_length: 0.23        # l, m
      thrust_coeff: 3.13e-05  # C_T, N*s^2/rad^2
      drag_coeff: 7.5e-07     # C_D, N*m*s^2/rad^2
      ixx: 7.5e-03            # kg*m^2
      iyy: 7.5e-03            # kg*m^2
      izz: 1.3e-02            # kg*m^2
      rotor_inertia: 6.5e-05  # J_r, kg*m^2
      thrust_to_weight: 2.0   # max total thrust / weight -> max rotor speed ~319 rad/s
      min_rotor_speed: 0.0    # rad/s
      actuator_mode: ideal    # ideal (the paper's idealised model) | rotor_limited
