#!/usr/bin/env bash
# The demo over the shipped bags: inspect them, write a synthetic bag, then run every node on its
# fixture bag in bag mode. Results go to calib_out/<node>/ (result.yaml, result.json,
# output.mcap and each node's extra files).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p calib -p example_calibrator -p imu_calibrator -p sphere_calibrator \
  -p multilidar_calibrator -p perspective_calibrator
B=./target/release
$B/calib demo --output-dir calib_out/demo

echo; echo "== example_calibrator on bags/basic.mcap (still IMU: gyro bias and noise)"
$B/example_calibrator --bag bags/basic.mcap --output-dir calib_out/example_calibrator \
  --ros-args --params-file config/example_calibrator.yaml -p min_samples:=150

echo; echo "== imu_calibrator on bags/imu_benign.mcap (magnetometer + accelerometer, 24 static poses)"
$B/imu_calibrator --bag bags/imu_benign.mcap --output-dir calib_out/imu_calibrator \
  --ros-args --params-file config/imu_calibrator.yaml

echo; echo "== sphere_calibrator on bags/sphere_basic.mcap (camera_from_lidar from a ball, 10 scenes)"
$B/sphere_calibrator --bag bags/sphere_basic.mcap --output-dir calib_out/sphere_calibrator \
  --ros-args --params-file config/sphere_calibrator.yaml

echo; echo "== multilidar_calibrator on bags/multilidar_curve.mcap (3 non-overlapping LiDARs, U-turn)"
# Starts from the perturbed guess the bag's ground truth records (config/multilidar_calibrator_demo.yaml).
$B/multilidar_calibrator --bag bags/multilidar_curve.mcap --output-dir calib_out/multilidar_calibrator \
  --ros-args --params-file config/multilidar_calibrator.yaml --params-file config/multilidar_calibrator_demo.yaml

echo; echo "== perspective_calibrator on bags/perspective_fields.mcap (focal, distortion, gravity from fields)"
$B/perspective_calibrator --bag bags/perspective_fields.mcap --output-dir calib_out/perspective_calibrator \
  --ros-args -r fields/up:=/camera/fields/up -r fields/latitude:=/camera/fields/latitude \
  -r fields/up_confidence:=/camera/fields/up_confidence \
  -r fields/latitude_confidence:=/camera/fields/latitude_confidence \
  -r camera_info:=/camera/camera_info -p field_source:=external -p model:=division

echo; echo "== perspective_calibrator on bags/perspective_rendered.mcap (built-in classical extractor: lines, vanishing points)"
$B/perspective_calibrator --bag bags/perspective_rendered.mcap --output-dir calib_out/perspective_calibrator_classical \
  --ros-args --params-file config/perspective_calibrator.yaml -r image:=/camera/image_raw -r camera_info:=/camera/camera_info

echo; echo "Results: calib_out/<node>/{result.yaml,result.json,output.mcap,...}"
