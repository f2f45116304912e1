# Satellite count schedule (mwcv up GRAPH --faults satellites). Not relayed: it is written into
# the plant's own receiver model, parameters gnss_schedule_times_s / gnss_schedule_counts
# (mwcv_sim/params/plant.yaml), replacing the graph's schedule. Below four satellites the
# simulated receiver has no fix (/gps/fix status -1, no /gps/vel) while /gnss/raw keeps the
# remaining pseudoranges, so a tightly coupled fusion mode can still use them.
seed: 0
faults:
  - kind: satellites
    times_s: [0.0, 20.0, 30.0]   # start time of each entry, strictly increasing, >= 0 [s]
    counts: [-1, 3, -1]          # satellites tracked from that time on: -1 all above the mask, 0 none, n the n highest
