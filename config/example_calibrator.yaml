/**:
  ros__parameters:
    robot_id: ""
example_calibrator:
  ros__parameters:
    min_samples: 500
    still_gyro_threshold_rad_s: 0.2
    gravity_m_s2: 9.80665
    level_frame: imu_level
    publish_corrected: false
