# Overlay: 5 ms control-loop delay (sensing + computation + transport) between the controller's
# request and the actuators, applied in the plant (quad_sim.core.plant). A flight controller on
# an offboard computer over a serial or Wi-Fi link sees 2-20 ms. Use: --overlay loop_delay
plant_node:
  ros__parameters:
    input_delay: 0.005   # s, a whole multiple of the control period
