# Overrides of params/fusion.yaml for the rtklibexplorer walk (bags/walk_0827, `mwcv import walk`).
# Use: mwcv fuse bags/walk_0827 --out OUT --params src/mwcv_localization/params/walk.yaml
fusion:
  ros__parameters:
    # The importer keeps the sensor axes (imu_link). The source's misalignment roll/pitch/yaw
    # [180, 0, -90] deg rotates the sensor into a forward-right-down body frame; composed with
    # FRD -> FLU (a roll of 180 deg) it is a yaw of +90 deg: base x = -sensor y, base y = sensor x,
    # base z = sensor z (+1 g at rest). Both readings of the source's rpy (R or R^T) give the same
    # matrix here. Checked on the data: yaw 0, 180 or -90 deg make the filter reject most fixes.
    imu_mounting_rpy_deg: [0.0, 0.0, 90.0]   # [deg]
    # Hand-carried IMU during a walk with turns up to 2 rad/s: step-frequency accelerations and
    # rotations sampled at 100 Hz make the per-step integration error far above the sensor's
    # data-sheet noise (ICM45686: ~70 ug/sqrt(Hz), 0.0038 deg/s/sqrt(Hz)). Effective densities that
    # make the fix innovations consistent (NIS/dof ~1.0, measured with `mwcv fuse ... --json`):
    accel_noise_density: 0.01                # [m/s^2/sqrt(Hz)]
    gyro_noise_density: 0.001                # [rad/s/sqrt(Hz)]
    # Walking speed is ~1.3 m/s; the RTK velocity sigma is ~0.05 m/s, so 0.8 m/s already gives a
    # course to better than 4 deg.
    heading_min_speed_mps: 0.8               # [m/s]
    # Antenna and IMU on the same board ("same mount" in the source): no lever arm.
    lever_arm_m: [0.0, 0.0, 0.0]             # [m]
    # Ground-vehicle constraints off: a pedestrian is not a wheeled vehicle. The hand-held
    # IMU's x axis is not the walking direction (the device turns and sways in the hand; people
    # side-step), so "no lateral/vertical body velocity" is false; and a hand-held device at a
    # standstill still moves with the body (no zero-velocity/zero-rate instants to rely on).
    nhc_enabled: false
    zupt_enabled: false
    # The densities above are tuned on this recording (NIS/dof ~1); a hand-held device never
    # stands still (the standstill noise estimate would read the hand's tremor as sensor noise):
    # use the parameters alone, not the larger of them and the estimate (core/imu_noise.py).
    imu_noise_source: "parameter"
