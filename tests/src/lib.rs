//! Cross-crate integration tests live in `tests/tests/`; this library holds what they share:
//! where the workspace, the shared data and the Python peers are, and how to run a peer script.
#![deny(missing_docs)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// Root of the cargo workspace (the parent of this crate's folder).
pub fn workspace_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent().map(Path::to_path_buf).unwrap_or_else(|| here.to_path_buf())
}

/// `../shared/data` beside the repository (CI checks `shared/` out beside the clone).
pub fn shared_data_dir() -> PathBuf {
    workspace_root().join("..").join("shared").join("data")
}

/// Folder of the committed golden files, `tests/golden`.
pub fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("golden")
}

/// A binary of the workspace built in the same profile as the running test or bench
/// (`target/<profile>/deps/<test>-HASH` -> `target/<profile>/<name>`); `Err` says how to build it.
pub fn sibling_binary(name: &str) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("current_exe: {e}"))?;
    let dir = exe.parent().and_then(Path::parent).ok_or_else(|| format!("{} has no target folder", exe.display()))?;
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!(
            "{} not built: build it in the same profile first (cargo build -p {name}, with --release for benches)",
            p.display()
        ))
    }
}

/// The Python interpreter of the peer scripts: `$ARBICALIB_PYTHON`, else `<workspace>/.venv/bin/python`.
/// `Err` carries a message telling how to create it; tests that need Python fail with it rather
/// than skip.
pub fn python() -> Result<PathBuf, String> {
    python_from(std::env::var_os("ARBICALIB_PYTHON").map(PathBuf::from))
}

/// [`python`] with the value of `ARBICALIB_PYTHON` passed in.
/// A relative path that does not exist from the current folder is taken from the workspace root
/// (cargo runs tests and benches in their crate's folder; people type paths from the root).
pub fn python_from(explicit: Option<PathBuf>) -> Result<PathBuf, String> {
    let p = explicit
        .map(|p| if p.is_relative() && !p.is_file() { workspace_root().join(p) } else { p })
        .unwrap_or_else(|| workspace_root().join(".venv").join("bin").join("python"));
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!(
            "Python for the rosbags / mcap_ros2 peers not found at {}: run .ci/setup-venv.sh \
             (or point ARBICALIB_PYTHON at a Python with rosbags, mcap-ros2-support and numpy)",
            p.display()
        ))
    }
}

/// Output of a peer script that exited 0.
#[derive(Debug)]
pub struct PeerOutput {
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

/// Run `scripts/golden/<script>` with `args` under `python -W error`; `Err` (with both output
/// streams) when Python is missing or the script fails.
pub fn run_peer(script: &str, args: &[&std::ffi::OsStr]) -> Result<PeerOutput, String> {
    let py = python()?;
    let path = workspace_root().join("scripts").join("golden").join(script);
    let out = Command::new(&py)
        .arg("-W")
        .arg("error")
        .arg(&path)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {}: {e}", py.display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    if !out.status.success() {
        return Err(format!("{script} failed ({}):\n--- stdout\n{stdout}\n--- stderr\n{stderr}", out.status));
    }
    Ok(PeerOutput { stdout, stderr })
}

/// Calls `$callback!(T1, T2, ...)` with every message type of calib-msgs (the registry's 40
/// types, in its order), so that tests can generate per-type code without listing them again.
/// The caller must depend on calib-msgs.
#[macro_export]
macro_rules! all_msg_types {
    ($callback:ident) => {
        $callback! {
            ::calib_msgs::arbicalib_msgs::CalibrationProgress,
            ::calib_msgs::arbicalib_msgs::CameraCalibration,
            ::calib_msgs::arbicalib_msgs::ExtrinsicCalibration,
            ::calib_msgs::arbicalib_msgs::ImuCalibration,
            ::calib_msgs::arbicalib_msgs::Provenance,
            ::calib_msgs::arbicalib_msgs::ViewGravity,
            ::calib_msgs::builtin_interfaces::Duration,
            ::calib_msgs::builtin_interfaces::Time,
            ::calib_msgs::diagnostic_msgs::DiagnosticArray,
            ::calib_msgs::diagnostic_msgs::DiagnosticStatus,
            ::calib_msgs::diagnostic_msgs::KeyValue,
            ::calib_msgs::geometry_msgs::Point,
            ::calib_msgs::geometry_msgs::Pose,
            ::calib_msgs::geometry_msgs::PoseStamped,
            ::calib_msgs::geometry_msgs::PoseWithCovariance,
            ::calib_msgs::geometry_msgs::PoseWithCovarianceStamped,
            ::calib_msgs::geometry_msgs::Quaternion,
            ::calib_msgs::geometry_msgs::Transform,
            ::calib_msgs::geometry_msgs::TransformStamped,
            ::calib_msgs::geometry_msgs::Twist,
            ::calib_msgs::geometry_msgs::TwistWithCovariance,
            ::calib_msgs::geometry_msgs::Vector3,
            ::calib_msgs::geometry_msgs::Vector3Stamped,
            ::calib_msgs::nav_msgs::Odometry,
            ::calib_msgs::rosgraph_msgs::Clock,
            ::calib_msgs::sensor_msgs::CameraInfo,
            ::calib_msgs::sensor_msgs::CompressedImage,
            ::calib_msgs::sensor_msgs::Image,
            ::calib_msgs::sensor_msgs::Imu,
            ::calib_msgs::sensor_msgs::MagneticField,
            ::calib_msgs::sensor_msgs::NavSatFix,
            ::calib_msgs::sensor_msgs::NavSatStatus,
            ::calib_msgs::sensor_msgs::PointCloud2,
            ::calib_msgs::sensor_msgs::PointField,
            ::calib_msgs::sensor_msgs::RegionOfInterest,
            ::calib_msgs::sensor_msgs::srv::SetCameraInfoRequest,
            ::calib_msgs::sensor_msgs::srv::SetCameraInfoResponse,
            ::calib_msgs::std_msgs::Header,
            ::calib_msgs::std_msgs::StringMsg,
            ::calib_msgs::tf2_msgs::TFMessage,
        }
    };
}

/// Golden samples of one type (`tests/golden/cdr/<pkg>__<kind>__<Type>.json`) as JSON values.
pub fn golden_samples(ros_name: &str) -> Result<Vec<serde_json::Value>, String> {
    let path = golden_dir().join("cdr").join(format!("{}.json", ros_name.replace('/', "__")));
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// First place where two JSON values differ, as `path: left != right`; `None` when equal.
pub fn json_diff(path: &str, a: &serde_json::Value, b: &serde_json::Value) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in x {
                match y.get(k) {
                    Some(w) => {
                        if let Some(d) = json_diff(&format!("{path}.{k}"), v, w) {
                            return Some(d);
                        }
                    }
                    None => return Some(format!("{path}.{k}: missing on the right")),
                }
            }
            y.keys().find(|k| !x.contains_key(*k)).map(|k| format!("{path}.{k}: missing on the left"))
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Some(format!("{path}: length {} != {}", x.len(), y.len()));
            }
            x.iter().zip(y).enumerate().find_map(|(i, (v, w))| json_diff(&format!("{path}[{i}]"), v, w))
        }
        // Numbers compare by value: 3 (integer) and 3.0 (float) are the same field value.
        (Value::Number(x), Value::Number(y)) => {
            let same = match (x.as_i64(), y.as_i64(), x.as_u64(), y.as_u64()) {
                (Some(p), Some(q), _, _) => p == q,
                (_, _, Some(p), Some(q)) => p == q,
                _ => x.as_f64() == y.as_f64(),
            };
            (!same).then(|| format!("{path}: {x} != {y}"))
        }
        _ => (a != b).then(|| format!("{path}: {a} != {b}")),
    }
}
