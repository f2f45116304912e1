# Planner node (mwcv_planner.node). Defaults live in node.py (PARAMS).
/**:
  ros__parameters:
    scenario: two_points_9kmh     # base scenario: vehicle, weights, fields (shipped name or path)
    method: direct                # pmp | direct | dp | ann
    speed_mps: 0.0                # planning speed U [m/s]; 0 = the scenario's
    tf_s: 0.0                     # final time [s]; 0 = the scenario's (a number or free)
    keep_borders: false           # keep the scenario's border repulsors (they are placed for its goal)
    obstacles: [0.0]              # extra obstacles, flat [x, y, sigma, c, ...] in map [m]; [0.0] = none
    lookahead_m: 3.0              # pure-pursuit look-ahead [m]
    goal_tolerance_m: 1.0         # goal reached within this distance [m]
    follow_rate_hz: 20.0          # heading-reference rate while following [Hz]
    odom_timeout_s: 1.0           # pose older than this: no planning, no following [s]
    speed_command_enabled: true   # publish cmd_vel: the plan's speed while following, 0 otherwise
    stop_decel_mps2: 0.3          # deceleration of the speed taper before the goal [m/s^2]
    initial_goal: [0.0]           # [x, y, yaw_deg] planned as soon as a pose arrives; [0.0] = none
    map_frame: map                # frame of plans, goals and obstacles
    plan_reconvert_m: 0.01        # map -> odom moved this far since the plan was converted: convert again [m]
    plan_reconvert_deg: 0.05      # ... or turned this much [deg]
    plan_correction_rate_mps: 0.1 # a correction moves the plan in odom at most this fast, 0 = at once [m/s]
    plan_correction_rate_dps: 1.0 # ... and turns it at most this fast, 0 = at once [deg/s]
    replan_on_obstacles: true     # obstacles on the topic changed while following: replan, warm-started (direct)
    nlp_expand: true              # build the direct NLP expanded at start-up (seconds once; faster solves)
