//! Live DDS against a real ROS 2 node (rclpy on rmw_fastrtps_cpp), inside a loopback-only
//! network namespace (`unshare -n`). Skipped (with a message) when unshare or the rclpy venv
//! is not available; set ARBICALIB_REQUIRE_DDS=1 to make that a failure.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers outside #[test] fns
use std::path::{Path, PathBuf};
use std::process::Command;

fn venv_python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let py = std::env::var_os("ARBICALIB_PYTHON").map(PathBuf::from).unwrap_or(root.join(".venv/bin/python"));
    let ok =
        Command::new(&py).args(["-c", "import rclpy, sensor_msgs, geometry_msgs, diagnostic_msgs, std_srvs"]).output();
    ok.ok().filter(|o| o.status.success()).map(|_| py)
}

fn skip(why: &str) {
    assert!(std::env::var_os("ARBICALIB_REQUIRE_DDS").is_none(), "DDS test required but {why}");
    eprintln!("SKIPPED: {why}");
}

#[test]
fn rclpy_peer_feeds_node_lists_sets_params_and_gets_latched_result() {
    let Some(py) = venv_python() else { return skip("no python with rclpy (see .ci/setup-venv.sh)") };
    if Command::new("unshare").args(["-n", "true"]).status().map(|s| !s.success()).unwrap_or(true) {
        return skip("unshare -n not permitted");
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/dds/netns_rclpy.sh");
    let o = Command::new("timeout")
        .arg("150")
        .args(["unshare", "-n", "bash"])
        .arg(&script)
        .arg(env!("CARGO_BIN_EXE_example_calibrator"))
        .arg(&out)
        .arg(&py)
        .output()
        .unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    for c in [
        "graph_visible",
        "type_mismatch_reported",
        "matched",
        "param_services",
        "param_list",
        "param_get",
        "param_set",
        "param_set_out_of_range_refused",
        "solve_service",
        "solve_not_ready",
        "solve_service_result",
        "late_joiner_latched",
        "diagnostics",
        "result_publisher_latched",
    ] {
        assert!(text.contains(&format!("CHECK {c} ok")), "check {c} failed:\n{text}");
    }
    assert!(text.contains("NODE_EXIT 0"), "{text}");
    for f in ["result.yaml", "result.json", "output.mcap"] {
        assert!(out.join(f).is_file(), "{f} missing\n{text}");
    }
    // Bad inputs over DDS were counted and the node kept running to a result.
    let y = std::fs::read_to_string(out.join("result.yaml")).unwrap();
    assert!(y.contains("source: 0"), "{y}");
    // The three well-formed PointCloud2 messages rclpy published were decoded (the malformed
    // one was not).
    assert!(y.contains("3 point clouds validated"), "{y}");
    let log = std::fs::read_to_string(dir.path().join("out.node.log")).unwrap_or_default();
    for r in ["non_finite", "time_backwards", "image_too_short", "cloud_missing_field"] {
        assert!(log.contains(r), "{r} not reported:\n{log}");
    }
}
