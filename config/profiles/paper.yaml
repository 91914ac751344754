# Plant profile "paper" (the default): exactly the paper's model, i.e. config/vehicle.yaml
# (Table 1, ideal actuators: any U1..U4) and config/plant.yaml as they are: no air drag, no
# motor lag, no loop delay, and the case-2 gust as a 2 m/s step of the vertical velocity
# (wind_coupling advection). The plant keys are repeated here so that a profile names every
# value that tells it from the other profiles.
plant_node:
  ros__parameters:
    wind_coupling: advection
    drag_linear: [0.0, 0.0, 0.0]
    drag_quadratic: [0.0, 0.0, 0.0]
