//! IMU (magnetometer + accelerometer) calibrator: wiring only.
fn main() -> std::process::ExitCode {
    node_kit::main(imu_calibrator::spec(), imu_calibrator::ImuNode::from_params)
}
