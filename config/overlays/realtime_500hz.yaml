# Overlay: the real-time configuration (docs/performance.md, Real-time mode): the plant and the
# controller exchange state and input every 2 ms (500 Hz) instead of every 1 ms; the plant
# still integrates at dt = 1 ms (2 RK4 substeps per exchange, input held over both), the
# reference and disturbance follow the exchange period (run_case.sh sets it from the
# controller's). Half the messages per simulated second, so a 2-core machine with the
# recorder keeps its real-time deadlines. Use: --overlay realtime_500hz (bench/soak.py --rt).
/**:
  ros__parameters:
    control_period: 0.002   # s, a whole multiple of the plant's dt
