# NaN samples on the IMU (mwcv up GRAPH --faults imu_nan): each /imu/data message stamped in
# the window is hit with `probability`; a hit sets every listed float field to NaN. Consumers
# must reject the sample (the fusion core drops non-finite IMU samples and counts them).
seed: 0
faults:
  - kind: nan
    topic: /imu/data
    start_s: 5.0            # [s]
    end_s: 10.0             # [s]
    probability: 0.1        # per message, in [0, 1]
    fields: [angular_velocity.z, linear_acceleration.x]   # default: all six of angular_velocity and linear_acceleration
