# Every fault kind in one run (mwcv up mission --faults combined), in separate windows so each
# effect can be told apart in the bag. Keys of each kind: the single-kind files beside this one.
# Times: sim seconds under use_sim_time; windows closed [start_s, end_s].
seed: 7
faults:
  # IMU spikes and NaN samples between 5 s and 10 s
  - {kind: spike, topic: /imu/data, start_s: 5.0, end_s: 10.0, probability: 0.02, magnitude: 2.0}
  - {kind: nan, topic: /imu/data, start_s: 5.0, end_s: 10.0, probability: 0.05}
  # the heading controllers' input frozen, then dropped
  - {kind: freeze, topic: /odometry/local, start_s: 12.0, end_s: 13.0}
  - {kind: drop, topic: /odometry/local, start_s: 14.0, end_s: 15.0}
  # the GNSS receiver silent for 8 s, then fixes arrive 0.2 s late
  - {kind: gnss_outage, start_s: 18.0, end_s: 26.0}
  - {kind: delay, topic: /gps/fix, start_s: 26.0, end_s: 40.0, delay_s: 0.2}
  # satellites: all, 3 (no fix) from 45 s to 55 s, all again
  - {kind: satellites, times_s: [0.0, 45.0, 55.0], counts: [-1, 3, -1]}
  # the respawnable heading controllers killed at 60 s (restarted by the orchestrator)
  - {kind: kill, node: heading_ctrl, at_s: 60.0}
