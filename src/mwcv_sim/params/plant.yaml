# Simulated ROMWCV plant (mwcv_sim.plant_node). Units in brackets; defaults in mwcv_sim/plant_node.py.
/**:
  ros__parameters:
    # Identified heading transfer functions, thesis ch.7 (Sec. 7.5): heading [deg] per wheel
    # command [plant input unit] for R1 R2 L1 L2. num/den are coefficients in descending powers of s.
    tf_r1_num: [-3.453, -0.6946]
    tf_r1_den: [1.0, 0.1762, 0.1323]
    tf_r2_num: [-7.118, 1.158]
    tf_r2_den: [1.0, 0.388, 0.3099]
    tf_l1_num: [5.76, 0.1182]
    tf_l1_den: [1.0, 0.2714, 0.1083]
    tf_l2_num: [7.382, 0.8258]
    tf_l2_den: [1.0, 0.5481, 0.2887]
    rate_hz: 200.0            # plant integration rate (exact ZOH steps) [Hz]
    publish_rate_hz: 100.0    # ground-truth and /clock publish rate, a divisor of rate_hz [Hz]
    actuator_limit: 3.0       # |command| limit per wheel [plant input unit]; assumption, see docs/sim.md
    speed_mps: 1.5            # initial forward speed; constant unless speed commands are on [m/s]
    speed_command_enabled: false   # follow the forward speed on cmd_vel (geometry_msgs/TwistStamped linear.x)
    max_accel_mps2: 0.5       # acceleration / braking limit towards the commanded speed [m/s^2]
    max_speed_mps: 10.0       # commanded speeds are clipped to [0, this] [m/s]
    speed_command_timeout_s: 0.5   # a speed command older than this (sim time) brakes to a stop [s]
    initial_x_m: 0.0          # initial position in map (ENU) [m]
    initial_y_m: 0.0
    initial_yaw_rad: 0.0      # initial yaw in map, CCW from east [rad]
    publish_clock: false      # drive /clock (set use_sim_time on the other nodes)
    realtime_factor: 1.0      # sim seconds per wall second when publish_clock is true (0: as fast as possible)
    clock_max_rate_hz: 200.0  # publish_clock: at most this many /clock messages per wall second (5x: every 3rd tick) [Hz]
    pace_max_debt_s: 0.1      # publish_clock: sim time caught up after falling behind the wall-clock schedule (late timer calls, lockstep waits); beyond: the sim slows (mwcv_sim/core/pacing.py) [s]
    pace_max_burst: 2         # publish_clock: most ticks one timer call takes when catching up (one wheel command held over them) [ticks]
    pace_timer_calls_per_tick: 0  # publish_clock: timer calls per tick period; 2: a late call's tick taken by the next, half a period later; 0: 2 above 2x real time, else 1 (mwcv_sim/plant_node.py)
    pace_catch_up_max_lead_s: 0.03  # lockstep, 2+ calls a tick: a tick making up lost time faster than asked only while every input is within this (+ the /clock granularity for the wheel commands) [s]
    pace_catch_up_hold: false  # true: that bound for every tick behind the schedule (smoother under load, slower there)
    lockstep: true            # publish_clock: never more than lockstep_max_lag_s (sim) ahead of the newest fresh wheel command (mwcv_sim/core/lockstep.py)
    lockstep_max_lag_s: 0.05  # lockstep: sim-time lead allowed beyond the /clock granularity (k - 1 ticks) [s]
    lockstep_odometry_topic: ""   # lockstep: also lock to this Odometry's stamps (the mission: odometry/local); empty = off
    lockstep_max_wait_s: 0.5  # lockstep: wall time one step waits at most without progress of the input, then the plant runs free until the input catches up [s]
    command_timeout_s: 0.5    # wheel commands older than this are replaced by zero [s]
    publish_tf: false                               # map -> truth/base_link on /tf with the ground truth (off: 100 Hz of TF from the clock source)
    truth_frame_prefix: truth/                      # the truth's body frame is <prefix>base_link (no collision with the estimate)
    diag_realtime_warn: 0.9                         # /diagnostics WARN below this share of realtime_factor
    # --- sensor emulators (mwcv_sim.core.sensors.SENSOR_PARAMS; models and sources: docs/sim.md)
    seed: 0                                         # seed of all sensor noise (IMU, compass and GNSS draw from independent streams of it)
    datum_lat_deg: 43.9455                          # geodetic latitude of the map origin (default: UOIT, Oshawa ON) [deg]
    datum_lon_deg: -78.8964                         # longitude of the map origin [deg]
    datum_alt_m: 84.0                               # ellipsoidal height of the map origin (approx. 120 m orthometric - 36 m geoid) [m]
    gps_start_week: 1987                            # GPS week at sim time 0 (full week number) [week]
    gps_start_tow_s: 585000.0                       # GPS time of week at sim time 0 (default: 10 satellites above 10 deg) [s]
    imu_enabled: true                               # publish imu/data (sensor_msgs/Imu) from the plant state
    imu_rate_hz: 100.0                              # IMU sample rate; a divisor of rate_hz [Hz]
    imu_gyro_noise_density_radps_rthz: 8.7e-5       # gyro white noise (angle random walk) [rad/s/sqrt(Hz)]
    imu_gyro_bias_sigma_radps: 8.7e-4               # gyro Gauss-Markov bias sigma (thesis eq. 6-26) [rad/s]
    imu_gyro_bias_tau_s: 300.0                      # gyro bias correlation time 1/beta (eq. 6-26) [s]
    imu_accel_noise_density_mps2_rthz: 0.0039       # accelerometer white noise (velocity random walk) [m/s^2/sqrt(Hz)]
    imu_accel_bias_sigma_mps2: 0.05                 # accelerometer Gauss-Markov bias sigma (eq. 6-26) [m/s^2]
    imu_accel_bias_tau_s: 600.0                     # accelerometer bias correlation time 1/beta (eq. 6-26) [s]
    compass_enabled: true                           # publish compass/heading (CMPS11-like) from the plant yaw
    compass_rate_hz: 20.0                           # compass output rate; a divisor of rate_hz [Hz]
    compass_noise_sigma_deg: 0.5                    # compass white noise [deg]
    compass_bias_deg: 1.0                           # compass constant bias (ENU-yaw sense) [deg]
    compass_resolution_deg: 0.1                     # output resolution of the native bearing (CMPS11: 0.1); 0 = none [deg]
    compass_average_samples: 1                      # moving average over the last N outputs (1 = none, see docs/sim.md)
    gnss_enabled: true                              # publish gnss/raw, gps/fix and gps/vel from the simulated GPS receiver
    gnss_rate_hz: 1.0                               # receiver epoch rate (thesis: 1 Hz SiRF IV); a divisor of rate_hz [Hz]
    gnss_almanac: ""                                # YAML almanac file; empty = mwcv_sim/data/almanac_gps.yaml
    gnss_elevation_mask_deg: 10.0                   # satellites below this elevation are not tracked [deg]
    gnss_schedule_times_s: [0.0]                    # start times of the visibility schedule (sim time) [s]
    gnss_schedule_counts: [-1]                      # satellites tracked from each time on: -1 all above mask, 0 outage, n highest
    gnss_pr_sigma_m: 0.5                            # white pseudorange noise at zenith [m]
    gnss_pr_correlated_sigma_m: 1.5                 # Gauss-Markov pseudorange error at zenith (residual atmosphere, multipath) [m]
    gnss_pr_correlated_tau_s: 300.0                 # correlation time of the pseudorange error [s]
    gnss_prr_sigma_mps: 0.05                        # white pseudorange-rate (Doppler) noise at zenith [m/s]
    gnss_iono_vertical_delay_m: 3.0                 # vertical ionospheric delay (x obliquity; published in iono_delay_m) [m]
    gnss_tropo_zenith_delay_m: 2.4                  # zenith tropospheric delay (x mapping; published in tropo_delay_m) [m]
    gnss_clock_bias0_s: 1.0e-4                      # receiver clock offset at sim time 0 [s]
    gnss_clock_drift0_sps: 1.0e-7                   # receiver clock drift at sim time 0 [s/s]
    gnss_clock_h0: 2.0e-19                           # clock Allan coefficient h0 (white frequency; TCXO, Brown & Hwang) [s]
    gnss_clock_h_2: 2.0e-20                          # clock Allan coefficient h_-2 (random-walk frequency; TCXO) [1/s]
    gnss_cn0_zenith_dbhz: 48.0                      # C/N0 at zenith (linear in sin(elevation)) [dB-Hz]
    gnss_cn0_horizon_dbhz: 32.0                     # C/N0 at the horizon [dB-Hz]
    gnss_max_pdop: 50.0                             # no fix above this PDOP (the 4 highest satellites can give PDOP ~20)
    odom_enabled: true                              # publish vehicle/speed (wheel odometer: forward speed) from the plant speed
    odom_rate_hz: 20.0                              # wheel-speed output rate; a divisor of rate_hz (20 Hz also divides the 20 Hz sysid plant) [Hz]
    odom_noise_sigma_mps: 0.02                      # white noise of each speed sample (encoder quantisation, vibration) [m/s]
    odom_scale_error: 0.01                          # scale error e of the speed: measured = (1 + e) x true (tyre radius; unknown to the fusion)
