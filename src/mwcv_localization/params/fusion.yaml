# GPS/INS loosely coupled fusion (mwcv_localization, thesis ch.6). Defaults: the PARAMS table
# in mwcv_localization/core/params.py (this file mirrors it; a test checks). Units in brackets.
# Noise defaults are typical of a consumer MEMS IMU; the thesis gives none.
# Recording-specific overrides: params/walk.yaml, params/comma.yaml.
fusion:
  ros__parameters:
    # --- IMU error model (thesis eq. 6-26): white noise densities, Gauss-Markov biases
    accel_noise_density: 0.003              # accelerometer white noise (velocity random walk) [m/s^2/sqrt(Hz)] (range [1e-06, 10.0]), default 0.003
    gyro_noise_density: 0.0001              # gyro white noise (angle random walk) [rad/s/sqrt(Hz)] (range [1e-08, 1.0]), default 0.0001
    accel_bias_std: 0.02                    # accelerometer bias Gauss-Markov steady-state sigma (eq. 6-26 sigma_f) [m/s^2] (range [1e-08, 10.0]), default 0.02
    accel_bias_tau_s: 1000.0                # accelerometer bias correlation time 1/beta_f [s] (range [1.0, 1000000000.0]), default 1000.0
    gyro_bias_std: 0.0005                   # gyro bias Gauss-Markov steady-state sigma (sigma_omega) [rad/s] (range [1e-10, 1.0]), default 0.0005
    gyro_bias_tau_s: 1000.0                 # gyro bias correlation time 1/beta_omega [s] (range [1.0, 1000000000.0]), default 1000.0
    accel_bias_init_std: 0.15               # initial (turn-on) accelerometer bias sigma [m/s^2] (range [1e-06, 10.0]), default 0.15
    gyro_bias_init_std: 0.01                # initial gyro bias sigma when no static alignment was possible [rad/s] (range [1e-08, 1.0]), default 0.01
    imu_mounting_rpy_deg: [0.0, 0.0, 0.0]   # orientation of imu_link in base_link, ZYX roll pitch yaw (v_base = R v_imu) [deg], default [0.0, 0.0, 0.0]
    imu_noise_source: "max"                 # noise densities used: max = the largest of the parameters, the Imu message covariances and the standstill estimate; parameter = the parameters only, default "max"
    imu_noise_in_motion: true                # with imu_noise_source max: also the in-motion estimate (Hadamard variance of 0.1 s means) for the process noise; off where the body's own motion is not smooth over 0.3 s (a windscreen mount), default true
    imu_spike_gyro_radps: 1.0               # a gyro axis jumping more than this from the last accepted sample is a spike (replaced by that sample, counted) [rad/s] (range [0.01, 10000.0]), default 1.0
    imu_spike_accel_mps2: 20.0              # same for the accelerometer [m/s^2] (range [0.1, 100000.0]), default 20.0
    imu_max_gap_s: 0.5                      # IMU intervals longer than this are counted as gaps (still integrated) [s] (range [0.001, 60.0]), default 0.5
    # --- GNSS measurements
    lever_arm_m: [0.0, 0.0, 0.0]            # GNSS antenna position in base_link (FLU) [m], default [0.0, 0.0, 0.0]
    fix_default_std_h_m: 2.5                # horizontal fix sigma when the NavSatFix covariance is unknown (type 0) [m] (range [0.001, 10000.0]), default 2.5
    fix_default_std_v_m: 5.0                # vertical fix sigma when the covariance is unknown [m] (range [0.001, 10000.0]), default 5.0
    fix_min_std_m: 0.02                     # floor on each fix sigma (no overconfident fixes) [m] (range [0.0001, 100.0]), default 0.02
    use_gnss_velocity: true                 # fuse /gps/vel when present, default true
    vel_default_std_mps: 0.2                # GNSS velocity sigma when its variance is 0 [m/s] (range [0.0001, 100.0]), default 0.2
    vel_min_std_mps: 0.02                   # floor on each GNSS velocity sigma [m/s] (range [1e-05, 10.0]), default 0.02
    gate_probability: 0.9999                # chi-square innovation gate: reject updates with NIS above this quantile (range [0.5, 0.99999999]), default 0.9999
    gate_max_consecutive: 10                # after this many consecutive rejected fixes, re-anchor position/velocity to GNSS (range [1, 100000]), default 10
    gate_min_std_m: 0.3                     # fix gate floor: the NIS gate uses max(R, this^2) (a cm covariance cannot lock the filter out; the gain keeps R) [m] (range [0.0, 100.0]), default 0.3
    gate_min_std_mps: 0.0                   # GNSS velocity gate floor (as gate_min_std_m; 0 = off) [m/s] (range [0.0, 100.0]), default 0.0
    reject_timeout_s: 3.0                   # fixes rejected for this long (or gate_max_consecutive in a row): re-initialise from the GNSS track [s] (range [0.1, 3600.0]), default 3.0
    nis_window_s: 20.0                      # window of the fix NIS consistency check [s] (range [1.0, 3600.0]), default 20.0
    nis_alarm_probability: 0.999            # windowed fix NIS above this chi-square quantile: re-initialise from the GNSS track (range [0.5, 0.99999999]), default 0.999
    nis_alarm_ratio: 4.0                    # ... and only when the window's mean NIS per dof is above this (GNSS errors are correlated in time) (range [1.0, 1000000.0]), default 4.0
    nis_min_count: 5                        # fixes needed in the window before the NIS check (range [1, 100000]), default 5
    recover_cooldown_s: 20.0                # no NIS-triggered re-initialisation within this time of the last one [s] (range [0.0, 3600.0]), default 20.0
    gnss_timeout_s: 2.0                     # no accepted GNSS update for this long -> mode DEAD_RECKONING [s] (range [0.05, 3600.0]), default 2.0
    # --- self-initialisation (no hand-typed initial state)
    align_window_s: 1.0                     # IMU window for levelling and the static test [s] (range [0.05, 60.0]), default 1.0
    static_gyro_std_radps: 0.01             # static if every gyro axis std over the window is below this [rad/s] (range [1e-06, 1.0]), default 0.01
    static_accel_std_mps2: 0.1              # static if every accelerometer axis std over the window is below this [m/s^2] (range [1e-05, 10.0]), default 0.1
    static_gyro_mean_radps: 0.05            # still (vibration-proof): window-mean rate below this and GNSS fixes say still [rad/s] (range [1e-06, 10.0]), default 0.05
    static_gravity_tol_mps2: 0.3            # ... and window-mean specific force within this of gravity [m/s^2] (range [0.0001, 10.0]), default 0.3
    static_wait_gnss_s: 5.0                 # an IMU window too noisy for the variance test waits this long for the fixes to decide standstill before levelling as moving [s] (range [0.0, 600.0]), default 5.0
    heading_min_speed_mps: 1.0              # GNSS speed needed to take the initial heading from the course [m/s] (range [0.05, 100.0]), default 1.0
    heading_min_baseline_m: 2.0             # fix-to-fix distance needed for a course when there is no /gps/vel [m] (range [0.01, 1000.0]), default 2.0
    heading_init_std_deg: 5.0               # sigma of the initial heading (course vs body axis: crab, mounting) [deg] (range [0.01, 180.0]), default 5.0
    level_init_std_deg: 2.0                 # sigma of roll/pitch levelled while moving (static: from accelerometer bias) [deg] (range [0.01, 90.0]), default 2.0
    fix_max_age_s: 1.0                      # a fix older than this is not used to initialise the position [s] (range [0.01, 60.0]), default 1.0
    # --- frames, timing, outputs
    datum: ""                               # map origin 'lat_deg, lon_deg, alt_m' (ellipsoidal); empty = first accepted fix [deg, deg, m], default ""
    output_rate_hz: 20.0                    # odometry / gps/filtered output rate [Hz] (range [0.1, 1000.0]), default 20.0
    status_rate_hz: 2.0                     # LocalizationStatus rate [Hz] (range [0.01, 100.0]), default 2.0
    cov_period_s: 0.05                      # covariance propagation period (Phi accumulated over IMU steps) [s] (range [0.0, 1.0]), default 0.05
    latency_window_s: 0.1                   # measurements are processed this long after their stamp; older ones are late [s] (range [0.0, 10.0]), default 0.1
    latency_window_max_s: 0.4               # the window follows 1.5x the largest delay of the last 10 s between a measurement and the IMU stream (a loaded machine, a graph faster than real time), gradually, up to this; <= latency_window_s: fixed [s] (range [0.0, 10.0]), default 0.4
    # --- ground-vehicle constraints (not in the thesis; on by default: the MWCV is wheeled)
    zupt_enabled: true                      # at a detected standstill: zero-velocity, zero-angular-rate and heading-hold updates, default true
    zupt_std_mps: 0.02                      # sigma of the zero-velocity pseudo-measurement [m/s] (range [1e-05, 10.0]), default 0.02
    zupt_rate_std_radps: 0.0001             # sigma added to the window-mean noise of the zero-angular-rate update [rad/s] (range [0.0, 1.0]), default 0.0001
    zupt_heading_hold: true                 # while still, hold the yaw uncertainty at its value when the stop began, default true
    zupt_rate_hz: 10.0                      # rate of the standstill test and updates [Hz] (range [0.1, 1000.0]), default 10.0
    zupt_window_s: 0.5                      # IMU window of the standstill detector [s] (range [0.05, 10.0]), default 0.5
    zupt_noise_scale: 2.0                   # standstill detector: IMU noise at rest as a multiple of the noise densities (vibration margin) (range [1.0, 1000.0]), default 2.0
    zupt_detect_probability: 0.999          # standstill detector: chi-square quantile of each test (a true standstill passes it with this probability) (range [0.5, 0.999999]), default 0.999
    zupt_max_speed_mps: 0.5                 # no standstill while the filter's horizontal speed is above this (an IMU cannot tell constant velocity from rest) [m/s] (range [0.0, 10.0]), default 0.5
    zupt_cmd_deadband: 0.001                # wheel commands with every |value| at or below this count as zero (range [0.0, 1000000.0]), default 0.001
    zupt_cmd_timeout_s: 0.5                 # wheel commands older than this are ignored by the standstill detector [s] (range [0.01, 60.0]), default 0.5
    nhc_enabled: true                       # non-holonomic constraint: no lateral/vertical velocity of the nhc_point_m, default true
    nhc_std_mps: 0.1                        # sigma of the lateral body velocity [m/s] (range [0.0001, 100.0]), default 0.1
    nhc_vertical_std_mps: 0.1               # sigma of the vertical body velocity [m/s] (range [0.0001, 100.0]), default 0.1
    nhc_vertical: true                      # constrain the vertical body velocity too (off: lateral only), default true
    nhc_lateral_consider_along_track: false # the lateral NHC row leaves the along-track channel uncorrected too (robust to model errors, loses what turns reveal of the along-track errors), default false
    nhc_vertical_consider_along_track: false # the vertical NHC row leaves forward velocity/position, pitch, x accelerometer and y gyro bias uncorrected (Schmidt consider states: suspension pitch), default false
    nhc_suspension_pitch_deg_per_mps2: 0.5  # suspension pitch (squat/dive) per m/s^2 of longitudinal acceleration: the vertical NHC row's sigma grows by this x acceleration x speed [deg/(m/s^2)] (range [0.0, 10.0]), default 0.5
    nhc_suspension_corr_s: 1.0              # correlation time of the suspension term of the vertical NHC row: its variance is x 2 x this x nhc_rate_hz (at least x1; 0 = white) [s] (range [0.0, 60.0]), default 1.0
    nhc_rate_hz: 10.0                       # rate of the non-holonomic updates [Hz] (range [0.1, 1000.0]), default 10.0
    nhc_min_speed_mps: 1.0                  # apply the constraint only above this speed [m/s] (range [0.0, 100.0]), default 1.0
    nhc_point_m: [0.0, 0.0, 0.0]            # point without lateral/vertical velocity (rear-axle centre on the ground) in base_link, from the IMU (the filter's origin) [m], default [0.0, 0.0, 0.0]
    # --- forward speed (wheel odometer on vehicle/speed; only when a source publishes)
    odom_enabled: true                      # forward-speed updates from vehicle/speed (nothing happens without a publisher), default true
    odom_std_mps: 0.05                      # sigma of one speed sample: used when its variance is 0 (unknown), and a floor on a given variance [m/s] (range [0.0001, 100.0]), default 0.05
    odom_rate_hz: 10.0                      # at most this many speed updates per second (the first sample of each period) [Hz] (range [0.1, 1000.0]), default 10.0
    odom_point_m: [0.0, 0.0, 0.0]           # point whose forward speed the odometer measures (e.g. the centre of the wheels it averages) in base_link, from the IMU [m], default [0.0, 0.0, 0.0]
    odom_scale_state: true                  # estimate the odometer scale factor as a 16th state (mode loose; the raw modes, whose states 15-16 are the clock, add odom_scale_std x speed to the noise), default true
    odom_scale_std: 0.02                    # odometer scale-factor error sigma (measured = (1 + s) x true): the state's prior, or the noise term without the state (tyre radius: wear, pressure, load) (range [0.0, 0.5]), default 0.02
    odom_scale_rw: 2.0e-05                  # random walk of the scale-factor state (tyre warm-up, pressure) [1/sqrt(s)] (range [0.0, 0.1]), default 2.0e-05
    odom_consider_vertical: false           # the odometer row leaves up position/velocity, pitch, y gyro and z accelerometer bias uncorrected (consider states: a suspension-pitched body's speed says little about its climb), default false
    odom_timeout_s: 0.5                     # a speed older than this is stale: no standstill evidence, odom_active false [s] (range [0.01, 60.0]), default 0.5
    odom_still_mps: 0.05                    # standstill detector: a fresh speed at or below this lifts the filter-speed veto, above it vetoes a standstill [m/s] (range [0.0, 10.0]), default 0.05
    # --- raw GNSS (issue 6): GPS KF (Sec. 6.3.1), tightly coupled mode, switching (Sec. 6.2)
    mode: loose                             # GNSS coupling: loose (gps/fix + gps/vel), loose_raw (the 8-state GPS KF on gnss/raw, fused loosely), tight (per-satellite pseudorange/rate updates), switching (loose_raw with enough credible satellites, else tight), default loose
    raw_elevation_mask_deg: 10.0            # satellites below this elevation (from the current estimate) are not used [deg] (range [-5.0, 60.0]), default 10.0
    raw_cn0_mask_dbhz: 20.0                 # satellites below this C/N0 are not used (0 in a message = unknown: kept) [dB-Hz] (range [0.0, 60.0]), default 20.0
    raw_pr_sigma_zenith_m: 1.0              # pseudorange sigma model at zenith and C/N0 >= raw_cn0_ref_dbhz (floor on the message sigma; x sqrt(1/2 + 1/(2 sin^2 el)) x 10^((ref - cn0)/20)) [m] (range [0.01, 1000.0]), default 1.0
    raw_prr_sigma_zenith_mps: 0.05          # pseudorange-rate sigma model at zenith (same elevation/C/N0 scaling) [m/s] (range [0.0001, 100.0]), default 0.05
    raw_cn0_ref_dbhz: 40.0                  # C/N0 at and above which the sigma model has no C/N0 penalty [dB-Hz] (range [0.0, 70.0]), default 40.0
    raw_gate_probability: 0.999             # per-satellite chi-square(1) gate of each pseudorange and rate (outlier rejection) (range [0.5, 0.99999999]), default 0.999
    clock_h0: 2.0e-19                       # receiver clock Allan coefficient h0 (white frequency; TCXO) [s] (range [0.0, 1e-12]), default 2.0e-19
    clock_h_2: 2.0e-20                      # receiver clock Allan coefficient h_-2 (random-walk frequency; TCXO) [1/s] (range [0.0, 1e-12]), default 2.0e-20
    gpskf_accel_psd_h: 1.0                  # GPS KF constant-velocity model: horizontal white acceleration PSD [m^2/s^3] (range [1e-06, 10000.0]), default 1.0
    gpskf_accel_psd_v: 0.1                  # GPS KF constant-velocity model: vertical white acceleration PSD [m^2/s^3] (range [1e-06, 10000.0]), default 0.1
    gpskf_max_pdop: 50.0                    # GPS KF solution credible only with PDOP at most this (range [1.0, 1000000.0]), default 50.0
    gpskf_max_hstd_m: 10.0                  # GPS KF solution credible only with a horizontal sigma at most this [m] (range [0.01, 100000.0]), default 10.0
    switch_min_satellites: 4                # switching: below this many usable satellites (or no credible, consistent GPS KF solution) go tight at once (range [1, 32]), default 4
    switch_up_margin: 1                     # switching: back to loose only with switch_min_satellites + this many (hysteresis) (range [0, 16]), default 1
    switch_up_epochs: 5                     # switching: ... for this many consecutive epochs (range [1, 10000]), default 5
    raw_exclude_svids: ""                   # GPS PRNs not used, comma-separated, optionally '@S': from S seconds after the first raw epoch (experiments: withhold satellites, e.g. '27@20'), default ""
