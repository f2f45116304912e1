# Overrides of params/fusion.yaml for the comma2k19 segment (bags/comma2k19_seg40,
# `mwcv import comma`). Use: mwcv fuse bags/comma2k19_seg40 --out OUT --params
# src/mwcv_localization/params/comma.yaml [--gps-rate 1] [--outage 20:10]
fusion:
  ros__parameters:
    # The importer already converts the device's forward-right-down axes to FLU.
    imu_mounting_rpy_deg: [0.0, 0.0, 0.0]    # [deg]
    # live_gnss_ublox carries no sigmas (NavSatFix covariance type 0). u-blox M8 data sheet:
    # 2.5 m CEP horizontal (GPS), i.e. sigma = 2.5 / 1.1774 = 2.1 m per axis; vertical ~2x.
    fix_default_std_h_m: 2.0                 # [m]
    fix_default_std_v_m: 4.0                 # [m]
    # The segment's `gyro` is already bias-corrected by the device (its `gyro_bias` is constant):
    # the residual is ~0.05 deg/s, not the 0.6 deg/s turn-on bias of the default.
    gyro_bias_init_std: 0.002                # [rad/s]
    # The car never stops in the 60 s: the alignment is in-motion (GNSS-aided levelling).
    heading_min_speed_mps: 3.0               # [m/s]
    # --- ground-vehicle constraints (issue 10; NHC and ZUPT are on by default)
    # IMU mounting: the device behind the windscreen is pitched nose-down relative to the car.
    # Calibrated without the reference: the unconstrained filter with every fix (10 Hz,
    # zupt/nhc off) gives a base_link velocity 4.1 deg below the IMU x axis (median at
    # > 5 m/s; `mwcv eval-fusion` prints it as "velocity direction in base_link"). Only the
    # vertical NHC row depends on it; a yaw offset is absorbed by the heading estimate.
    imu_mounting_rpy_deg: [0.0, 4.1, 0.0]    # [deg]
    # Rear-axle centre on the ground seen from the device: Toyota RAV4 (2018) wheelbase 2.66 m,
    # device high on the windscreen about 1.45 m behind the front axle and 1.35 m above the
    # road. Approximate (+-0.3 m); it enters as omega x l (< 0.05 m/s on this drive).
    nhc_point_m: [-1.2, 0.0, -1.35]          # [m]
    # Suspension squat/dive: the body pitches ~0.5 deg per m/s^2 of longitudinal acceleration
    # (seen against the reference orientation, diagnosis only), i.e. 0.1-0.3 m/s of vertical
    # body velocity at 15-20 m/s, correlated over the seconds an acceleration lasts: at 10 Hz
    # the white-noise sigma is inflated by sqrt(10 Hz x 1 s) ~ 3 to 1.0 m/s. (0.3 m/s: vertical
    # RMS with fixes 1.19 m instead of 1.06 m, 30 s outages 4.9 m instead of 4.1 m.)
    nhc_vertical_std_mps: 1.0                # [m/s]
    # The vertical row as a consider update on this car (the default is the optimal update
    # since issue 15's third pass): with the optimal gain and the default suspension term the
    # 30 s outages without odometer are 23.1 m instead of 20.0 m (10 s: 1.61 / 1.23 m; with the
    # odometer 2.90 / 2.88 m, same run; tmp script over evaluate.outage_study, README). The
    # windscreen device's 4.1 deg mounting pitch is itself estimated, and its error is what an
    # optimal row turns into pitch at highway speed.
    nhc_vertical_consider_along_track: true
    nhc_suspension_pitch_deg_per_mps2: 0.0   # the 1.0 m/s sigma above carries the suspension
    # The in-motion noise estimate (core/imu_noise.py) reads this windscreen device's own
    # 1-5 Hz motion as noise: with it the 1 Hz RMS is 0.67 m instead of 0.59 m (10 s outages
    # 1.13 / 0.96 m; same run). The parameters (and standstill, message) only:
    imu_noise_in_motion: false
    # The device's yaw in the car is not known (the reference camera frame is yawed ~0.8 deg;
    # this 60 s drive cannot calibrate it: the GNSS likelihood is flat within +-0.4 deg). With
    # the optimal lateral update a 0.8 deg yaw error changes the 30 s outage error from 29 to
    # 83 m (`python -m mwcv_localization.evaluate`, table rows "mounting yaw"); with the
    # consider update it stays at 20-22 m. Simulated turning drives with a known mounting are
    # the opposite case (the optimal update is far better): default false.
    nhc_lateral_consider_along_track: true
    # --- wheel odometer (/vehicle/speed: CAN `speed`, the mean of the four wheel speeds)
    # The mean of the four wheel speeds is the forward speed of the wheels' centre: on the centre
    # line between the axles (1.33 m ahead of the rear axle) at hub height (~0.35 m above the
    # road for 17-18" wheels, i.e. 1.0 m below the device). Only y and z enter the forward speed
    # (through yaw and pitch rate); z is uncertain (+-0.35 m: the body pitches on its suspension
    # about a point between hub and road). With z = 0 instead the 1 Hz horizontal RMS is
    # 0.55 m instead of 0.59 m (not chosen for that: `evaluate` row "odometer lever arm ignored").
    odom_point_m: [0.13, 0.0, -1.0]          # [m]
    # The CAN speed's sigma is not given (variance 0): the default odom_std_mps (0.05 m/s) is
    # kept; its scale is estimated (odom_scale_state, prior 2 %): the tyre radius is not known.
