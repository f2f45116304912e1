rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    mwcv_import: '{"source": "/work/shared/data/rtklibexplorer_walk_0827 (rtklibexplorer/GNSS_IMU,
      BSD-3)", "time_scale": "GPS time, ns since 1970-01-01 without leap seconds (UTC
      + 18 s)", "imu_frame": "raw sensor axes (imu_link); mounting roll/pitch/yaw
      [180, 0, -90] deg (source) is applied by the fusion, see params/walk.yaml",
      "imu": {"rows": 20455, "malformed_lines": 2, "repeated_rows_dropped": 6958,
      "imu_clock_scale": 1.000141524893484}, "imu_covariance": "ICM-45686 data sheet
      white noise (gyro 0.0038 deg/s/sqrt(Hz), accel 70 ug/sqrt(Hz)) x sqrt(50 Hz):
      variances 2.2e-07 (rad/s)^2, 2.36e-05 (m/s^2)^2", "gps_fix": "gnss_1730_sf.pos
      (RTK); height converted orthometric -> ellipsoidal with NAV-PVT geoid separation
      (median -21.387 m)", "reference": "same .pos solution as /gps/fix (the walk
      scores outage bridging only)"}'
  duration:
    nanoseconds: 135482999808
  files:
  - duration:
      nanoseconds: 135482999808
    message_count: 15105
    path: walk_0827_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1756402239749000192
  message_count: 15105
  relative_file_paths:
  - walk_0827_0.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 1756402239749000192
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 13497
    topic_metadata:
      name: /imu/data
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 536
    topic_metadata:
      name: /gps/fix
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/NavSatFix
      type_description_hash: RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404
  - message_count: 536
    topic_metadata:
      name: /gps/vel
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: geometry_msgs/msg/TwistWithCovarianceStamped
      type_description_hash: RIHS01_77b67434531e6529b7a0091357b186b6ebdb17fd9ffd3e0c7ce9d3fb11a44563
  - message_count: 536
    topic_metadata:
      name: /reference/fix
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 5
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: best_effort
      serialization_format: cdr
      type: sensor_msgs/msg/NavSatFix
      type_description_hash: RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404
  version: 9
