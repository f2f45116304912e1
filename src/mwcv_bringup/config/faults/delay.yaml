# Delayed messages (mwcv up GRAPH --faults delay): each message on the topic stamped in the window
# is held for delay_s (of the relay's clock: sim time under use_sim_time; resolution: the /clock
# period, 10 ms with the plant's defaults) with `probability`; stamps are kept, so the consumer
# sees old data arrive late (the fusion node uses it if it is within its latency_window_s).
seed: 0
faults:
  - kind: delay
    topic: /gps/fix
    delay_s: 0.3                # (0, 60] [s]
    probability: 0.5            # per message, in [0, 1], default 1
    start_s: 0.0                # [s]
    # end_s: null               # until the end
