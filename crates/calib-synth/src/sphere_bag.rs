//! `calib synth sphere-*` scenarios written as rosbag2 MCAP bags, with ground truth as JSON in
//! the bag's custom_data.
use std::path::Path;

use calib_bag::BagError;

/// Scenarios this module writes: (name, what it holds).
pub const SCENARIOS: &[(&str, &str)] = &[];

/// Write scenario `name` to `path`; `None` when `name` is not one of [`SCENARIOS`].
/// Returns the number of messages written.
pub fn write(name: &str, path: &Path, seed: u64, duration_s: Option<f64>) -> Option<Result<u64, BagError>> {
    let _ = (path, seed, duration_s);
    match name {
        _ => None,
    }
}
