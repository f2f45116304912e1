# IMU spikes (mwcv up GRAPH --faults imu_spikes): single-sample outliers on /imu/data.
# Each IMU message stamped in the window is hit with `probability`; a hit adds +-magnitude
# (random sign, one draw per message) to every listed field, in the field's own unit.
seed: 0                     # the same seed and the same IMU stream hit the same samples
faults:
  - kind: spike
    topic: /imu/data        # a contract topic (mwcv_msgs_py/contract.py)
    start_s: 5.0            # [s]
    end_s: 10.0             # [s]
    probability: 0.05       # per message, in [0, 1]
    magnitude: 5.0          # added to each field: rad/s for angular_velocity, m/s^2 for linear_acceleration
    fields: [angular_velocity.x, angular_velocity.y, angular_velocity.z,
             linear_acceleration.x, linear_acceleration.y, linear_acceleration.z]   # the default for Imu
