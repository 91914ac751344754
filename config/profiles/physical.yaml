# Plant profile "physical": what a real 0.65 kg, 0.23 m-arm (F450-class, 10-inch props)
# quadrotor adds to the paper's model (none of it is in the paper; docs/model.md derives the
# numbers): air drag on v - wind, the gust acting through that drag, and rotors limited to
# thrust-to-weight 2 with attitude-priority allocation and anti-windup in the controllers.
# --actuators ideal (overlay ideal_actuators) keeps the drag and lifts the rotor limits.
/**:
  ros__parameters:
    vehicle:
      actuator_mode: rotor_limited
plant_node:
  ros__parameters:
    wind_coupling: drag
    drag_linear: [0.22, 0.22, 0.47]       # N*s/m per world axis on v - wind
    drag_quadratic: [0.009, 0.009, 0.037] # N*s^2/m^2 per world axis on |v - wind|(v - wind)
