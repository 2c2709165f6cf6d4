# multilidar_calibrator: extrinsics base_link <- LiDAR of N LiDARs (motion mode, synthetic
# front/rear/left rig of `calib synth multilidar-curve`). Every parameter with its default.
/**:
  ros__parameters:
    robot_id: ""
multilidar_calibrator:
  ros__parameters:
    # One name per LiDAR; results on ~/<name>/extrinsic, frames from the clouds' headers.
    lidar_names: [lidar_front, lidar_rear, lidar_left]
    # PointCloud2 topic per LiDAR; empty: <name>/points.
    lidar_topics: [lidar_front/points, lidar_rear/points, lidar_left/points]
    # Initial base_link <- lidar guess, 6 per LiDAR: x y z (m) roll pitch yaw (deg, Rz*Ry*Rx).
    initial_xyz_rpy: [2.259, 0.0, 1.938, 0.0, 10.0, 0.0,
                      -0.399, 0.003, 2.098, 0.0, 10.0, 180.0,
                      0.9, 0.85, 1.85, 0.0, 8.0, 90.0]
    mode: motion                      # motion | static_overlap
    reference_sensor: 0               # on ~/result; holds the gauge in static_overlap
    base_frame: base_link
    target: automatic                 # automatic | box
    target_box: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # world min xyz, max xyz (m) when target: box
    target_max_extent_m: 4.0
    prior_translation_std_m: 0.2
    prior_rotation_std_deg: 3.0
    ready_min_heading_change_deg: 90.0
    ready_min_sweeps_in_view: 10
    max_sweeps_per_sensor: 60
    min_target_sweeps_per_sensor: 5     # fewer usable target sweeps: held at the guess, with a warning
    max_restarts: 2                     # a solve its own checks flag or find suspect is run again from its result (flags stay)
    ground_points_per_target_point: 1.0 # ground near the target, fixes height and tilt per view
    max_points_per_sweep: 800
    static_max_sweeps_per_sensor: 3
    min_range_m: 0.5
    max_range_m: 200.0
    default_position_std_m: 0.05
    default_angle_std_deg: 0.2
    default_speed_std_m_s: 0.1
    default_yaw_rate_std_rad_s: 0.01
    default_gnss_std_m: 1.0
    imu_attitude: false
    gnss_origin: []                   # lat lon alt of the pose world frame's ENU origin; []: first fix
    seed: 0
    merged_cloud_max_points: 200000.0
    # A motion-mode solve takes seconds: solve again only when the data doubled.
    resolve_growth: 2.0
