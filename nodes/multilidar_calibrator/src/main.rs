//! Multi-LiDAR extrinsic calibrator: wiring only.
fn main() -> std::process::ExitCode {
    node_kit::main(multilidar_calibrator::spec(), multilidar_calibrator::MultiLidar::from_params)
}
