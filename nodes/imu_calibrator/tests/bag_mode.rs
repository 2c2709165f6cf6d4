//! The real binary in bag mode on `calib synth imu-*` bags, checked against their ground truth.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use calib_bag::{BagReader, BagWriter, Qos, ReadOptions, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{Imu, MagneticField};
use calib_synth::imu::generate_recording;
use calib_synth::imu_bag;
use common::{msg_correction, params, result_json, run_bag, topic_counts};
use nalgebra::Vector3;

const G0: f64 = 9.80665;

#[test]
fn benign_bag_recovers_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("benign.mcap");
    let seed = 3;
    imu_bag::write("imu-benign", &bag, seed, None).unwrap().unwrap();
    let sc = imu_bag::scenario("imu-benign", None).unwrap();
    let truth = generate_recording(&sc, seed).truth;
    let out = dir.path().join("out");
    let o = run_bag(&bag, &out, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let j = result_json(&out);
    let p = params(&j);
    assert_eq!(j["sets_used"].as_u64().unwrap(), 24, "{stderr}");
    // Every parameter within 5 reported standard deviations of the truth. The stds come from
    // the Fisher information of ~24 x 250 accelerometer (sigma ~0.015 m/s^2) and 24 x 125
    // magnetometer samples (sigma ~0.2 uT); the calib-imu tests check that they are calibrated
    // (z-score RMS ~1), so 5 sigma is a 1e-6 per-parameter false alarm rate.
    let within = |name: &str, est: f64, tru: f64, sd: f64| {
        assert!(sd > 0.0 && (est - tru).abs() <= 5.0 * sd, "{name}: {est} vs {tru} (std {sd})\n{stderr}");
    };
    for r in 0..3 {
        for c in r..3 {
            within("K_a", p.ka[(r, c)], truth.accel_gain[(r, c)], p.ka_std[(r, c)]);
        }
        for c in 0..3 {
            within("K_m", p.km[(r, c)], truth.mag_gain[(r, c)], p.km_std[(r, c)]);
        }
        within("b_a", p.ba[r], truth.accel_bias[r], p.ba_std[r]);
        within("b_m", p.bm[r], truth.mag_bias[r], p.bm_std[r]);
    }
    within("inclination", p.inclination_rad, -truth.dip_rad, p.inclination_std);
    // and the stds themselves are as small as the noise allows (sigma / sqrt(N) times a
    // geometry factor of a few): b_a std < 2 mg, b_m std < 0.1 uT, inclination std < 0.05 deg
    assert!(p.ba_std.amax() < 2e-3 * G0 && p.bm_std.amax() < 1e-7, "{:?} {:?}", p.ba_std, p.bm_std);
    assert!(p.inclination_std.to_degrees() < 0.05);
    // files
    let madgwick = std::fs::read_to_string(out.join("imu_filter_madgwick.yaml")).unwrap();
    assert!(madgwick.contains("mag_bias_x:") && madgwick.contains("mag_bias_z:") && madgwick.contains("Soft iron"));
    let png = std::fs::read(out.join("imu_report.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000, "{} bytes", png.len());
    // output.mcap: the corrected streams for the whole bag, at the inputs' stamps
    let counts_in = topic_counts(&bag);
    let counts_out = topic_counts(&out.join("output.mcap"));
    assert_eq!(counts_out.get("/imu/data_corrected"), counts_in.get("/imu/data_raw"), "{counts_out:?}");
    assert_eq!(counts_out.get("/imu/mag_corrected"), counts_in.get("/imu/mag"), "{counts_out:?}");
    for t in ["/imu_calibrator/result", "/imu_calibrator/progress", "/diagnostics"] {
        assert!(counts_out.contains_key(t), "{t} missing: {counts_out:?}");
    }
    // corrected magnitudes: the simulated specific force is g everywhere (rotations without
    // linear acceleration) and the field has unit direction times field_norm. Per-sample noise
    // is 1.5 mg and 0.4 %, so the RMS deviation of the norms is about that: allow 2x.
    let field_norm = j["field_norm"].as_f64().unwrap();
    let mut r = BagReader::open(out.join("output.mcap"), ReadOptions::default()).unwrap();
    let (mut da, mut na, mut dm, mut nm) = (0.0, 0.0, 0.0, 0.0);
    while let Some(m) = r.next() {
        let m = m.unwrap();
        if m.channel.topic == "/imu/data_corrected" {
            let i: Imu = m.decode().unwrap();
            let a = Vector3::new(i.linear_acceleration.x, i.linear_acceleration.y, i.linear_acceleration.z);
            da += (a.norm() / G0 - 1.0).powi(2);
            na += 1.0;
            assert_eq!(m.log_time, i.header.stamp.as_nanos() as u64);
        } else if m.channel.topic == "/imu/mag_corrected" {
            let f: MagneticField = m.decode().unwrap();
            let v = Vector3::new(f.magnetic_field.x, f.magnetic_field.y, f.magnetic_field.z);
            dm += (v.norm() / field_norm - 1.0).powi(2);
            nm += 1.0;
        }
    }
    let (ra, rm) = ((da / na).sqrt(), (dm / nm).sqrt());
    assert!(ra < 3e-3 && rm < 8e-3, "corrected norm RMS deviation: accel {ra}, mag {rm}");
    // the message-convention correction in result.json gives the same corrected readings
    let mc = msg_correction(&j);
    let raw_a = truth.accel_gain * Vector3::new(0.0, 0.6, 0.8) + truth.accel_bias;
    assert!((mc.accel(&raw_a).norm() / G0 - 1.0).abs() < 2e-3);
    let raw_m = truth.mag_gain * Vector3::new(0.0, 0.6, 0.8) + truth.mag_bias;
    assert!((mc.mag(&raw_m).norm() / field_norm - 1.0).abs() < 5e-3);
}

#[test]
fn same_bag_twice_gives_identical_results() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b.mcap");
    imu_bag::write("imu-benign", &bag, 5, Some(60.0)).unwrap().unwrap();
    let a = run_bag(&bag, &dir.path().join("a"), &["write_report_png:=false"]);
    let b = run_bag(&bag, &dir.path().join("b"), &["write_report_png:=false"]);
    assert!(a.status.success() && b.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let ya = std::fs::read(dir.path().join("a/result.yaml")).unwrap();
    let yb = std::fs::read(dir.path().join("b/result.yaml")).unwrap();
    assert_eq!(ya, yb);
}

#[test]
fn tilt_limited_bag_is_refused_with_the_specific_reason() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("tilt.mcap");
    imu_bag::write("imu-tilt-limited", &bag, 2, None).unwrap().unwrap();
    let o = run_bag(&bag, &dir.path().join("out"), &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    // gravity within 30 deg of body +z in all 24 holds: the cap radius is below the 40 deg gate
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("degrees of level"), "{stderr}");
    assert!(stderr.contains("accelerometer z gain not observable"), "{stderr}");
}

#[test]
fn too_few_sets_are_refused_with_the_count() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("few.mcap");
    // 7 holds of 4 s (3 s hold + 1 s rotation)
    imu_bag::write("imu-benign", &bag, 1, Some(29.0)).unwrap().unwrap();
    let o = run_bag(&bag, &dir.path().join("out"), &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("only 7 static sets"), "{stderr}");
}

#[test]
fn disturbed_sets_are_rejected_as_outliers() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("dist.mcap");
    let seed = 4;
    imu_bag::write("imu-disturbed", &bag, seed, None).unwrap().unwrap();
    let truth = generate_recording(&imu_bag::scenario("imu-disturbed", None).unwrap(), seed).truth;
    let out = dir.path().join("out");
    let o = run_bag(&bag, &out, &["write_report_png:=false"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let j = result_json(&out);
    // +5 % of the field in 2 of 24 sets is ~2.5 uT, > 50 sigma of a set mean: both are removed
    assert_eq!(j["sets_rejected"].as_u64().unwrap(), 2, "{stderr}");
    assert_eq!(j["sets_used"].as_u64().unwrap(), 22);
    let p = params(&j);
    for k in 0..3 {
        assert!((p.bm[k] - truth.mag_bias[k]).abs() <= 5.0 * p.bm_std[k], "{} vs {}", p.bm[k], truth.mag_bias[k]);
    }
}

fn imu_msg(t: f64, a: Vector3<f64>) -> Imu {
    let mut m = Imu::default();
    m.header.stamp = Time::from_nanos(stamp(t));
    m.header.frame_id = "imu_link".into();
    m.linear_acceleration = calib_convert::imu::to_ros(&a);
    m.angular_velocity_covariance[0] = -1.0;
    m
}

fn mag_msg(t: f64, v: Vector3<f64>) -> MagneticField {
    let mut m = MagneticField::default();
    m.header.stamp = Time::from_nanos(stamp(t));
    m.magnetic_field = calib_convert::imu::to_ros(&v);
    m
}

fn stamp(t: f64) -> i64 {
    imu_bag::START_NS + (t * 1e9).round() as i64
}

/// Write a benign recording (seed) through `edit`, which sees every message in time order
/// (`(t, is_imu, reading)`) and writes whatever it wants with the writer.
fn write_edited(
    path: &std::path::Path,
    seed: u64,
    mut edit: impl FnMut(&mut BagWriter, usize, f64, bool, Vector3<f64>),
) -> calib_synth::imu::ImuTruth {
    let sc = imu_bag::scenario("imu-benign", None).unwrap();
    let rec = generate_recording(&sc, seed);
    let mut w = BagWriter::create(path, WriteOptions::default()).unwrap();
    w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu", Qos::SENSOR).unwrap();
    w.add_topic("/imu/mag", "sensor_msgs/msg/MagneticField", Qos::SENSOR).unwrap();
    let mut events: Vec<(f64, bool, Vector3<f64>)> =
        rec.accel.iter().map(|&(t, a)| (t, true, a)).chain(rec.mag.iter().map(|&(t, v)| (t, false, v))).collect();
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (k, &(t, is_imu, v)) in events.iter().enumerate() {
        edit(&mut w, k, t, is_imu, v);
    }
    w.finish().unwrap();
    rec.truth
}

fn write_plain(w: &mut BagWriter, t: f64, is_imu: bool, v: Vector3<f64>) {
    if is_imu {
        w.write("/imu/data_raw", stamp(t) as u64, &imu_msg(t, v)).unwrap();
    } else {
        w.write("/imu/mag", stamp(t) as u64, &mag_msg(t, v)).unwrap();
    }
}

/// A benign recording with bad messages mixed in: NaN, zero field, saturated accelerometer,
/// stamps going backwards, duplicated magnetometer messages.
#[test]
fn bad_input_is_counted_and_the_node_keeps_going() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bad.mcap");
    let mut bad = 0;
    let truth = write_edited(&bag, 6, |w, k, t, is_imu, v| {
        write_plain(w, t, is_imu, v);
        let log = stamp(t) as u64;
        if k % 997 == 0 {
            w.write("/imu/data_raw", log, &imu_msg(t + 1e-4, Vector3::new(f64::NAN, 0.0, 9.8))).unwrap();
            w.write("/imu/mag", log, &mag_msg(t + 1e-4, Vector3::zeros())).unwrap();
            w.write("/imu/data_raw", log, &imu_msg(t - 5.0, v)).unwrap(); // backwards
            w.write("/imu/data_raw", log, &imu_msg(t + 2e-4, Vector3::new(500.0, 0.0, 0.0))).unwrap(); // saturated
            bad += 4;
        }
        if !is_imu && k % 301 == 0 {
            // the same message twice
            w.write("/imu/mag", log, &mag_msg(t, v)).unwrap();
            bad += 1;
        }
    });
    assert!(bad > 40);
    let out = dir.path().join("out");
    let o = run_bag(&bag, &out, &["write_report_png:=false"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    for r in ["non_finite", "zero_vector", "time_backwards", "saturated", "duplicate_stamp"] {
        assert!(stderr.contains(r), "summary lacks {r}: {stderr}");
    }
    let j = result_json(&out);
    assert_eq!(j["sets_used"].as_u64().unwrap(), 24, "{stderr}");
    let p = params(&j);
    for k in 0..3 {
        assert!((p.ba[k] - truth.accel_bias[k]).abs() <= 5.0 * p.ba_std[k]);
    }
}

/// The magnetometer stops publishing at 70 % of the recording and the Imu pauses for 2.5 s:
/// both are reported (result notes) and the sets before the stop still calibrate.
#[test]
fn sensor_that_stops_publishing_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("stop.mcap");
    let sc = imu_bag::scenario("imu-benign", None).unwrap();
    let t_end = generate_recording(&sc, 8).accel.last().unwrap().0;
    let (t_stop, pause) = (0.7 * t_end, (0.3 * t_end, 0.3 * t_end + 2.5));
    write_edited(&bag, 8, |w, _, t, is_imu, v| {
        let dropped = if is_imu { t >= pause.0 && t < pause.1 } else { t >= t_stop };
        if !dropped {
            write_plain(w, t, is_imu, v);
        }
    });
    let out = dir.path().join("out");
    let o = run_bag(&bag, &out, &["write_report_png:=false"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let j = result_json(&out);
    let notes: Vec<&str> = j["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    let all = notes.join("\n");
    assert!(all.contains("magnetometer stopped publishing"), "{all}");
    assert!(all.contains("accelerometer paused 1 times"), "{all}");
    // 24 holds; ~30 % after the stop and one near the pause are lost
    let used = j["sets_used"].as_u64().unwrap();
    assert!((12..=18).contains(&used), "{used}: {stderr}");
}

/// A magnetometer that never moves (stuck at one reading) is refused with the reason.
#[test]
fn magnetometer_that_never_moves_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("stuck.mcap");
    let stuck = Vector3::new(20e-6, -5e-6, 40e-6);
    write_edited(&bag, 9, |w, _, t, is_imu, v| write_plain(w, t, is_imu, if is_imu { v } else { stuck }));
    let o = run_bag(&bag, &dir.path().join("out"), &["write_report_png:=false"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("magnetometer directions span only 0.0 degrees"), "{stderr}");
}
