//! The real recordings of `sensor_fusion_mpu6050_hmc5883l` set-2 (InvenSense MPU6050 +
//! Honeywell HMC5883L, hand-rotated; EUPL-1.2, sunsided/sensor-fusion), as the crate's and
//! the node's real-data tests read them (`#[path = ...] mod set2;`). Fails (not skips) when
//! the data is absent.
//!
//! Axis notes from the data set's README: the accelerometer reports -1 g on the axis pointing
//! up (the gravity vector), so it is negated into the ROS specific-force convention; units are
//! g (accelerometer) and gauss (magnetometer, 1 G = 1e-4 T). The gyroscope is in raw counts
//! with a bias and a flipped x sign, so it is not used.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)] // shared test helpers: panics are failures

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

/// Standard gravity, m/s^2 per g.
pub const G0: f64 = 9.80665;

/// The rotation recordings the issue calibrates on (one magnetic environment).
pub const ROTATIONS: [&str; 6] = [
    "full-sphere",
    "rotate-ccw-around-x-pointing-forward",
    "rotate-ccw-around-x-pointing-up",
    "rotate-ccw-around-y-pointing-left",
    "rotate-ccw-around-z-pointing-up",
    "roll-and-tilt-at-45-90",
];

/// Static recordings, made under other magnetic conditions (field magnitudes ~16 % apart for
/// the same pose): judged on the accelerometer only.
pub const STATIC: [&str; 3] = [
    "unmoved-with-x-pointing-forward",
    "unmoved-with-z-pointing-front-and-x-up",
    "unmoved-with-z-pointing-front-and-y-down",
];

/// Time-stamped 3-vectors (s, value).
pub type Series = Vec<(f64, Vector3<f64>)>;

/// The set-2 directory, given `../shared/data`.
pub fn set2(data: &Path) -> PathBuf {
    data.join("sensor_fusion_mpu6050_hmc5883l/data/set-2")
}

/// Parse `t_s,x,y,z` rows (header skipped) scaled by `scale`.
pub fn read_csv(path: &Path, scale: f64) -> Series {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("real data missing: {}: {e}", path.display()));
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|s| s.trim().parse().ok()).collect();
            (v.len() == 4).then(|| (v[0], Vector3::new(v[1], v[2], v[3]) * scale))
        })
        .collect()
}

/// (accelerometer in m/s^2 specific force, magnetometer in T) of one recording.
pub fn recording(set2: &Path, name: &str) -> (Series, Series) {
    let d = set2.join(name);
    (read_csv(&d.join("mpu6050_accelerometer.csv"), -G0), read_csv(&d.join("hmc5883l_compass.csv"), 1e-4))
}
