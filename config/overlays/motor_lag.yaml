# Overlay: first-order rotor speed lag (plant only; the controllers do not model it).
# 30 ms is typical of 10-inch props on a 0.65 kg frame. Use: --overlay motor_lag
plant_node:
  ros__parameters:
    motor_time_constant: 0.03   # s
