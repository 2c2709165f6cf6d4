# sphere_calibrator on the real SphereCalib example 3 data (Toth et al., ICRA 2020; MIT).
# Bags: scripts/sphere/spherecalib_to_mcap.py C1|C2 OUT (undoes the upstream swap of the
# C1/C2 images of scenes 2, 3, 4, 6; see that script), or the shipped
# ../shared/data/spherecalib/mcap_example3_C1 (files as named: 4 of its 8 images are C2's).
# Remap the topics:
#   -r image/compressed:=/c1/image/compressed -r camera_info:=/c1/camera_info -r points:=/lidar/points
# One image and one scan per target pose: a scene closes at its first sweep. The first image
# comes before any camera_info in these bags; the node keeps it until the intrinsics arrive.
# The grey gym ball (r ~ 0.3 m) is seen 5-7 m from the cameras but only 1.8-3.2 m from the
# LiDAR: the cameras stand ~4.4 m behind the LiDAR, hence max_lever_arm_m.
# The LiDAR looks along +y, so no forward half-space cut.
sphere_calibrator:
  ros__parameters:
    sphere_radius_m: 0.3
    min_depth_m: 4.0
    max_depth_m: 9.0
    target_hue_deg: -1.0
    max_contour_rms_px: 1.5
    contour_inlier_px: 2.0
    max_seeds: 4
    lidar_kind: spinning
    lidar_forward_only: false
    lidar_max_range_m: 15.0
    lidar_inlier_m: 0.03
    max_lever_arm_m: 5.0
    image_period_s: 0.0
    pair_tolerance_s: 0.2
    min_sweeps_per_scene: 1
    max_sweeps_per_scene: 1
    min_scenes: 4
    min_quadrants: 1
    min_depth_span_m: 0.0
    outlier_min_px: 3.0
