//! `calib synth imu-*` scenarios written as rosbag2 MCAP bags, with ground truth as JSON in
//! the bag's custom_data (key `ground_truth`).
//!
//! Topics: `/imu/data_raw` (sensor_msgs/Imu: specific force and angular rate, orientation "not
//! provided") and `/imu/mag` (sensor_msgs/MagneticField, tesla), frame `imu_link`, both stamped
//! and logged at the sample time from [`START_NS`]. The ground truth uses the conventions of
//! [`crate::imu`]: raw = gain * unit + bias, row-major gains, dip = field elevation (rad,
//! negative below the horizon).
use std::path::Path;

use calib_bag::{BagError, BagWriter, Qos, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::Vector3 as RosVector3;
use calib_msgs::sensor_msgs::{Imu, MagneticField};
use calib_msgs::std_msgs::Header;
use nalgebra::{Matrix3, Vector3};

use crate::imu::{ImuRecording, ImuScenario, NoiseShape, generate_recording};

/// Scenarios this module writes: (name, what it holds).
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "imu-benign",
        "IMU accel+gyro 100 Hz + magnetometer 50 Hz, 24 holds of 3 s over the sphere, spec C.9 benign noise",
    ),
    ("imu-anisotropic", "as imu-benign with the spec's hard-case noise: anisotropic covariances, 3 mg / 0.8 %"),
    (
        "imu-tilt-limited",
        "as imu-benign but gravity always within 30 deg of body z: accelerometer z gain not observable",
    ),
    ("imu-disturbed", "as imu-benign with a +5 % magnetic disturbance in holds 5 and 17 (outlier sets)"),
];

/// Start of every bag (ns since the epoch).
pub const START_NS: i64 = 1_765_000_000_000_000_000;
/// Frame of both sensors.
pub const FRAME: &str = "imu_link";
/// Hold and transition lengths of the scenarios (s).
const HOLD_S: f64 = 3.0;
const TRANSITION_S: f64 = 1.0;
/// Holds when no duration is given.
const DEFAULT_SETS: usize = 24;

/// The scenario behind `name` (`None` if not one of [`SCENARIOS`]). `duration_s` sets the
/// number of holds (`duration / 4 s`, at least 1).
pub fn scenario(name: &str, duration_s: Option<f64>) -> Option<ImuScenario> {
    let sets = duration_s
        .map(|d| ((d - TRANSITION_S) / (HOLD_S + TRANSITION_S)).floor().max(1.0) as usize)
        .unwrap_or(DEFAULT_SETS);
    let mut sc = ImuScenario::benign(sets, 300);
    sc.hold_s = HOLD_S;
    sc.transition_s = TRANSITION_S;
    sc.accel_rate_hz = 100.0;
    sc.mag_rate_hz = 50.0;
    match name {
        "imu-benign" => {}
        "imu-anisotropic" => {
            let hard = ImuScenario::hard(sets, 300);
            sc.accel_sigma_m_s2 = hard.accel_sigma_m_s2;
            sc.mag_sigma_t = hard.mag_sigma_t;
            sc.noise = NoiseShape::Anisotropic;
        }
        "imu-tilt-limited" => sc.tilt_limit_deg = Some(30.0),
        "imu-disturbed" => sc.disturbed_sets = vec![5, 17].into_iter().filter(|&i| i < sets).collect(),
        _ => return None,
    }
    Some(sc)
}

fn ros(v: &Vector3<f64>) -> RosVector3 {
    RosVector3 { x: v.x, y: v.y, z: v.z }
}

fn row_major(m: &Matrix3<f64>) -> Vec<f64> {
    (0..3).flat_map(|r| (0..3).map(move |c| m[(r, c)])).collect()
}

fn ns_at(t_s: f64) -> i64 {
    START_NS + (t_s * 1e9).round() as i64
}

/// Ground truth of a recording as JSON (gains row-major; SI units).
pub fn truth_json(name: &str, seed: u64, sc: &ImuScenario, rec: &ImuRecording) -> serde_json::Value {
    let t = &rec.truth;
    serde_json::json!({
        "scenario": name,
        "seed": seed,
        "convention": "raw = gain * unit + bias; gains row-major; dip = field elevation above the horizon (rad)",
        "accel_gain_m_s2": row_major(&t.accel_gain),
        "accel_bias_m_s2": [t.accel_bias.x, t.accel_bias.y, t.accel_bias.z],
        "mag_gain_t": row_major(&t.mag_gain),
        "mag_bias_t": [t.mag_bias.x, t.mag_bias.y, t.mag_bias.z],
        "dip_rad": t.dip_rad,
        "accel_noise_cov_m2_s4": row_major(&t.accel_cov),
        "mag_noise_cov_t2": row_major(&t.mag_cov),
        "holds_s": t.holds_s.iter().map(|(a, b)| [*a, *b]).collect::<Vec<_>>(),
        "body_from_earth_xyzw": t.body_from_earth.iter().map(|q| [q.i, q.j, q.k, q.w]).collect::<Vec<_>>(),
        "num_sets": sc.num_sets,
        "accel_rate_hz": sc.accel_rate_hz,
        "mag_rate_hz": sc.mag_rate_hz,
        "tilt_limit_deg": sc.tilt_limit_deg,
        "disturbed_sets": sc.disturbed_sets,
        "start_ns": START_NS,
    })
}

/// Write scenario `name` to `path`; `None` when `name` is not one of [`SCENARIOS`].
/// Returns the number of messages written.
pub fn write(name: &str, path: &Path, seed: u64, duration_s: Option<f64>) -> Option<Result<u64, BagError>> {
    let sc = scenario(name, duration_s)?;
    Some(write_scenario(name, &sc, path, seed))
}

/// Write any [`ImuScenario`] (used by [`write`] and by tests that vary it).
pub fn write_scenario(name: &str, sc: &ImuScenario, path: &Path, seed: u64) -> Result<u64, BagError> {
    let rec = generate_recording(sc, seed);
    let mut w = BagWriter::create(path, WriteOptions::default())?;
    w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu", Qos::SENSOR)?;
    w.add_topic("/imu/mag", "sensor_msgs/msg/MagneticField", Qos::SENSOR)?;
    let header = |t: f64| Header { stamp: Time::from_nanos(ns_at(t)), frame_id: FRAME.into() };
    let var = |s: f64| [s * s, 0.0, 0.0, 0.0, s * s, 0.0, 0.0, 0.0, s * s];
    // merge the two streams by time so the bag is in log-time order
    let (mut ia, mut im) = (0, 0);
    while ia < rec.accel.len() || im < rec.mag.len() {
        let take_accel = im >= rec.mag.len() || (ia < rec.accel.len() && rec.accel[ia].0 <= rec.mag[im].0);
        if take_accel {
            let (t, a) = rec.accel[ia];
            let gyro = rec.gyro.get(ia).map(|g| g.1);
            let mut msg = Imu {
                header: header(t),
                linear_acceleration: ros(&a),
                linear_acceleration_covariance: var(sc.accel_sigma_m_s2),
                ..Default::default()
            };
            msg.orientation_covariance[0] = -1.0;
            match gyro {
                Some(g) => {
                    msg.angular_velocity = ros(&g);
                    msg.angular_velocity_covariance = var(sc.gyro_sigma_rad_s);
                }
                None => msg.angular_velocity_covariance[0] = -1.0,
            }
            w.write("/imu/data_raw", ns_at(t) as u64, &msg)?;
            ia += 1;
        } else {
            let (t, m) = rec.mag[im];
            let msg = MagneticField {
                header: header(t),
                magnetic_field: ros(&m),
                magnetic_field_covariance: var(sc.mag_sigma_t),
            };
            w.write("/imu/mag", ns_at(t) as u64, &msg)?;
            im += 1;
        }
    }
    w.set_custom_data("ground_truth", &truth_json(name, seed, sc, &rec).to_string());
    let n = w.message_count();
    w.finish()?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_listed_scenario_is_known_and_others_are_not() {
        for (name, _) in SCENARIOS {
            assert!(scenario(name, None).is_some(), "{name}");
        }
        assert!(scenario("basic", None).is_none());
        assert!(write("basic", Path::new("/nonexistent/x.mcap"), 1, None).is_none());
        // 4 s per hold (3 s still + 1 s rotation) after the first 1 s rotation
        assert_eq!(scenario("imu-benign", Some(29.0)).map(|s| s.num_sets), Some(7));
        assert_eq!(scenario("imu-tilt-limited", None).and_then(|s| s.tilt_limit_deg), Some(30.0));
        assert_eq!(scenario("imu-disturbed", None).map(|s| s.disturbed_sets), Some(vec![5, 17]));
    }

    #[test]
    fn writes_both_topics_with_ground_truth() {
        let dir = std::env::temp_dir().join(format!("imu_bag_test_{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let path = dir.join("b.mcap");
        let n = write("imu-benign", &path, 1, Some(13.0)).and_then(Result::ok).unwrap_or(0);
        // 3 holds: 13 s at 100 Hz (Imu) + 50 Hz (mag)
        assert_eq!(n, 1300 + 650);
        let r = calib_bag::BagReader::open(&path, calib_bag::ReadOptions::default());
        let Ok(mut r) = r else { panic!("bag unreadable") };
        let mut topics = std::collections::BTreeSet::new();
        while let Some(Ok(m)) = r.next() {
            topics.insert(m.channel.topic.clone());
        }
        assert!(topics.contains("/imu/data_raw") && topics.contains("/imu/mag"), "{topics:?}");
        let md = format!("{:?}", r.mcap_metadata());
        assert!(md.contains("ground_truth") && md.contains("mag_gain_t"), "{md}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
