#!/usr/bin/env bash
# The demo over the shipped bags: inspect them, write a synthetic bag, and run the nodes that
# exist so far on bags/basic.mcap. Results go to calib_out/.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p calib -p example_calibrator
./target/release/calib demo --output-dir calib_out/demo
echo
echo "== example_calibrator --bag bags/basic.mcap (still IMU: gyro bias and noise)"
./target/release/example_calibrator --bag bags/basic.mcap --output-dir calib_out/example_calibrator \
  --ros-args --params-file config/example_calibrator.yaml -p min_samples:=150
echo
echo "Results: calib_out/example_calibrator/{result.yaml,result.json,output.mcap}"
