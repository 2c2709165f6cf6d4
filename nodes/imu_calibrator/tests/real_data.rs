//! Real recordings (`../shared/data` beside the repository; fail, not skip, when missing).
//!
//! - sensor_fusion_mpu6050_hmc5883l set-2 (EUPL-1.2): the full-sphere rotation with the
//!   single-axis `rotate-ccw-*` and `roll-and-tilt-at-45-90` rotations, converted like the
//!   shipped `mcap_set2` bags (accelerometer `-9.80665 * g` into the ROS specific-force sign,
//!   magnetometer gauss * 1e-4 = tesla, gyroscope not provided) into one bag, recordings 1000 s
//!   apart, and calibrated by the node with the hand-held detector. Judged without ground
//!   truth: steadiness of the corrected field magnitude within each rotation recording against a
//!   standard 9-parameter ellipsoid fit and PyPI `magcal` on the same data, corrected
//!   accelerometer magnitude ~1 g in quasi-static stretches, steady field-gravity angle.
//! - robot_localization_bags (BSD-3): Imu only, no magnetometer: the node must say so.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use std::path::{Path, PathBuf};

use calib_bag::{BagWriter, Qos, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{Imu, MagneticField};
use common::{msg_correction, result_json, run_bag};
use nalgebra::{DMatrix, Matrix3, SymmetricEigen, Vector3};

#[path = "../../../crates/calib-imu/tests/common/set2.rs"]
mod set2;
use set2::{G0, ROTATIONS, STATIC, Series};

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

fn set2() -> PathBuf {
    set2::set2(&shared())
}

/// (accelerometer m/s^2 specific force, magnetometer T) of a recording.
fn recording(name: &str) -> (Series, Series) {
    set2::recording(&set2(), name)
}

fn write_bag(path: &Path, recs: &[(Series, Series)]) {
    let mut w = BagWriter::create(path, WriteOptions::default()).unwrap();
    w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu", Qos::SENSOR).unwrap();
    w.add_topic("/imu/mag", "sensor_msgs/msg/MagneticField", Qos::SENSOR).unwrap();
    let t0 = 1_700_000_000_000_000_000i64;
    for (k, (acc, mag)) in recs.iter().enumerate() {
        let off = t0 + k as i64 * 1_000_000_000_000;
        let mut ev: Vec<(i64, bool, Vector3<f64>)> = acc
            .iter()
            .map(|(t, v)| (off + (t * 1e9) as i64, true, *v))
            .chain(mag.iter().map(|(t, v)| (off + (t * 1e9) as i64, false, *v)))
            .collect();
        ev.sort_by_key(|e| e.0);
        for (ns, is_acc, v) in ev {
            let header = calib_msgs::std_msgs::Header { stamp: Time::from_nanos(ns), frame_id: "imu_link".into() };
            if is_acc {
                let mut m = Imu { header, linear_acceleration: calib_convert::imu::to_ros(&v), ..Default::default() };
                m.orientation_covariance[0] = -1.0;
                m.angular_velocity_covariance[0] = -1.0;
                w.write("/imu/data_raw", ns as u64, &m).unwrap();
            } else {
                let m = MagneticField { header, magnetic_field: calib_convert::imu::to_ros(&v), ..Default::default() };
                w.write("/imu/mag", ns as u64, &m).unwrap();
            }
        }
    }
    w.finish().unwrap();
}

/// Standard 9-parameter algebraic ellipsoid fit on raw samples (quadric with linear terms,
/// normalised to the unit sphere): returns `(T, c)` with calibrated = `T (y - c)`, `T`
/// symmetric. Samples are scaled to O(1) first for conditioning.
fn ellipsoid9(y: &[Vector3<f64>]) -> (Matrix3<f64>, Vector3<f64>) {
    let s = y.iter().map(|v| v.norm()).sum::<f64>() / y.len() as f64;
    let mut d = DMatrix::zeros(y.len(), 9);
    for (i, p) in y.iter().map(|v| v / s).enumerate() {
        let row = [
            p.x * p.x,
            p.y * p.y,
            p.z * p.z,
            2.0 * p.x * p.y,
            2.0 * p.x * p.z,
            2.0 * p.y * p.z,
            2.0 * p.x,
            2.0 * p.y,
            2.0 * p.z,
        ];
        for (j, v) in row.iter().enumerate() {
            d[(i, j)] = *v;
        }
    }
    // least squares  D q = 1
    let ones = nalgebra::DVector::from_element(y.len(), 1.0);
    let q = (d.transpose() * &d).cholesky().unwrap().solve(&(d.transpose() * ones));
    let a = Matrix3::new(q[0], q[3], q[4], q[3], q[1], q[5], q[4], q[5], q[2]);
    let beta = Vector3::new(q[6], q[7], q[8]);
    let c = -a.try_inverse().unwrap() * beta;
    let k = 1.0 + (c.transpose() * a * c)[0];
    let e = SymmetricEigen::new(a / k);
    let t =
        e.eigenvectors * Matrix3::from_diagonal(&e.eigenvalues.map(|v| v.abs().sqrt())) * e.eigenvectors.transpose();
    (t / s, c * s)
}

/// Coefficient of variation of the norms.
fn cv(v: &[Vector3<f64>]) -> f64 {
    let n: Vec<f64> = v.iter().map(|x| x.norm()).collect();
    let mean = n.iter().sum::<f64>() / n.len() as f64;
    (n.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n.len() as f64).sqrt() / mean
}

/// Indices of accelerometer samples in quasi-static stretches: the 0.5 s centred window has
/// every axis std below 0.03 g (hand tremor is ~0.01-0.02 g).
fn quasi_static(acc: &Series) -> Vec<usize> {
    let half = 25; // 100 Hz
    (half..acc.len().saturating_sub(half))
        .filter(|&i| {
            let w = &acc[i - half..i + half];
            let m = w.iter().map(|s| s.1).sum::<Vector3<f64>>() / w.len() as f64;
            let var = w.iter().map(|s| (s.1 - m).component_mul(&(s.1 - m))).sum::<Vector3<f64>>() / w.len() as f64;
            var.amax().sqrt() < 0.03 * G0
        })
        .collect()
}

#[test]
fn set2_rotations_calibrate_steadier_than_raw_and_magcal() {
    let recs: Vec<(Series, Series)> = ROTATIONS.iter().chain(&STATIC).map(|n| recording(n)).collect();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("set2.mcap");
    // calibrate on the rotations only; static recordings are evaluation data
    write_bag(&bag, &recs[..ROTATIONS.len()]);
    let out = dir.path().join("out");
    let o = run_bag(&bag, &out, &["detection_preset:=hand_held"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    eprintln!("{stderr}");
    let j = result_json(&out);
    let c = msg_correction(&j);
    // the 9-parameter ellipsoid fit on every magnetometer sample of the same rotations
    let all_mag: Vec<Vector3<f64>> = recs[..ROTATIONS.len()].iter().flat_map(|r| r.1.iter().map(|s| s.1)).collect();
    let (t9, c9) = ellipsoid9(&all_mag);
    let magcal = magcal_spreads();
    let mut lines = Vec::new();
    for (k, name) in ROTATIONS.iter().enumerate() {
        let (acc, mag) = &recs[k];
        let raw: Vec<Vector3<f64>> = mag.iter().map(|s| s.1).collect();
        let ours = cv(&raw.iter().map(|v| c.mag(v)).collect::<Vec<_>>());
        let ell = cv(&raw.iter().map(|v| t9 * (v - c9)).collect::<Vec<_>>());
        let mc = magcal.iter().find(|(n, _)| n == name).map(|x| x.1);
        // accelerometer in quasi-static stretches; field-gravity angle there
        let qs = quasi_static(acc);
        let acc_err: Vec<f64> = qs.iter().map(|&i| c.accel(&acc[i].1).norm() / G0 - 1.0).collect();
        let acc_rms = (acc_err.iter().map(|e| e * e).sum::<f64>() / acc_err.len().max(1) as f64).sqrt();
        let mut angles = Vec::new();
        for &i in qs.iter().step_by(5) {
            let t = acc[i].0;
            let jm = mag.partition_point(|s| s.0 < t).min(mag.len() - 1);
            let a = c.accel(&acc[i].1).normalize();
            let m = c.mag(&mag[jm].1).normalize();
            angles.push(a.dot(&m).clamp(-1.0, 1.0).acos().to_degrees());
        }
        let am = angles.iter().sum::<f64>() / angles.len().max(1) as f64;
        let asd = (angles.iter().map(|a| (a - am).powi(2)).sum::<f64>() / angles.len().max(1) as f64).sqrt();
        lines.push(format!(
            "{name:40} |m| cv: ours {:.5} ellipsoid9 {:.5} magcal {} | quasi-static {} samples: |a|/g rms err {:.4}, g-m angle {am:.2} +- {asd:.2} deg",
            ours,
            ell,
            mc.map_or("n/a".into(), |v| format!("{v:.5}")),
            qs.len(),
            acc_rms
        ));
        let raw_cv = cv(&raw);
        lines[k] += &format!(" | raw cv {raw_cv:.4}");
        // Ours fits every magnetometer sample (each with its own direction: an orthogonal-
        // distance ellipsoid) jointly with the quasi-static sets that fix the alignment and
        // the dip; the 9-parameter fit is algebraic on the same samples. Both are fitted on the
        // six recordings pooled and judged per recording, so neither minimises every row: a
        // 2 % margin. (Measured: ours 1-4 % below the ellipsoid on four rows, equal on one, and
        // 1.3 % above on rotate-ccw-around-y-pointing-left; a plain orthogonal-distance fit of
        // the same samples in numpy is 2 % above there too, and a fit of |v| - 1 in the
        // calibrated frame is equal there but above on full-sphere: no fit beats the algebraic
        // one on every row.) magcal (centre = sample mean, biased by the uneven coverage) is
        // far behind: no margin.
        assert!(ours < raw_cv, "{name}: ours {ours} not steadier than raw {raw_cv}");
        assert!(ours <= 1.02 * ell, "{name}: ours {ours} vs 9-parameter ellipsoid {ell}");
        if let Some(mc) = mc {
            assert!(ours <= mc, "{name}: ours {ours} vs magcal {mc}");
        }
        // the field-gravity angle is steady in the quasi-static stretches: its mean within
        // 2 degrees of the model's 90 deg + inclination, its spread below 3.5 degrees (hand-held
        // stretches with axis std up to 0.03 g: ~1.7 degrees of tilt noise on gravity alone;
        // measured 0.4-3.0 degrees)
        let model_angle = 90.0 + j["magnetic_dip"].as_f64().unwrap().to_degrees();
        if !angles.is_empty() {
            assert!((am - model_angle).abs() < 2.0 && asd < 3.5, "{name}: {am} +- {asd} vs {model_angle}");
        }
        // hand-held quasi-static stretches (0.5 s windows with axis std < 0.03 g still contain
        // tremor and linear acceleration): |a| = 1 g within 3 % RMS
        if !acc_err.is_empty() {
            assert!(acc_rms < 0.03, "{name}: {acc_rms}");
        }
    }
    // static recordings: accelerometer only
    let mut statics = Vec::new();
    for (k, name) in STATIC.iter().enumerate() {
        let acc = &recs[ROTATIONS.len() + k].0;
        let mean = acc.iter().map(|s| c.accel(&s.1).norm()).sum::<f64>() / acc.len() as f64;
        lines.push(format!("{name:40} static: mean corrected |a| = {:.4} g", mean / G0));
        statics.push((name, mean / G0));
    }
    eprintln!("{}", lines.join("\n"));
    // a still sensor: within 1.5 % of 1 g (measured: up to 0.8 %; the calibration comes from
    // hand-held quasi-static sets whose tremor biases the accelerometer scale slightly)
    for (name, g) in statics {
        assert!((g - 1.0).abs() < 0.015, "{name}: {g}");
    }
}

/// `(recording, coefficient of variation of |calibrated field|)` from
/// `scripts/imu/magcal_compare.py` (PyPI magcal fitted on all rotation samples). Empty when
/// `ARBICALIB_PYTHON` is not set, unless CI requires it.
fn magcal_spreads() -> Vec<(String, f64)> {
    let py = match std::env::var("ARBICALIB_PYTHON") {
        Ok(p) => p,
        Err(_) => {
            let required =
                std::env::var("ARBICALIB_REQUIRE_DDS").is_ok_and(|v| v == "1") || std::env::var("CI").is_ok();
            assert!(!required, "ARBICALIB_PYTHON must point to the venv python with magcal installed");
            eprintln!("ARBICALIB_PYTHON not set: magcal comparison not run");
            return Vec::new();
        }
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/imu/magcal_compare.py");
    let o = std::process::Command::new(py).arg(&script).arg(set2()).args(ROTATIONS).output().unwrap();
    assert!(o.status.success(), "magcal script failed: {}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["magcal_cv"].as_object().unwrap().iter().map(|(k, x)| (k.clone(), x.as_f64().unwrap())).collect()
}

/// One single-axis rotation alone covers too few directions: refused with the coverage reason.
#[test]
fn single_axis_rotation_alone_is_refused_for_coverage() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("z.mcap");
    write_bag(&bag, &[recording("rotate-ccw-around-z-pointing-up")]);
    let out = dir.path().join("out");
    let o = run_bag(&bag, &out, &["detection_preset:=hand_held"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("not observable") && stderr.contains("magnetometer directions span only"), "{stderr}");
    assert!(!out.join("result.json").exists());
}

#[test]
fn robot_localization_bags_without_magnetometer_say_so() {
    for bag in ["robot_localization_bags/husky_test1_mcap", "robot_localization_bags/jackal_test2_mcap"] {
        let path = shared().join(bag);
        assert!(path.exists(), "real data missing: {}", path.display());
        let dir = tempfile::tempdir().unwrap();
        // the recordings publish /imu/data: remap the input
        let o = common::bin()
            .args(["--no-progress", "--bag"])
            .arg(&path)
            .arg("--output-dir")
            .arg(dir.path())
            .args(["--ros-args", "-r", "imu/data_raw:=/imu/data"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{bag}: {stderr}");
        assert!(stderr.contains("no magnetometer data"), "{bag}: {stderr}");
        // and it did read the Imu messages (so the message is about the magnetometer, not a
        // wrong topic)
        assert!(!stderr.contains("(0 Imu messages)"), "{bag}: {stderr}");
    }
}
