//! Sphere-target LiDAR-camera calibrator: wiring only.
fn main() -> std::process::ExitCode {
    node_kit::main(sphere_calibrator::spec(), sphere_calibrator::SphereNode::from_params)
}
