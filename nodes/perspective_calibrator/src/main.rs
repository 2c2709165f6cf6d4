//! Perspective-field camera calibrator: wiring only.
fn main() -> std::process::ExitCode {
    node_kit::main(perspective_calibrator::spec(), perspective_calibrator::PerspectiveNode::from_params)
}
