//! `calib synth multilidar-*` scenarios written as rosbag2 MCAP bags, with ground truth as JSON in
//! the bag's custom_data (key `ground_truth`).
//!
//! Topics (the names `multilidar_calibrator` subscribes to by default): one
//! `sensor_msgs/PointCloud2` per LiDAR on `<name>/points` (frame `<name>`, float32 x y z, in
//! the sensor frame), `odom` (`nav_msgs/Odometry`: noisy localiser pose with its covariance
//! and the wheel speed / yaw rate twist) and `imu/data` (`sensor_msgs/Imu`: yaw rate, no
//! orientation). Time stamps start at [`START_NS`].
use std::path::Path;

use calib_bag::{BagError, BagWriter, Qos, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::{
    Point, Pose, PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3 as RosVector3,
};
use calib_msgs::nav_msgs::Odometry;
use calib_msgs::sensor_msgs::{Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use nalgebra::Isometry3;

use crate::multilidar::{Scenario, SimSweep, generate};

/// First time stamp of every scenario (ns since the epoch).
pub const START_NS: u64 = 1_700_000_000_000_000_000;

/// Names of the LiDARs of the scenarios, in sensor order.
pub const SENSOR_NAMES: [&str; 3] = ["lidar_front", "lidar_rear", "lidar_left"];

/// Scenarios this module writes: (name, what it holds).
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "multilidar-curve",
        "U-turn past an asymmetric target, 3 LiDARs (front, rear, left; no overlapping FOV), odom + imu, 2 Hz sweeps",
    ),
    ("multilidar-curve-2", "the U-turn with 2 LiDARs (front, rear; no overlapping FOV), odom + imu, 2 Hz sweeps"),
    ("multilidar-scurve", "S-curve (two 60 degree arcs) past the target, 3 LiDARs, odom + imu, 2 Hz sweeps"),
    (
        "multilidar-straight",
        "straight pass (negative control: roll and all sensor-to-vehicle translations unobservable), 2 LiDARs",
    ),
];

/// The scenario behind a name (2 Hz sweeps, as the crate's end-to-end tests).
pub fn scenario(name: &str) -> Option<Scenario> {
    let mut sc = match name {
        "multilidar-curve" => Scenario::u_turn(true),
        "multilidar-curve-2" => Scenario::u_turn(false),
        "multilidar-scurve" => Scenario::s_curve(true),
        "multilidar-straight" => Scenario::straight(false),
        _ => return None,
    };
    sc.sweep_rate_hz = 2.0;
    Some(sc)
}

/// Write scenario `name` to `path`; `None` when `name` is not one of [`SCENARIOS`].
/// Returns the number of messages written. `duration_s` cuts the drive short.
pub fn write(name: &str, path: &Path, seed: u64, duration_s: Option<f64>) -> Option<Result<u64, BagError>> {
    let sc = scenario(name)?;
    Some(write_scenario(name, &sc, path, seed, duration_s))
}

fn stamp(t_s: f64) -> (Time, u64) {
    let ns = START_NS + (t_s * 1e9).round() as u64;
    (Time::from_nanos(ns as i64), ns)
}

fn quat(q: &nalgebra::UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn cloud(sw: &SimSweep, frame: &str, t: Time) -> PointCloud2 {
    let fields = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(i, n)| PointField { name: n.to_string(), offset: 4 * i as u32, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    let mut data = Vec::with_capacity(sw.points.len() * 12);
    for p in &sw.points {
        for c in [p.x as f32, p.y as f32, p.z as f32] {
            data.extend_from_slice(&c.to_le_bytes());
        }
    }
    PointCloud2 {
        header: Header { stamp: t, frame_id: frame.to_string() },
        height: 1,
        width: sw.points.len() as u32,
        fields,
        is_bigendian: false,
        point_step: 12,
        row_step: 12 * sw.points.len() as u32,
        data,
        is_dense: true,
    }
}

/// `[x, y, z, roll_deg, pitch_deg, yaw_deg]` of a transform (`Rz Ry Rx` Euler angles).
fn xyz_rpy(t: &Isometry3<f64>) -> [f64; 6] {
    let (r, p, y) = t.rotation.euler_angles();
    let v = t.translation.vector;
    [v.x, v.y, v.z, r.to_degrees(), p.to_degrees(), y.to_degrees()]
}

/// Writes a scenario (any [`Scenario`], also for tests with their own settings).
pub fn write_scenario(
    name: &str,
    sc: &Scenario,
    path: &Path,
    seed: u64,
    duration_s: Option<f64>,
) -> Result<u64, BagError> {
    let data = generate(sc, seed);
    let end = duration_s.unwrap_or(f64::INFINITY);
    let n = sc.vehicle_from_lidar.len();
    let names = &SENSOR_NAMES[..n.min(SENSOR_NAMES.len())];
    let mut w = BagWriter::create(path, WriteOptions::default())?;
    for nm in names {
        w.add_topic(&format!("/{nm}/points"), "sensor_msgs/msg/PointCloud2", Qos::SENSOR)?;
    }
    w.add_topic("/odom", "nav_msgs/msg/Odometry", Qos::SENSOR)?;
    w.add_topic("/imu/data", "sensor_msgs/msg/Imu", Qos::SENSOR)?;
    let pn = sc.pose_noise;
    let mut pose_cov = [0.0; 36];
    for (i, v) in [pn.position_m, pn.position_m, pn.position_m, pn.roll_pitch_rad, pn.roll_pitch_rad, pn.yaw_rad]
        .iter()
        .enumerate()
    {
        pose_cov[7 * i] = v * v;
    }
    let mut twist_cov = [0.0; 36];
    twist_cov[0] = pn.speed_m_s.powi(2);
    twist_cov[35] = pn.yaw_rate_rad_s.powi(2);
    // Merge poses and sweeps by time so the bag is in log-time order.
    let mut pi = 0;
    let mut si = 0;
    loop {
        let tp = data.poses.get(pi).map_or(f64::INFINITY, |p| p.time_s);
        let ts = data.sweeps.get(si).map_or(f64::INFINITY, |s| s.time_s);
        let t = tp.min(ts);
        if !t.is_finite() || t > end {
            break;
        }
        if tp <= ts {
            let p = &data.poses[pi];
            pi += 1;
            let (st, ns) = stamp(p.time_s);
            let v = p.world_from_vehicle.translation.vector;
            let odom = Odometry {
                header: Header { stamp: st, frame_id: "map".into() },
                child_frame_id: "base_link".into(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point { x: v.x, y: v.y, z: v.z },
                        orientation: quat(&p.world_from_vehicle.rotation),
                    },
                    covariance: pose_cov,
                },
                twist: TwistWithCovariance {
                    twist: Twist {
                        linear: RosVector3 { x: p.speed_m_s, y: 0.0, z: 0.0 },
                        angular: RosVector3 { x: 0.0, y: 0.0, z: p.yaw_rate_rad_s },
                    },
                    covariance: twist_cov,
                },
            };
            w.write("/odom", ns, &odom)?;
            // The IMU shares the pose clock, 0.1 ms later (its own noisy yaw rate).
            let (st, ns) = stamp(p.time_s + 1e-4);
            let mut avc = [0.0; 9];
            avc[8] = pn.yaw_rate_rad_s.powi(2);
            avc[0] = avc[8];
            avc[4] = avc[8];
            let imu = Imu {
                header: Header { stamp: st, frame_id: "base_link".into() },
                orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                angular_velocity: RosVector3 { x: 0.0, y: 0.0, z: p.yaw_rate_rad_s },
                angular_velocity_covariance: avc,
                linear_acceleration: RosVector3 { x: 0.0, y: 0.0, z: 9.80665 },
                ..Default::default()
            };
            w.write("/imu/data", ns, &imu)?;
        } else {
            let s = &data.sweeps[si];
            si += 1;
            // The simulator casts rays only near the target (for speed): a sweep that misses it
            // is empty, which a real LiDAR never is; such sweeps are not written.
            let Some(nm) = names.get(s.sensor).filter(|_| !s.points.is_empty()) else { continue };
            let (st, ns) = stamp(s.time_s);
            w.write(&format!("/{nm}/points"), ns, &cloud(s, nm, st))?;
        }
    }
    let sensors: Vec<serde_json::Value> = names
        .iter()
        .enumerate()
        .map(|(s, nm)| {
            let truth = &data.true_vehicle_from_lidar[s];
            let init = &data.initial_vehicle_from_lidar[s];
            serde_json::json!({
                "name": nm,
                "frame_id": nm,
                "topic": format!("/{nm}/points"),
                "true_xyz_rpy_deg": xyz_rpy(truth),
                "initial_xyz_rpy_deg": xyz_rpy(init),
                "true_quaternion_xyzw": [truth.rotation.i, truth.rotation.j, truth.rotation.k, truth.rotation.w],
            })
        })
        .collect();
    let c = sc.scene.target_centre();
    let unobservable: Vec<&str> = match name {
        "multilidar-straight" => vec!["sensor-to-vehicle x", "y", "z", "roll"],
        _ => vec!["sensor-to-vehicle z"],
    };
    let gt = serde_json::json!({
        "scenario": name,
        "seed": seed,
        "base_frame": "base_link",
        "start_ns": START_NS,
        "sensors": sensors,
        "target_centre_m": [c.x, c.y, c.z],
        "range_noise_m": sc.lidar.range_noise_m,
        "pose_noise": {
            "position_m": pn.position_m,
            "roll_pitch_rad": pn.roll_pitch_rad,
            "yaw_rad": pn.yaw_rad,
            "yaw_rate_rad_s": pn.yaw_rate_rad_s,
            "speed_m_s": pn.speed_m_s,
        },
        "initial_error_bounds": {
            "rotation_deg_per_axis": sc.initial_rotation_error_rad.to_degrees(),
            "translation_m_per_axis": sc.initial_translation_error_m,
        },
        "sweep_rate_hz": sc.sweep_rate_hz,
        "expected_unobservable": unobservable,
    });
    w.set_custom_data("ground_truth", &gt.to_string());
    let total = w.message_count();
    w.finish()?;
    Ok(total)
}
