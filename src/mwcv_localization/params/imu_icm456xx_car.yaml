# IMU class: TDK ICM-426xx / ICM-456xx consumer MEMS in a car (the IMU of issue 15's unseen
# drives; the walk recording's ICM-45686 is the same family). Use:
#   mwcv fuse BAG --out OUT --params src/mwcv_localization/params/imu_icm456xx_car.yaml
# These are the fusion defaults written out with their derivation (docs/fusion.md "IMU parameters from
# a datasheet"); copy this file and change the numbers for another IMU.
fusion:
  ros__parameters:
    # white noise: datasheet 3.8 mdps/sqrt(Hz) = 6.6e-5 rad/s/sqrt(Hz) (ARW 0.23 deg/sqrt(h)),
    # 70 ug/sqrt(Hz) = 6.9e-4 m/s^2/sqrt(Hz) (VRW 0.041 m/s/sqrt(h)); in a car the effective noise
    # (vibration, scale factor, g-sensitivity) is higher: ~1.5x gyro, ~4x accelerometer, as
    # tuned systems of this class use (fusion-robustness.md (c)). At a standstill with the
    # engine running the filter measures the real level and uses it when larger (imu_noise_source
    # max); the Imu message covariances can only raise it too.
    gyro_noise_density: 1.0e-4         # [rad/s/sqrt(Hz)]
    accel_noise_density: 3.0e-3        # [m/s^2/sqrt(Hz)]
    imu_noise_source: "max"
    # bias instability (Allan minimum) of this class: a few to 10 deg/h, ~0.1-1 mg; the
    # Gauss-Markov sigmas are set above it (temperature drift in a car): 100 deg/h, 2 mg
    gyro_bias_std: 5.0e-4              # [rad/s]
    accel_bias_std: 0.02               # [m/s^2]
    gyro_bias_tau_s: 1000.0            # [s]
    accel_bias_tau_s: 1000.0           # [s]
    # turn-on offsets: +-0.5 deg/s ZRO class and tens of mg: the initial sigmas
    gyro_bias_init_std: 0.01           # [rad/s]
    accel_bias_init_std: 0.15          # [m/s^2]
