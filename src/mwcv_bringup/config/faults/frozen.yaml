# A frozen sensor (mwcv up GRAPH --faults frozen): from start_s to end_s every message on the
# topic is replaced by the last one that passed before. With restamp: false (default) the copy
# is verbatim, stamp included, so consumers see the data age (the heading controllers then hold
# a zero command, status HOLD_STALE, after their stale_timeout_s); restamp: true writes the new
# message's stamp into the old payload: a stuck value that looks fresh.
seed: 0
faults:
  - kind: freeze
    topic: /odometry/local      # the heading controllers' input (REP-105 odom)
    start_s: 10.0               # [s]
    end_s: 13.0                 # [s]
    restamp: false
