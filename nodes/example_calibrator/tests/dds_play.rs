//! `calib play` of a bag into the live node gives the same result as `--bag` on the same bag, and a
//! late-joining Cyclone DDS reader still receives /tf_static. Loopback-only netns; skipped when
//! unshare or the Python venv (cyclonedds) is missing unless ARBICALIB_REQUIRE_DDS=1.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers outside #[test] fns
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn python() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let py = std::env::var_os("ARBICALIB_PYTHON").map(PathBuf::from).unwrap_or(root.join(".venv/bin/python"));
    let ok = Command::new(&py).args(["-c", "import cyclonedds"]).output();
    ok.ok().filter(|o| o.status.success()).map(|_| py)
}

fn skip(why: &str) {
    assert!(std::env::var_os("ARBICALIB_REQUIRE_DDS").is_none(), "DDS test required but {why}");
    eprintln!("SKIPPED: {why}");
}

/// The `calib` CLI binary, built beside this package's binaries by `cargo test --workspace`.
fn calib_bin() -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_example_calibrator")).with_file_name("calib");
    assert!(
        p.is_file(),
        "{} not built: run the workspace tests (cargo test --workspace) or cargo build -p calib",
        p.display()
    );
    p
}

fn values(dir: &Path) -> Vec<f64> {
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("result.json")).unwrap()).unwrap();
    j["parameter_values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
}

#[test]
fn play_into_live_node_matches_bag_mode_and_cyclone_gets_tf_static() {
    let Some(py) = python() else { return skip("no python with cyclonedds") };
    if Command::new("unshare").args(["-n", "true"]).status().map(|s| !s.success()).unwrap_or(true) {
        return skip("unshare -n not permitted");
    }
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    common::write_bag(&bag, 600, false); // 3 s at 200 Hz
    let bag_out = dir.path().join("bag");
    let o = Command::new(env!("CARGO_BIN_EXE_example_calibrator"))
        .args(["--no-progress", "--bag"])
        .arg(&bag)
        .arg("--output-dir")
        .arg(&bag_out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let live_out = dir.path().join("live");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/dds/netns_play.sh");
    let o = Command::new("timeout")
        .arg("150")
        .args(["unshare", "-n", "bash"])
        .arg(&script)
        .arg(env!("CARGO_BIN_EXE_example_calibrator"))
        .arg(calib_bin())
        .arg(&bag)
        .arg(&live_out)
        .arg(&py)
        .output()
        .unwrap();
    let text = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("CHECK cyclone_tf_static ok"), "{text}");
    assert!(text.contains("NODE_EXIT 0"), "{text}");
    let (a, b) = (values(&bag_out), values(&live_out));
    // Same samples in the same order give the same floating-point sums: equal to rounding.
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-12 * x.abs().max(1e-3), "bag {a:?} vs live {b:?}\n{text}");
    }
}
