//! Shared fixture: a still-IMU bag with known bias and noise, plus malformed messages.
#![allow(dead_code, clippy::unwrap_used, clippy::field_reassign_with_default)] // test fixture
use std::path::Path;

use calib_bag::{BagWriter, Qos, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{Image, Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

pub const GYRO_BIAS: [f64; 3] = [0.01, -0.02, 0.005];
pub const GYRO_NOISE: f64 = 0.002;
pub const RATE_HZ: f64 = 200.0;
pub const T0_NS: i64 = 1_700_000_000_000_000_000;

pub fn imu(i: usize, rng: &mut rand_chacha::ChaCha8Rng) -> Imu {
    let n = Normal::new(0.0, GYRO_NOISE).unwrap();
    let a = Normal::new(0.0, 0.02).unwrap();
    let mut m = Imu::default();
    m.header =
        Header { stamp: Time::from_nanos(T0_NS + (i as f64 * 1e9 / RATE_HZ) as i64), frame_id: "imu_link".into() };
    m.angular_velocity.x = GYRO_BIAS[0] + n.sample(rng);
    m.angular_velocity.y = GYRO_BIAS[1] + n.sample(rng);
    m.angular_velocity.z = GYRO_BIAS[2] + n.sample(rng);
    m.linear_acceleration.x = 0.1 + a.sample(rng);
    m.linear_acceleration.y = a.sample(rng);
    m.linear_acceleration.z = 9.85 + a.sample(rng);
    m
}

/// `n` good Imu at 200 Hz; with `bad`, also one NaN Imu, one with time going backwards, an
/// Image shorter than height*step and a PointCloud2 without `z`.
pub fn write_bag(path: &Path, n: usize, bad: bool) {
    let mut w = BagWriter::create(path, WriteOptions::default()).unwrap();
    w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu", Qos::SENSOR).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for i in 0..n {
        let m = imu(i, &mut rng);
        let t = m.header.stamp.as_nanos() as u64;
        w.write("/imu/data_raw", t, &m).unwrap();
        if bad && i == 10 {
            let mut nan = m.clone();
            nan.angular_velocity.x = f64::NAN;
            w.write("/imu/data_raw", t + 1, &nan).unwrap();
            let mut back = m.clone();
            back.header.stamp = Time::from_nanos(T0_NS - 1_000_000_000);
            w.write("/imu/data_raw", t + 2, &back).unwrap();
            let img = Image {
                header: m.header.clone(),
                height: 4,
                width: 4,
                encoding: "mono8".into(),
                step: 4,
                data: vec![0u8; 10],
                ..Default::default()
            };
            w.write("/camera/image_raw", t + 3, &img).unwrap();
            let cloud = PointCloud2 {
                header: m.header.clone(),
                height: 1,
                width: 1,
                fields: vec![
                    PointField { name: "x".into(), offset: 0, datatype: PointField::FLOAT32, count: 1 },
                    PointField { name: "y".into(), offset: 4, datatype: PointField::FLOAT32, count: 1 },
                ],
                point_step: 8,
                row_step: 8,
                data: vec![0u8; 8],
                ..Default::default()
            };
            w.write("/points", t + 4, &cloud).unwrap();
        }
    }
    w.finish().unwrap();
}
