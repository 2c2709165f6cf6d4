# multilidar_calibrator on the OpenCalib lidar2lidar rig (../shared/data/opencalib_lidar2lidar):
# top + left + right LiDAR standing still in a road scene, overlapping views. The initial guess
# is upstream's initial_extrinsic.txt (left and right relative to top); the side LiDARs are
# really pitched down ~45 degrees, which the ground-plane pre-alignment of static_overlap finds.
# base_frame is the top LiDAR's frame: results are top_lidar <- left/right.
/**:
  ros__parameters:
    robot_id: ""
multilidar_calibrator:
  ros__parameters:
    lidar_names: [top_lidar, left_lidar, right_lidar]
    lidar_topics: [/top/points, /left/points, /right/points]
    initial_xyz_rpy: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                      -0.06763169358385032, 0.6257701373941718, -0.35145357319239473, 0.0, 0.0, 90.0,
                      -0.0001307057033816915, -0.4632752877792159, -0.46602840121078765, 0.0, 0.0, -90.0]
    mode: static_overlap
    reference_sensor: 0
    base_frame: base_link             # here: the top LiDAR frame (identity guess)
    prior_translation_std_m: 0.2
    prior_rotation_std_deg: 3.0
    static_max_sweeps_per_sensor: 1
    min_range_m: 1.0
    max_range_m: 130.0
