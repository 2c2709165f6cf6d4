//! The real binary in bag mode: result files, output.mcap contents, exit codes, bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers outside #[test] fns
mod common;

use std::process::Command;

use calib_bag::{BagReader, ReadOptions};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_example_calibrator"));
    c.env("SOURCE_DATE_EPOCH", "1700000000");
    c
}

#[test]
fn bag_mode_writes_result_files_and_recording() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    common::write_bag(&bag, 1000, true);
    let out = dir.path().join("out");
    let o = bin().args(["--no-progress", "--bag"]).arg(&bag).arg("--output-dir").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    for f in ["result.yaml", "result.json", "output.mcap"] {
        assert!(out.join(f).is_file(), "{f} missing; {stderr}");
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let names = json["parameter_names"].as_array().unwrap();
    let values = json["parameter_values"].as_array().unwrap();
    for (i, truth) in common::GYRO_BIAS.iter().enumerate() {
        assert_eq!(names[i].as_str().unwrap(), ["gyro_bias_x", "gyro_bias_y", "gyro_bias_z"][i]);
        // noise 0.002 rad/s over 1000 samples: std of the mean 6.3e-5; 5 sigma.
        let v = values[i].as_f64().unwrap();
        assert!((v - truth).abs() < 3.2e-4, "gyro bias {i}: {v} vs {truth}");
    }
    let noise = values[3].as_f64().unwrap();
    assert!((noise - common::GYRO_NOISE).abs() < 0.0003, "noise {noise}"); // ~2.2% std at n=1000
    assert_eq!(json["provenance"]["source"], 1);
    assert_eq!(json["provenance"]["solve_time"]["sec"], 1700000000);
    // Bad inputs were counted and named in the summary.
    for r in ["non_finite", "time_backwards", "image_too_short", "cloud_missing_field"] {
        assert!(stderr.contains(r), "summary lacks {r}: {stderr}");
    }
    // output.mcap holds what the node publishes under its live names.
    let mut r = BagReader::open(out.join("output.mcap"), ReadOptions::default()).unwrap();
    let mut topics = std::collections::BTreeMap::<String, u32>::new();
    let mut tf_transforms = 0;
    while let Some(m) = r.next() {
        let m = m.unwrap();
        if m.channel.topic == "/tf_static" {
            let tf: calib_msgs::tf2_msgs::TFMessage = m.decode().unwrap();
            tf_transforms = tf.transforms.len();
            assert_eq!(tf.transforms[0].header.frame_id, "imu_level");
            assert_eq!(tf.transforms[0].child_frame_id, "imu_link");
        }
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
    }
    for t in ["/example_calibrator/result", "/example_calibrator/progress", "/diagnostics", "/tf_static"] {
        assert!(topics.contains_key(t), "{t} not recorded: {topics:?}");
    }
    assert_eq!(tf_transforms, 1);
}

#[test]
fn same_bag_twice_gives_identical_results() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    common::write_bag(&bag, 600, false);
    let mut outs = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("o{k}"));
        let o = bin().args(["--no-progress", "--bag"]).arg(&bag).arg("--output-dir").arg(&out).output().unwrap();
        assert!(o.status.success());
        outs.push(std::fs::read(out.join("result.yaml")).unwrap());
    }
    assert_eq!(outs[0], outs[1]);
}

#[test]
fn not_enough_data_exits_1_with_reason() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    common::write_bag(&bag, 100, false);
    let o = bin()
        .args(["--no-progress", "--bag"])
        .arg(&bag)
        .arg("--output-dir")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("NO RESULT") && stderr.contains("100/500"), "{stderr}");
}

#[test]
fn params_file_and_bad_params() {
    let cfg = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/example_calibrator.yaml");
    let o = bin().args(["--print-params", "--ros-args", "--params-file"]).arg(&cfg).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("min_samples: 500"));
    let o = bin().args(["--print-params", "--ros-args", "-p", "gravity_m_s2:=12.0"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("gravity_m_s2") && e.contains("[9.7, 9.9]"), "{e}");
    let o = bin().args(["--print-params", "--ros-args", "-p", "min_sample:=3"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("\"min_sample\""));
    // Remapping applies in bag mode too.
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    common::write_bag(&bag, 600, false);
    let o = bin()
        .args(["--no-progress", "--bag"])
        .arg(&bag)
        .arg("--output-dir")
        .arg(dir.path().join("o"))
        .args(["--ros-args", "-r", "imu/data_raw:=/nothing_here", "-r", "__ns:=/robot7"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nothing_here"));
}
