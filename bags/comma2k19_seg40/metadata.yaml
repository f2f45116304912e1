rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    mwcv_import: '{"source": "/work/shared/data/comma2k19_example_segment/b0c9d2329ad1606b_2018-08-02--08-34-47_seg40
      (commaai/comma2k19, MIT)", "time_scale": "GPS time, ns since 1970-01-01 without
      leap seconds (UTC + 18 s)", "boot_to_gps_offset_s": 1533180097.849502, "imu_covariance":
      "all zeros = unknown (the dataset does not name the IMU part)", "imu_frame":
      "forward-right-down device axes converted to FLU (y, z negated); bias-corrected
      gyro", "gps_fix": "live_gnss_ublox, ellipsoidal altitude, covariance unknown
      (type 0); stamped at UTC label + 18 s + measurement-epoch offset 0.0980 s",
      "gps_vel": "speed + bearing, horizontal variance 0 = unknown, vertical -1 =
      not measured", "reference": "global_pose/frame_positions (ECEF) at frame_gps_times",
      "vehicle_speed": "CAN/speed (mean of the four wheel speeds), every 4th sample,
      boot time + the IMU''s offset, variance 0 = unknown, scale not calibrated"}'
  duration:
    nanoseconds: 60024575232
  files:
  - duration:
      nanoseconds: 60024575232
    message_count: 9858
    path: comma2k19_seg40_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1533226506397000192
  message_count: 9858
  relative_file_paths:
  - comma2k19_seg40_0.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 1533226506397000192
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 6256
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
  - message_count: 579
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
  - message_count: 579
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
  - message_count: 1200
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
  - message_count: 1244
    topic_metadata:
      name: /vehicle/speed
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
  version: 9
