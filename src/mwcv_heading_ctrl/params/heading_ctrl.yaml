# Four-wheel heading controller (mwcv_heading_ctrl.node). Defaults live in node.py (PARAMS).
/**:
  ros__parameters:
    controller: pid               # pid | fuzzy | hinf_published | hinf_synth | alloc | mpc
    rate_hz: 100.0                # control rate [Hz] (hinf_*: the loop needs > 245 Hz, use 500)
    compute_on: odometry          # odometry: a command per new heading, timer = stale watchdog | timer
    actuator_limit: 3.0           # per-wheel command clip [plant input unit]
    # pid (Table 8-1)
    kp: [-2.672, 0.0801, 1.626, 1.268]      # R1 R2 L1 L2 [unit/deg]
    ki: [-4.449, 0.016, 1.488, 1.129]       # integral *gain* (parallel form) [unit/(deg s)]
    kd: [-0.0515, -0.945, -0.031, -0.066]   # [unit s/deg]
    derivative_filter_s: 0.2      # derivative low-pass time constant [s]
    pid_b: 1.0                    # setpoint weight of P (2-DOF PID): u = Kp (b r - y) + ...
    pid_c: 1.0                    # setpoint weight of D, 0 = derivative on the measurement (step settles 6 s, not 0.2 s)
    # fuzzy (Sec. 8.2): breakpoints and rules in a design YAML
    fuzzy_design: ""              # path; "" = mwcv_heading_ctrl/designs/fuzzy.yaml
    # hinf_published (eq. 9-7..9-13) / hinf_synth (mixsyn from eq. 9-6..9-12, W_u = 1)
    hinf_reduce_above_radps: 5000.0   # residualise controller poles faster than this [rad/s]
    hinf_discretization: tustin   # tustin | zoh
    # alloc (beyond the thesis): virtual PI + min-max allocation, |u| <= limit by construction
    alloc_kp: 15.0                # virtual proportional gain [deg/deg]
    alloc_ki: 15.0                # virtual integral gain [1/s]
    alloc_kd: 0.0                 # virtual derivative gain, on the measurement [s]
    alloc_derivative_filter_s: 0.05   # [s]
    alloc_method: minmax          # minmax | pinv (least squares + saturation redistribution)
    alloc_r2_lag_s: 2.0           # first-order lag on R2's share (right-half-plane zero) [s]
    # mpc (beyond the thesis, issue 21): linear MPC on the ch.7 model, OSQP; alloc above is its fallback
    mpc_horizon_steps: 20         # prediction horizon [samples] (terminal cost: the infinite-horizon LQR's)
    mpc_q: 1.0                    # weight of the squared heading error [1/deg^2]
    mpc_r: 0.001                  # weight of the squared command deviation from the held target [1/unit^2]
    mpc_s: 0.05                   # weight of the squared command change per sample [1/unit^2]
    mpc_rate_limit: 0.0           # command rate limit per wheel [unit/s], 0 = none
    mpc_sigma_u: 0.05             # observer: input noise per wheel [unit]
    mpc_sigma_d: 0.05             # observer: output-disturbance random walk per sample [deg]
    mpc_sigma_y: 0.5              # observer: heading measurement noise [deg] (the fused heading: ~0.5)
    mpc_time_budget_s: 0.005      # a slower (or failed) solve gives alloc's command for that step [s]
    mpc_max_iter: 1000            # OSQP iteration cap
    mpc_eps: 0.0001               # OSQP absolute / relative tolerance
    # processor-in-the-loop analogue (the thesis's integer serial link); 0 = off
    quantize_heading_deg: 0.0     # [deg]
    quantize_command: 0.0         # [plant input unit]
    stale_timeout_s: 0.2          # heading older than this -> hold safe (zero) command [s]
    stale_hold_last_s: 0.0        # stale heading: hold the last command this long before zero [s]
    assumed_delay_steps: 1        # transport delay assumed by the stability check [samples]
    map_frame: map                # references in this frame are turned into the measurement's with /tf
    ref_blend_s: 0.2              # a reference jump <= ref_blend_max_deg decays with this time constant, 0 = off [s]
    ref_blend_max_deg: 3.0        # larger jumps are commanded steps, taken at once [deg]
    ref_blend_rate_degps: 1.0e+6  # ... a blended jump decays no faster than this [deg/s] (8: see controllers.md)
    ref_extrapolate_s: 0.1        # carry the reference forward with its yaw_rate_radps this long at most, 0 = hold [s]
    meas_extrapolate_s: 0.0       # carry the measured heading to the control instant with its yaw rate, 0 = off [s]
    predict_max_s: 0.05           # heading overdue: step on it carried (predict_model), this long at most, 0 = off [s]
    predict_after_s: 0.025        # ... once the heading is this old (a sample 1.5 periods late at 100 Hz) [s]
    predict_model: false          # carry it with the ch.7 model driven by the commands published (false: its yaw rate)
    predict_blend_s: 0.1          # the prediction error found when the late heading arrives decays with this [s]
    predict_blend_rate_degps: 1.0e+6 # ... but never faster than this [deg/s]
    predict_blend_max_deg: 3.0    # larger prediction errors are taken at once [deg]
    # /diagnostics (mwcv_msgs_py.health)
    diag_odom_hz: 0.0             # expected odometry/local rate, 0 = staleness only [Hz]
    diag_rate_tolerance: 0.3      # relative band around the expected rate before WARN
    diag_saturated_warn: 0.2      # share of the last second's steps saturated above which WARN
    diag_stale_warn: 0.2          # share of the last second's steps in HOLD_STALE above which WARN
