# The whole graph as one mission (issue 8): the vehicle stands still while the planner plans
# around an obstacle to a goal, then follows the plan (pure pursuit -> heading reference ->
# four-wheel heading controllers -> simulated plant, speed on /cmd_vel) and stops at the goal;
# controllers and follower use the *fused* pose from the emulated IMU and GNSS, never the
# truth. Satellites drop to 3 for 15 s while driving: the fusion switches to tightly coupled
# pseudorange/rate updates (thesis Sec. 6.2) and back.
#
# Decision (GNSS grade): the obstacle is passed at ~2 sigma of its field, about 2 m, so the
# pose must be good to well under a metre. A standalone receiver's correlated pseudorange error
# (plant.yaml: 1.5 m at zenith, 300 s correlation, the ~3 m bias of thesis Fig. 6-13) would put
# the planned path, made in the estimated frame, metres away from the real one; this mission
# assumes differential corrections (0.3 m correlated, 0.5 m white at zenith). Run the
# standalone case with `mwcv up mission --set plant.gnss_pr_correlated_sigma_m=1.5`.
name: mission
description: Planner + follower + heading controllers + plant with sensors + GPS/INS fusion
use_sim_time: true
duration_s: 70.0
ready_timeout_s: 40.0
record: all
progress: {reference: /heading_ref, heading: /ground_truth/odom, estimate: /odometry/filtered,
           status: /localization/status, planner: /planner/status}
nodes:
  - name: plant
    node: plant
    params_files: [pkg://mwcv_sim/params/plant.yaml]
    parameters:
      publish_clock: true
      realtime_factor: 1.0                 # `mwcv up mission --rate 2` for faster than real time
      speed_mps: 0.0                       # standing still until the planner commands a speed
      speed_command_enabled: true
      gnss_pr_correlated_sigma_m: 0.3      # differential corrections (see the decision above)
      # 8 satellites, then 3 (no fix: the tightly coupled mode takes over) from 25 s to 40 s
      gnss_schedule_times_s: [0.0, 25.0, 40.0]
      gnss_schedule_counts: [8, 3, 8]
      # lockstep (issue 18 aim 4, mwcv_sim/core/lockstep.py): the plant also waits for the fusion's
      # output the controller closes on, so an overloaded machine slows the simulation instead of
      # making the controller's heading stale (also while the planner solves, before tracking)
      lockstep_odometry_topic: odometry/local
    clock_source: true
    required: true
    ready_topic: /ground_truth/odom
  - name: fusion
    node: fusion
    params_files: [pkg://mwcv_localization/params/fusion.yaml]
    parameters:
      datum: "43.9455, -78.8964, 84.0"     # the plant's map origin, so map frames coincide
      mode: switching                      # loose on the GPS KF fix with >= 4 satellites, else tight
      output_rate_hz: 100.0                # the heading loop closes on this output ...
      predict_to_newest_imu: true          # ... carried to the newest IMU sample (no 0.1 s filter lag)
      # the end-of-input flush is for the end of a replayed bag (node default 2 s); in a live graph
      # a loaded machine can stall the sensors for a while, and a flush drops what comes after it
      flush_after_s: 5.0
    required: true
    respawn: false
  - name: heading_ctrl
    node: heading_ctrl
    params_files: [pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml]
    # the limit-aware allocation design: 50 ms of sampled-loop margin with one sample of delay
    # (Table 8-1 PIDs: 17.8 ms), which the fused heading's latency and noise need
    # a fused-heading dropout of up to 0.5 s holds the last steering (zero steering turns the
    # type-0 ch.7 model back to its initial heading); longer ones zero it (node docstring)
    # the goal heading (a 2-8 deg jump of the follower's reference at the goal) blended in at
    # ref_blend_s instead of taken at once: one 3.1-unit command step otherwise (issue 16)
    parameters: {controller: alloc, stale_hold_last_s: 0.5, ref_blend_max_deg: 10.0}
    required: false
    respawn: true
    ready_topic: /wheel_cmd
  - name: planner
    node: planner
    params_files: [pkg://mwcv_planner/params/planner.yaml]
    parameters:
      speed_mps: 1.5
      initial_goal: [70.0, 8.0, 0.0]       # x [m], y [m], yaw [deg] in map
      obstacles: [30.0, 1.0, 2.0, 1.0]     # x, y, sigma, c
      lookahead_m: 4.0
      goal_tolerance_m: 1.0
    required: true
    ready_topic: /planner/status
