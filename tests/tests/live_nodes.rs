//! Every calibrator node runs LIVE on DDS, fed by `calib play` of its fixture bag, inside a
//! loopback-only network namespace, watched by a real ROS 2 peer (rclpy on Fast DDS): it
//! answers `~/solve` (std_srvs/Trigger) with a result, publishes its latched outputs to a
//! late-joining reader (rclpy; Cyclone DDS for /tf_static), its corrected streams while running,
//! calls a camera driver's `set_camera_info` when asked, and the result it writes on SIGINT
//! agrees with `--bag` on the same bag. Node binaries are those `cargo test --workspace` builds
//! beside this test. Skipped when unshare or the Python venv is missing, unless
//! ARBICALIB_REQUIRE_DDS=1 (scripts/test.sh sets it).
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn root() -> PathBuf {
    arbicalib_tests::workspace_root()
}

fn bin(name: &str) -> PathBuf {
    arbicalib_tests::sibling_binary(name).unwrap_or_else(|e| panic!("{e} (cargo test --workspace builds it)"))
}

fn python() -> Option<PathBuf> {
    let py = std::env::var_os("ARBICALIB_PYTHON").map(PathBuf::from).unwrap_or(root().join(".venv/bin/python"));
    let ok = Command::new(&py).args(["-c", "import rclpy, cyclonedds, sensor_msgs.srv"]).output();
    ok.ok().filter(|o| o.status.success()).map(|_| py)
}

/// None (and the test returns) when DDS tests cannot run here and are not required.
fn dds_env() -> Option<PathBuf> {
    let why = match python() {
        None => "no python with rclpy and cyclonedds",
        Some(py) => {
            if Command::new("unshare").args(["-n", "true"]).status().map(|s| s.success()).unwrap_or(false) {
                return Some(py);
            }
            "unshare -n not permitted"
        }
    };
    assert!(std::env::var_os("ARBICALIB_REQUIRE_DDS").is_none(), "DDS test required but {why}");
    eprintln!("SKIPPED: {why}");
    None
}

struct Run {
    text: String,
    live: PathBuf,
    bag: PathBuf,
    _dir: tempfile::TempDir,
}

/// Run `node` in bag mode and live (played at `rate`) with the same `args`; the peer is told
/// `peer` (see scripts/dds/live_node_peer.py).
fn run(node: &str, bag: &str, rate: f64, peer: &str, args: &[&str]) -> Run {
    let py = dds_env().expect("checked by the caller");
    let dir = tempfile::tempdir().unwrap();
    let bag_path = root().join("bags").join(bag);
    let bag_out = dir.path().join("bag");
    let o = Command::new(bin(node))
        .args(["--no-progress", "--bag"])
        .arg(&bag_path)
        .arg("--output-dir")
        .arg(&bag_out)
        .args(args)
        .env("SOURCE_DATE_EPOCH", "1700000000")
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{node} --bag {bag}: {}", String::from_utf8_lossy(&o.stderr));
    let live_out = dir.path().join("live");
    let o = Command::new("timeout")
        .arg("400")
        .args(["unshare", "-n", "bash"])
        .arg(root().join("scripts/dds/netns_live_node.sh"))
        .arg(bin(node))
        .arg(bin("calib"))
        .arg(&bag_path)
        .arg(&live_out)
        .arg(&py)
        .arg(rate.to_string())
        .arg(format!("node={node},{peer}"))
        .args(args)
        .arg("-p")
        .arg("use_sim_time:=true")
        .current_dir(root())
        .output()
        .unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    eprintln!("{text}");
    for c in ["CHECK graph_visible ok", "CHECK bag_played ok", "CHECK solve_service ok", "NODE_EXIT 0", "PLAY_EXIT 0"] {
        assert!(text.contains(c), "{node}: missing `{c}`\n{text}");
    }
    assert!(!text.contains(" FAIL"), "{node}: a peer check failed\n{text}");
    Run { text, live: live_out, bag: bag_out, _dir: dir }
}

fn json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// Live and bag mode saw the same recorded messages; live delivery may reorder topics or, under
/// load, drop a best-effort sample. Either must move an estimate by far less than its own
/// reported uncertainty: half a standard deviation (or 1e-9 absolute for exact parameters).
fn same_within_half_sigma(what: &str, live: &[f64], bag: &[f64], std: &[f64]) {
    assert_eq!(live.len(), bag.len(), "{what}: lengths");
    for i in 0..live.len() {
        let tol = (0.5 * std[i]).max(1e-9);
        assert!(
            (live[i] - bag[i]).abs() <= tol,
            "{what}[{i}]: live {} vs bag {} (tolerance {tol}, std {})",
            live[i],
            bag[i],
            std[i]
        );
    }
}

#[test]
fn imu_calibrator_live() {
    if dds_env().is_none() {
        return;
    }
    let r = run(
        "imu_calibrator",
        "imu_benign.mcap",
        4.0,
        "count=/imu/data_corrected:Imu,count=/imu/mag_corrected:MagneticField",
        &["--ros-args", "--params-file", "config/imu_calibrator.yaml"],
    );
    assert!(r.text.contains("CHECK count /imu/data_corrected ok"), "{}", r.text);
    let (l, b) = (json(&r.live.join("result.json")), json(&r.bag.join("result.json")));
    same_within_half_sigma(
        "imu parameter_values",
        &floats(&l["parameter_values"]),
        &floats(&b["parameter_values"]),
        &floats(&b["parameter_std"]),
    );
    assert!(r.live.join("imu_filter_madgwick.yaml").is_file());
}

#[test]
fn sphere_calibrator_live() {
    if dds_env().is_none() {
        return;
    }
    let r = run(
        "sphere_calibrator",
        "sphere_basic.mcap",
        1.0,
        "latched=/sphere_calibrator/overlay:Image,tf_static",
        &["--ros-args", "--params-file", "config/sphere_calibrator.yaml"],
    );
    assert!(r.text.contains("CHECK cyclone_tf_static ok"), "{}", r.text);
    let (l, b) = (json(&r.live.join("result.json")), json(&r.bag.join("result.json")));
    let t = |v: &Value| {
        let t = &v["transform"]["transform"]["translation"];
        vec![t["x"].as_f64().unwrap(), t["y"].as_f64().unwrap(), t["z"].as_f64().unwrap()]
    };
    let cov = floats(&b["covariance"]);
    let std: Vec<f64> = (0..3).map(|i| cov[i * 7].sqrt()).collect();
    same_within_half_sigma("sphere translation", &t(&l), &t(&b), &std);
}

#[test]
fn multilidar_calibrator_live() {
    if dds_env().is_none() {
        return;
    }
    let r = run(
        "multilidar_calibrator",
        "multilidar_curve.mcap",
        2.0,
        "tf_static",
        &[
            "--ros-args",
            "--params-file",
            "config/multilidar_calibrator.yaml",
            "--params-file",
            "config/multilidar_calibrator_demo.yaml",
        ],
    );
    assert!(r.text.contains("CHECK cyclone_tf_static ok"), "{}", r.text);
    assert!(r.text.contains("'lidar_left')"), "/tf_static lacks a LiDAR\n{}", r.text);
    let (l, b) = (json(&r.live.join("extrinsics.json")), json(&r.bag.join("extrinsics.json")));
    let (ls, bs) = (l["sensors"].as_array().unwrap(), b["sensors"].as_array().unwrap());
    assert_eq!(ls.len(), 3);
    for (x, y) in ls.iter().zip(bs) {
        let name = y["name"].as_str().unwrap();
        let std = floats(&y["std_xyz_m_rot_rad"]);
        let (xl, xb) = (floats(&x["xyz_rpy_deg"]), floats(&y["xyz_rpy_deg"]));
        same_within_half_sigma(&format!("{name} xyz"), &xl[..3], &xb[..3], &std[..3]);
        let (ql, qb) = (floats(&x["quaternion_xyzw"]), floats(&y["quaternion_xyzw"]));
        let dot: f64 = ql.iter().zip(&qb).map(|(a, b)| a * b).sum();
        let angle = 2.0 * dot.abs().min(1.0).acos();
        let rot_std = (std[3] * std[3] + std[4] * std[4] + std[5] * std[5]).sqrt();
        assert!(angle <= 0.5 * rot_std + 1e-9, "{name}: live vs bag rotation {angle} rad (std {rot_std})");
    }
}

#[test]
fn perspective_calibrator_live_calls_set_camera_info() {
    if dds_env().is_none() {
        return;
    }
    let args = [
        "--ros-args",
        "-r",
        "fields/up:=/camera/fields/up",
        "-r",
        "fields/latitude:=/camera/fields/latitude",
        "-r",
        "fields/up_confidence:=/camera/fields/up_confidence",
        "-r",
        "fields/latitude_confidence:=/camera/fields/latitude_confidence",
        "-r",
        "camera_info:=/camera/camera_info",
        "-p",
        "field_source:=external",
        "-p",
        "model:=division",
        "-p",
        "set_camera_info_service:=/camera/set_camera_info",
        // The 8-frame fixture does not reach the stream's convergence criterion (the default
        // gate for storing a calibration in the driver); store after every solve here.
        "-p",
        "set_camera_info_when:=every_solve",
    ];
    let r = run(
        "perspective_calibrator",
        "perspective_fields.mcap",
        1.0,
        "latched=/perspective_calibrator/camera_info:CameraInfo,serve=/camera/set_camera_info",
        &args,
    );
    assert!(r.text.contains("CHECK set_camera_info_called ok"), "{}", r.text);
    let (l, b) = (json(&r.live.join("result.json")), json(&r.bag.join("result.json")));
    same_within_half_sigma(
        "perspective model_params",
        &floats(&l["model_params"]),
        &floats(&b["model_params"]),
        &floats(&b["model_param_std"]),
    );
    // What the driver was sent is the calibration the node published.
    let fx = floats(&l["camera_info"]["k"])[0];
    let line = r.text.lines().find(|s| s.contains("CHECK set_camera_info_called ok")).unwrap();
    let sent: f64 = line.split("fx=").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap();
    assert!((sent - fx).abs() < 1e-3, "driver got fx {sent}, result has {fx}");
}
