//! The basic scenario: a still-then-rotating IMU, a spinning LiDAR over a ground plane with a
//! box, and a camera looking at a checkerboard-textured wall, written as one rosbag2 bag. Ground
//! truth (IMU biases and noise, LiDAR and camera poses, box geometry) is stored as JSON in the
//! bag's `custom_data` under the key `ground_truth`.
use calib_bag::{BagError, BagWriter, Qos, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::Vector3;
use calib_msgs::sensor_msgs::{CameraInfo, Image, Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use nalgebra::{UnitQuaternion, Vector3 as V3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::Path;

/// Parameters of the basic scenario.
#[derive(Debug, Clone)]
pub struct BasicConfig {
    /// RNG seed.
    pub seed: u64,
    /// Length of the recording, s.
    pub duration_s: f64,
    /// IMU rate, Hz.
    pub imu_rate_hz: f64,
    /// LiDAR rate, Hz.
    pub lidar_rate_hz: f64,
    /// Camera rate, Hz.
    pub camera_rate_hz: f64,
    /// Start time of the bag, ns since the epoch.
    pub start_ns: i64,
}

impl Default for BasicConfig {
    fn default() -> Self {
        BasicConfig {
            seed: 1,
            duration_s: 10.0,
            imu_rate_hz: 200.0,
            lidar_rate_hz: 10.0,
            camera_rate_hz: 5.0,
            start_ns: 1_765_000_000_000_000_000,
        }
    }
}

/// Accelerometer bias of the simulated IMU, m/s^2.
const ACCEL_BIAS: [f64; 3] = [0.05, -0.03, 0.08];
/// Gyroscope bias, rad/s.
const GYRO_BIAS: [f64; 3] = [0.002, -0.001, 0.0015];
/// Accelerometer white noise, m/s^2 per sample.
const ACCEL_NOISE: f64 = 0.02;
/// Gyroscope white noise, rad/s per sample.
const GYRO_NOISE: f64 = 0.001;
/// LiDAR range noise, m.
const RANGE_NOISE: f64 = 0.01;
/// Standard gravity, m/s^2.
const G: f64 = 9.80665;
/// Image size.
const W: u32 = 320;
const H: u32 = 240;
/// Focal length, px.
const F: f64 = 250.0;

fn stamp(ns: i64) -> Time {
    Time::from_nanos(ns)
}

/// Write the basic scenario to `path` (a `.mcap` file or a rosbag2 folder). Returns the number
/// of messages written.
pub fn write_basic(path: &Path, cfg: &BasicConfig) -> Result<u64, BagError> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut w = BagWriter::create(path, WriteOptions::default())?;
    w.add_topic("/imu/data_raw", "sensor_msgs/msg/Imu", Qos::SENSOR)?;
    w.add_topic("/points", "sensor_msgs/msg/PointCloud2", Qos::SENSOR)?;
    w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image", Qos::SENSOR)?;
    w.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo", Qos::SENSOR)?;
    let an = Normal::new(0.0, ACCEL_NOISE).map_err(|_| BagError::UnknownType("noise".into()))?;
    let gn = Normal::new(0.0, GYRO_NOISE).map_err(|_| BagError::UnknownType("noise".into()))?;
    let rn = Normal::new(0.0, RANGE_NOISE).map_err(|_| BagError::UnknownType("noise".into()))?;

    // IMU: still for the first half, then a slow rotation about a tilted axis.
    let n_imu = (cfg.duration_s * cfg.imu_rate_hz) as usize;
    let axis = nalgebra::Unit::new_normalize(V3::new(0.3, 0.5, 1.0));
    let rate = 0.4; // rad/s
    for i in 0..n_imu {
        let t = i as f64 / cfg.imu_rate_hz;
        let moving = t > cfg.duration_s / 2.0;
        let angle = if moving { rate * (t - cfg.duration_s / 2.0) } else { 0.0 };
        let world_from_imu = UnitQuaternion::from_axis_angle(&axis, angle);
        // Specific force of a body at rest: +g along world up, seen in the IMU frame.
        let f = world_from_imu.inverse() * V3::new(0.0, 0.0, G);
        let omega = if moving { axis.into_inner() * rate } else { V3::zeros() };
        let ns = cfg.start_ns + (t * 1e9) as i64;
        let msg = Imu {
            header: Header { stamp: stamp(ns), frame_id: "imu_link".into() },
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity: Vector3 {
                x: omega.x + GYRO_BIAS[0] + gn.sample(&mut rng),
                y: omega.y + GYRO_BIAS[1] + gn.sample(&mut rng),
                z: omega.z + GYRO_BIAS[2] + gn.sample(&mut rng),
            },
            linear_acceleration: Vector3 {
                x: f.x + ACCEL_BIAS[0] + an.sample(&mut rng),
                y: f.y + ACCEL_BIAS[1] + an.sample(&mut rng),
                z: f.z + ACCEL_BIAS[2] + an.sample(&mut rng),
            },
            ..Default::default()
        };
        w.write("/imu/data_raw", ns as u64, &msg)?;
    }

    // LiDAR 1.8 m above a ground plane, a 1 m box 5 m ahead: 16 beams, 0.5 degree steps.
    let lidar_height = 1.8;
    let box_min = V3::new(4.5, -0.5, 0.0);
    let box_max = V3::new(5.5, 0.5, 1.0);
    let n_lidar = (cfg.duration_s * cfg.lidar_rate_hz) as usize;
    for i in 0..n_lidar {
        let ns = cfg.start_ns + (i as f64 / cfg.lidar_rate_hz * 1e9) as i64;
        let mut data = Vec::new();
        let mut count = 0u32;
        for beam in 0..16 {
            let elev = (-15.0 + 2.0 * beam as f64).to_radians();
            for k in 0..720 {
                let az = (k as f64 * 0.5).to_radians();
                let d = V3::new(elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin());
                let o = V3::new(0.0, 0.0, lidar_height);
                let Some(range) = ray_scene(&o, &d, &box_min, &box_max) else { continue };
                let r = range + rn.sample(&mut rng);
                let p = d * r;
                for v in [p.x as f32, p.y as f32, p.z as f32, 100.0f32] {
                    data.extend_from_slice(&v.to_le_bytes());
                }
                data.extend_from_slice(&(beam as u16).to_le_bytes());
                data.extend_from_slice(&[0, 0]);
                count += 1;
            }
        }
        let f = |name: &str, offset, datatype| PointField { name: name.into(), offset, datatype, count: 1 };
        let msg = PointCloud2 {
            header: Header { stamp: stamp(ns), frame_id: "lidar".into() },
            height: 1,
            width: count,
            fields: vec![
                f("x", 0, PointField::FLOAT32),
                f("y", 4, PointField::FLOAT32),
                f("z", 8, PointField::FLOAT32),
                f("intensity", 12, PointField::FLOAT32),
                f("ring", 16, PointField::UINT16),
            ],
            is_bigendian: false,
            point_step: 20,
            row_step: 20 * count,
            data,
            is_dense: true,
        };
        w.write("/points", ns as u64, &msg)?;
    }

    // Camera: a checkerboard wall 3 m ahead, pinhole, mono8 with pixel noise.
    let pn = Normal::new(0.0, 2.0).map_err(|_| BagError::UnknownType("noise".into()))?;
    let n_cam = (cfg.duration_s * cfg.camera_rate_hz) as usize;
    let (cx, cy) = (W as f64 / 2.0 - 0.5, H as f64 / 2.0 - 0.5);
    for i in 0..n_cam {
        let ns = cfg.start_ns + (i as f64 / cfg.camera_rate_hz * 1e9) as i64;
        let shift = i as f64 * 0.02;
        let mut data = Vec::with_capacity((W * H) as usize);
        for v in 0..H {
            for u in 0..W {
                let x = (u as f64 - cx) / F * 3.0 + shift;
                let y = (v as f64 - cy) / F * 3.0;
                let square = ((x / 0.25).floor() as i64 + (y / 0.25).floor() as i64).rem_euclid(2);
                let val: f64 = if square == 0 { 40.0 } else { 210.0 } + pn.sample(&mut rng);
                data.push(val.clamp(0.0, 255.0) as u8);
            }
        }
        let header = Header { stamp: stamp(ns), frame_id: "camera_optical".into() };
        let img = Image {
            header: header.clone(),
            height: H,
            width: W,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: W,
            data,
        };
        w.write("/camera/image_raw", ns as u64, &img)?;
        let info = CameraInfo {
            header,
            height: H,
            width: W,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [F, 0.0, cx, 0.0, F, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [F, 0.0, cx, 0.0, 0.0, F, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..Default::default()
        };
        w.write("/camera/camera_info", ns as u64, &info)?;
    }

    let gt = serde_json::json!({
        "scenario": "basic",
        "seed": cfg.seed,
        "imu": {
            "accel_bias_m_s2": ACCEL_BIAS, "gyro_bias_rad_s": GYRO_BIAS,
            "accel_noise_m_s2": ACCEL_NOISE, "gyro_noise_rad_s": GYRO_NOISE,
            "still_until_s": cfg.duration_s / 2.0, "gravity_m_s2": G,
        },
        "lidar": { "height_m": lidar_height, "range_noise_m": RANGE_NOISE,
                   "box_min_m": [box_min.x, box_min.y, box_min.z], "box_max_m": [box_max.x, box_max.y, box_max.z] },
        "camera": { "fx_px": F, "fy_px": F, "cx_px": cx, "cy_px": cy, "width": W, "height": H, "wall_distance_m": 3.0 },
        "rotation": { "axis": [axis.x, axis.y, axis.z], "rate_rad_s": rate },
    });
    w.set_custom_data("ground_truth", &gt.to_string());
    let n = w.message_count();
    w.finish()?;
    Ok(n)
}

/// Range along a ray from `o` in direction `d` to the ground plane z = 0 or the box, nearest
/// first; `None` when the ray hits nothing within 100 m.
fn ray_scene(o: &V3<f64>, d: &V3<f64>, bmin: &V3<f64>, bmax: &V3<f64>) -> Option<f64> {
    let mut best: Option<f64> = None;
    if d.z < -1e-9 {
        best = Some(-o.z / d.z);
    }
    // Slab test for the axis-aligned box.
    let mut t0 = 0.0f64;
    let mut t1 = f64::INFINITY;
    let mut hit = true;
    for a in 0..3 {
        if d[a].abs() < 1e-12 {
            if o[a] < bmin[a] || o[a] > bmax[a] {
                hit = false;
            }
        } else {
            let (mut ta, mut tb) = ((bmin[a] - o[a]) / d[a], (bmax[a] - o[a]) / d[a]);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    if hit && t0 <= t1 && t0 > 0.0 {
        best = Some(best.map_or(t0, |b| b.min(t0)));
    }
    best.filter(|&r| r < 100.0)
}
