# Overlay: the plant is 20 % heavier with 20 % more inertia than the controllers' model
# (vehicle.yaml keeps the nominal values for the controller nodes; the plant_node section
# overrides them; same motors, so its thrust-to-weight drops to 2 / 1.2 = 1.67).
# Use: --overlay mass_mismatch
plant_node:
  ros__parameters:
    vehicle:
      mass: 0.78                # kg (0.65 x 1.2)
      ixx: 0.009                # kg*m^2 (x 1.2)
      iyy: 0.009
      izz: 0.0156
      thrust_to_weight: 1.6666666666666667   # same rotor limit as the nominal vehicle
