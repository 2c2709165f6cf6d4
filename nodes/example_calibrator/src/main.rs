//! IMU statistics calibrator: wiring only.
fn main() -> std::process::ExitCode {
    node_kit::main(example_calibrator::spec(), example_calibrator::ImuStats::from_params)
}
