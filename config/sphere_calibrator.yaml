# sphere_calibrator: LiDAR-camera extrinsic (camera_from_lidar) from a ball of known radius.
# Defaults suit the synthetic fixture bags/sphere_basic.mcap (orange ball r = 0.2 m, 1.2-3 m,
# 10 still scenes of 5 sweeps each). Every parameter is listed.
/**:
  ros__parameters:
    robot_id: ""
sphere_calibrator:
  ros__parameters:
    sphere_radius_m: 0.2
    min_depth_m: 1.0
    max_depth_m: 4.0
    target_hue_deg: 27.0        # orange; -1 for the colour-agnostic edge route only
    hue_window_deg: 10.0
    min_saturation: 0.4
    expect_damage: false
    max_contour_rms_px: 1.0
    contour_inlier_px: 1.5
    max_seeds: 4
    lidar_kind: spinning         # spinning | solid_state | rosette
    lidar_forward_only: true     # keep LiDAR points with x > 0
    lidar_max_range_m: 8.0
    lidar_min_range_m: 0.5
    lidar_inlier_m: 0.02
    max_lever_arm_m: 0.3
    still_px: 3.0
    lidar_still_m: 0.02
    image_period_s: 0.2
    pair_tolerance_s: 0.15
    scene_gap_s: 2.0
    min_sweeps_per_scene: 5
    max_sweeps_per_scene: 5
    min_scene_separation_m: 0.1
    min_scenes: 8
    min_quadrants: 4
    min_depth_span_m: 0.8
    outlier_min_px: 3.0
    max_overlays: 12
    seed: 0
