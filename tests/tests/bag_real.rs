//! Real robot recordings: robot_localization's test bags (ROS 1, converted to rosbag2 MCAP with
//! `rosbags-convert --dst-storage mcap`), in `../shared/data/robot_localization_bags/*_mcap`.
//!
//! Expected numbers were found independently with Python rosbags 0.11.9 (`AnyReader` over the
//! folder, counting `conn.topic` and taking min / max of the log timestamps `t`):
//!   husky_test1_mcap: /imu/data 11865, /husky_velocity_controller/odom 3952, /fix 989,
//!                     log time 1432235498025043042 ..= 1432235893332159182 ns (395.307 s)
//!   jackal_test2_mcap: /imu/data 3061, /jackal_velocity_controller/odom 3060,
//!                     log time 47580000000 ..= 108781000000 ns (61.201 s)
//! The gravity axes (+Y on the husky's imu_link, +Z on the jackal's base_link) are from the
//! bags' SOURCE.txt.
// Test helpers outside #[test] fns: a failed unwrap is a test failure, which is the intent.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::collections::BTreeMap;
use std::path::PathBuf;

use arbicalib_tests::shared_data_dir;
use calib_bag::{BagReader, ReadOptions};
use calib_msgs::nav_msgs::Odometry;
use calib_msgs::sensor_msgs::{Imu, NavSatFix};

/// Length of the windows the static detector looks at, ns.
const WINDOW_NS: u64 = 1_000_000_000;
/// A window is static when the per-axis standard deviations of the acceleration have a norm
/// below this (m/s^2): both IMUs show ~0.03-0.1 at rest and > 0.3 while driving.
const STATIC_ACCEL_STD_M_S2: f64 = 0.15;
/// ... and the mean angular rate is below this, rad/s (rest: ~0.02-0.045 incl. bias).
const STATIC_GYRO_RAD_S: f64 = 0.06;
/// At rest |a| must be standard gravity within this, m/s^2: consumer IMUs are calibrated to
/// ~0.5 %; both bags measure 9.797-9.808 at rest.
const GRAVITY_TOL_M_S2: f64 = 0.05;
const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

struct Expected {
    folder: &'static str,
    counts: &'static [(&'static str, u64)],
    first_ns: u64,
    last_ns: u64,
    gravity_axis: usize,
    min_static_windows: usize,
}

const BAGS: &[Expected] = &[
    Expected {
        folder: "husky_test1_mcap",
        counts: &[("/fix", 989), ("/husky_velocity_controller/odom", 3952), ("/imu/data", 11865)],
        first_ns: 1_432_235_498_025_043_042,
        last_ns: 1_432_235_893_332_159_182,
        gravity_axis: 1,
        min_static_windows: 4,
    },
    Expected {
        folder: "jackal_test2_mcap",
        counts: &[("/imu/data", 3061), ("/jackal_velocity_controller/odom", 3060)],
        first_ns: 47_580_000_000,
        last_ns: 108_781_000_000,
        gravity_axis: 2,
        min_static_windows: 1,
    },
];

fn bag_dir(folder: &str) -> PathBuf {
    shared_data_dir().join("robot_localization_bags").join(folder)
}

struct Window {
    samples: Vec<([f64; 3], [f64; 3])>,
}

impl Window {
    fn mean_accel(&self) -> [f64; 3] {
        let n = self.samples.len() as f64;
        let mut m = [0.0; 3];
        for (a, _) in &self.samples {
            for k in 0..3 {
                m[k] += a[k] / n;
            }
        }
        m
    }
    fn accel_std_norm(&self) -> f64 {
        let m = self.mean_accel();
        let n = self.samples.len() as f64;
        let mut var = 0.0;
        for (a, _) in &self.samples {
            for k in 0..3 {
                var += (a[k] - m[k]).powi(2) / n;
            }
        }
        var.sqrt()
    }
    fn mean_gyro_norm(&self) -> f64 {
        let n = self.samples.len() as f64;
        self.samples.iter().map(|(_, g)| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt()).sum::<f64>() / n
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn real_imu_bags_counts_span_and_gravity_at_rest() {
    for exp in BAGS {
        let dir = bag_dir(exp.folder);
        assert!(
            dir.is_dir(),
            "{} missing: the shared data must be checked out beside the repository as ../shared",
            dir.display()
        );
        let mut r = BagReader::open(&dir, ReadOptions::default()).unwrap();
        let mut counts: BTreeMap<String, u64> = BTreeMap::new();
        let (mut first, mut last) = (u64::MAX, 0u64);
        let mut windows: Vec<Window> = Vec::new();
        let mut t_window = None;
        while let Some(m) = r.next() {
            let m = m.unwrap_or_else(|e| panic!("{}: {e}", exp.folder));
            *counts.entry(m.channel.topic.clone()).or_default() += 1;
            first = first.min(m.log_time);
            last = last.max(m.log_time);
            // Every message must decode exactly (no bytes left over beyond CDR padding).
            match m.channel.type_name.as_str() {
                "sensor_msgs/msg/Imu" => {
                    let imu: Imu = calib_bag::cdr::decode_exact(m.data).unwrap();
                    let start = *t_window.get_or_insert(m.log_time);
                    let idx = ((m.log_time - start) / WINDOW_NS) as usize;
                    while windows.len() <= idx {
                        windows.push(Window { samples: Vec::new() });
                    }
                    let a = imu.linear_acceleration;
                    let g = imu.angular_velocity;
                    windows[idx].samples.push(([a.x, a.y, a.z], [g.x, g.y, g.z]));
                }
                "nav_msgs/msg/Odometry" => {
                    calib_bag::cdr::decode_exact::<Odometry>(m.data).unwrap();
                }
                "sensor_msgs/msg/NavSatFix" => {
                    calib_bag::cdr::decode_exact::<NavSatFix>(m.data).unwrap();
                }
                other => panic!("{}: unexpected type {other}", exp.folder),
            }
        }
        let expected: BTreeMap<String, u64> = exp.counts.iter().map(|(t, n)| (t.to_string(), *n)).collect();
        assert_eq!(counts, expected, "{}: message counts", exp.folder);
        assert_eq!((first, last), (exp.first_ns, exp.last_ns), "{}: time span", exp.folder);
        let md = r.folder_metadata().unwrap();
        assert_eq!(md.rosbag2_bagfile_information.message_count, counts.values().sum::<u64>());

        let full: Vec<&Window> = windows.iter().filter(|w| w.samples.len() >= 20).collect();
        let still: Vec<&&Window> = full
            .iter()
            .filter(|w| w.accel_std_norm() < STATIC_ACCEL_STD_M_S2 && w.mean_gyro_norm() < STATIC_GYRO_RAD_S)
            .collect();
        // The robots drive most of the time: a detector that calls everything static is broken.
        assert!(still.len() >= exp.min_static_windows, "{}: {} static windows", exp.folder, still.len());
        assert!(still.len() * 4 < full.len(), "{}: {} of {} windows static", exp.folder, still.len(), full.len());
        for w in still {
            let a = w.mean_accel();
            let g = norm(a);
            assert!((g - STANDARD_GRAVITY_M_S2).abs() < GRAVITY_TOL_M_S2, "{}: |a| = {g:.4} m/s^2 at rest", exp.folder);
            assert!(
                a[exp.gravity_axis] > 0.95 * g,
                "{}: gravity not along axis {}: {a:?}",
                exp.folder,
                exp.gravity_axis
            );
        }
    }
}
