# The heading loop on the simulated ROMWCV plant (`mwcv up heading_loop`; the default graph is `mission`).
# The plant drives /clock; every other node runs on sim time.
name: heading_loop
description: Four PID wheel controllers track a heading step profile on the identified ch.7 plant
use_sim_time: true
duration_s: 45.0          # sim seconds
ready_timeout_s: 30.0
record: [/clock, /heading_ref, /wheel_cmd, /ground_truth/odom]
progress: {reference: /heading_ref, heading: /ground_truth/odom}
nodes:
  - name: plant
    node: plant
    params_files: [pkg://mwcv_sim/params/plant.yaml]
    # the loop closes on the truth: no sensor emulation needed
    parameters: {publish_clock: true, realtime_factor: 2.0, imu_enabled: false, compass_enabled: false,
                 gnss_enabled: false}
    clock_source: true
    required: true
    ready_topic: /ground_truth/odom
  - name: heading_ctrl
    node: heading_ctrl
    params_files: [pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml]
    # no fusion in this graph: close the loop on the simulator's truth
    remap: {odometry/local: ground_truth/odom}
    required: false
    respawn: true
    ready_topic: /wheel_cmd
  - name: heading_reference
    node: heading_reference
    parameters:
      step_times_s: [0.0, 2.0, 17.0, 32.0]
      step_values_deg: [0.0, 20.0, -15.0, 0.0]
    required: true
    ready_topic: /heading_ref
