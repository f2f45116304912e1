# Dropped messages (mwcv up GRAPH --faults drop): each message on the topic stamped in the window
# is dropped with `probability` (1.0: a total outage of that topic).
seed: 0
faults:
  - kind: drop
    topic: /odometry/filtered   # any contract topic with a header
    start_s: 10.0               # [s], default 0
    end_s: 13.0                 # [s], default: until the end
    probability: 1.0            # per message, in [0, 1], default 1
    # producer: fusion          # optional: the graph node whose output is relayed (default: the contract's publisher)
