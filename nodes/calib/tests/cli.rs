//! Process-boundary tests of the `calib` binary.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::PathBuf;
use std::process::Command;

fn calib() -> Command {
    Command::new(env!("CARGO_BIN_EXE_calib"))
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn shipped_fixture_is_reproducible_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("basic.mcap");
    let st =
        calib().args(["synth", "basic", "-o"]).arg(&out).args(["--seed", "1", "--duration", "2"]).status().unwrap();
    assert!(st.success());
    let a = std::fs::read(&out).unwrap();
    let b = std::fs::read(repo().join("bags/basic.mcap")).unwrap();
    assert!(a == b, "bags/basic.mcap differs from a fresh `calib synth basic --seed 1 --duration 2`");
}

#[test]
fn inspect_reports_topics_counts_and_ground_truth() {
    let o = calib().arg("inspect").arg(repo().join("bags/basic.mcap")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8(o.stdout).unwrap();
    assert!(s.contains("Messages:          440"), "{s}");
    assert!(s.contains("Topic: /imu/data_raw | Type: sensor_msgs/msg/Imu | Count: 400"), "{s}");
    assert!(s.contains("Rate: 200.00 Hz"), "{s}");
    assert!(s.contains("Decode failures:   none"), "{s}");
    assert!(s.contains("ground_truth"), "{s}");
}

#[test]
fn damaged_bag_is_exit_code_1_with_offset() {
    let dir = tempfile::tempdir().unwrap();
    let full = std::fs::read(repo().join("bags/basic.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &full[..full.len() * 3 / 4]).unwrap();
    let o = calib().arg("inspect").arg(&cut).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("truncated at offset"), "{err}");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("Topic: /imu/data_raw"), "messages before the cut are still reported: {out}");
}

#[test]
fn usage_errors_are_exit_code_2_and_unknown_scenario_1() {
    let o = calib().arg("frobnicate").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let dir = tempfile::tempdir().unwrap();
    let o = calib().args(["synth", "nope", "-o"]).arg(dir.path().join("x.mcap")).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown scenario"));
    let o = calib().arg("inspect").arg(dir.path().join("missing.mcap")).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
}
