# The demo's starting guess for bags/multilidar_curve.mcap: the perturbed initial extrinsics the
# bag's ground truth records (custom_data ground_truth.sensors[*].initial_xyz_rpy_deg, rounded
# to 1e-4), so the solve has 2-4 degrees and 20 cm per sensor to correct. Use after
# config/multilidar_calibrator.yaml (later files override earlier ones).
multilidar_calibrator:
  ros__parameters:
    lidar_names: [lidar_front, lidar_rear, lidar_left]
    initial_xyz_rpy: [
      2.1616, 0.0437, 2.0764, -3.0385, 11.6694, 0.5661,
      -0.5537, -0.1588, 2.178, -0.5774, 10.4202, 177.3784,
      0.703, 0.6891, 1.9746, -0.307, 9.8839, 90.8715]
