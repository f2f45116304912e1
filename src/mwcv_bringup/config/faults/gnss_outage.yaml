# GNSS outage window (mwcv up GRAPH --faults gnss_outage): the receiver goes silent.
# No /gps/fix, /gps/vel or /gnss/raw message stamped in [start_s, end_s] reaches any consumer
# (the plant publishes them on /faults/in/..., the fault_injector node drops them). The fusion
# node dead-reckons on the IMU (mode DEAD_RECKONING after its gnss_timeout_s) and re-converges
# on the first fixes after the window.
# Times: sim seconds (the plant's /clock starts at 0) under use_sim_time, else wall seconds
# since the start. Windows are closed [start_s, end_s]; end_s omitted/null = until the end.
seed: 0                    # seeds the probabilistic faults (none here)
faults:
  - kind: gnss_outage
    start_s: 15.0          # first sim second without GNSS [s]
    end_s: 25.0            # last sim second without GNSS [s]
