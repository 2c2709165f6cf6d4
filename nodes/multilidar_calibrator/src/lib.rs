//! `multilidar_calibrator`: extrinsics `base_link <- lidar_i` of N LiDARs, on node-kit, around
//! the pure estimator `calib-multilidar`.
//!
//! Inputs: one `sensor_msgs/PointCloud2` topic per LiDAR (`lidar_topics`, default
//! `<name>/points` for every entry of `lidar_names`), and in motion mode any of the pose
//! sources `odom` (nav_msgs/Odometry: pose + twist), `pose` (PoseStamped), `pose_cov`
//! (PoseWithCovarianceStamped), `imu/data` (Imu: yaw rate, optionally roll / pitch) and
//! `gnss/fix` (NavSatFix). Pose sources give `world_from_base_link`; the IMU's axes are taken as
//! those of `base_frame`.
//!
//! Modes (`mode`): `motion` (drive past a static target; fields of view need not overlap; the
//! ready gate asks for a curve) and `static_overlap` (standing still, overlapping views; the
//! reference sensor holds the gauge, the others are registered to it after a ground-plane
//! pre-alignment).
//!
//! Outputs, all latched: `~/result` carries the ExtrinsicCalibration of the reference sensor
//! (`reference_sensor`, default the first); every sensor (the reference included) has its own on
//! `~/<name>/extrinsic`. `/tf_static` holds `base_frame -> <cloud frame>` for every sensor in
//! one TFMessage. `~/merged_cloud` is the registered target of all sweeps in the world frame
//! (motion mode) or all sensors' clouds in `base_frame` (static mode), coloured by sensor in
//! the intensity channel (sensor index). Files: `result.yaml/json` (node-kit, the reference's
//! result), `extrinsics.yaml` and `extrinsics.json` (all sensors), `extrinsics.urdf` (joints) and
//! `topdown.png` (all sensors' points before and after, top-down).
//!
//! Directions the data does not determine (e.g. roll and all translations on a straight drive;
//! the whole rig's sensor-to-vehicle in static mode) are held at the initial guess and flagged
//! `observable = false`, with the reason in `notes`.
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::fmt::Write as _;

use calib_convert::stamp_seconds;
use calib_msgs::arbicalib_msgs::{CalibrationProgress, ExtrinsicCalibration};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::std_msgs::Header;
use calib_multilidar as ml;
use nalgebra::{Isometry3, Matrix2, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3};
use node_kit::{
    Calibrator, Input, InputKind, InputSpec, NodeSpec, Outgoing, ParamSpec, ParamValue, Params, Rejection,
    SolveContext, Solved,
};

mod picture;

/// A point tagged with its sensor index.
type SensorPoint = (usize, Vector3<f64>);

/// Pose-source topics (relative; remappable).
pub const POSE_TOPICS: [(&str, InputKind); 5] = [
    ("odom", InputKind::Odometry),
    ("pose", InputKind::PoseStamped),
    ("pose_cov", InputKind::PoseWithCovarianceStamped),
    ("imu/data", InputKind::Imu),
    ("gnss/fix", InputKind::NavSatFix),
];

/// Default rig: the synthetic scenarios' front, rear and left LiDARs.
const DEFAULT_NAMES: [&str; 3] = ["lidar_front", "lidar_rear", "lidar_left"];
const DEFAULT_GUESS: [f64; 18] = [
    2.259, 0.0, 1.938, 0.0, 10.0, 0.0, //
    -0.399, 0.003, 2.098, 0.0, 10.0, 180.0, //
    0.9, 0.85, 1.85, 0.0, 8.0, 90.0,
];
/// A covariance diagonal at or above this is "unknown" (REP-105 convention of large values).
const UNKNOWN_VARIANCE: f64 = 1e3;

/// Node name and parameters.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "multilidar_calibrator",
        description: "extrinsics of N LiDARs: UKF vehicle poses + joint GMM registration, or static overlapping views",
        params: vec![
            ParamSpec::strings("lidar_names", &DEFAULT_NAMES)
                .describe("one name per LiDAR (result topics ~/<name>/extrinsic; frame when a cloud has none)"),
            ParamSpec::strings("lidar_topics", &[])
                .describe("PointCloud2 topic per LiDAR, same order; empty: <name>/points for every name"),
            ParamSpec::doubles("initial_xyz_rpy", &DEFAULT_GUESS).unit("m, deg").describe(
                "initial base_frame <- lidar guess, 6 values per LiDAR: x y z (m) roll pitch yaw (deg, Rz*Ry*Rx)",
            ),
            ParamSpec::string("mode", "motion")
                .choices(&["motion", "static_overlap"])
                .describe("motion: drive past a static target; static_overlap: standing still, overlapping views"),
            ParamSpec::int("reference_sensor", 0)
                .range(0.0, 63.0)
                .describe("index of the sensor on ~/result; in static_overlap it holds the gauge (kept at its guess)"),
            ParamSpec::string("base_frame", "base_link").describe("vehicle frame (parent on /tf_static)"),
            ParamSpec::string("target", "automatic")
                .choices(&["automatic", "box"])
                .describe("motion mode: find the target (structure above the ground) or use target_box"),
            ParamSpec::doubles("target_box", &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
                .unit("m")
                .length(6)
                .describe("world-frame box min x y z, max x y z (target = box)"),
            ParamSpec::double("target_max_extent_m", 4.0)
                .unit("m")
                .range(0.5, 50.0)
                .describe("automatic target: largest horizontal extent"),
            ParamSpec::double("prior_translation_std_m", 0.2)
                .unit("m")
                .range(1e-4, 10.0)
                .describe("std of the initial guess translations (reported for held directions)"),
            ParamSpec::double("prior_rotation_std_deg", 3.0)
                .unit("deg")
                .range(1e-3, 90.0)
                .describe("std of the initial guess rotations"),
            ParamSpec::double("ready_min_heading_change_deg", 90.0)
                .unit("deg")
                .range(0.0, 720.0)
                .describe("motion mode ready gate: heading change to cover"),
            ParamSpec::int("ready_min_sweeps_in_view", 10)
                .unit("sweeps")
                .range(1.0, 1e6)
                .describe("motion mode ready gate: sweeps per sensor (with the target in view for a box target)"),
            ParamSpec::int("max_sweeps_per_sensor", 60)
                .unit("sweeps")
                .range(2.0, 1e5)
                .describe("most target sweeps per sensor used by the registration (evenly spaced)"),
            ParamSpec::int("min_target_sweeps_per_sensor", 5)
                .unit("sweeps")
                .range(1.0, 1e5)
                .describe("a LiDAR with fewer usable target sweeps is held at its initial guess, with a warning"),
            ParamSpec::int("max_restarts", 2)
                .unit("solves")
                .range(0.0, 5.0)
                .describe("motion mode: a solve its own checks flag or find suspect is run again from its result, at most this many times (its flags stay in the report)"),
            ParamSpec::double("ground_points_per_target_point", 1.0)
                .unit("1")
                .range(0.0, 100.0)
                .describe("ground points near the target kept per target point (fix each view's height and tilt)"),
            ParamSpec::int("max_points_per_sweep", 800)
                .unit("points")
                .range(10.0, 1e7)
                .describe("most target points per sweep used (evenly strided)"),
            ParamSpec::int("static_max_sweeps_per_sensor", 3)
                .unit("sweeps")
                .range(1.0, 1000.0)
                .describe("static mode: sweeps per sensor accumulated (later ones are counted, not stored)"),
            ParamSpec::double("min_range_m", 0.5)
                .unit("m")
                .range(0.0, 100.0)
                .describe("points nearer to the sensor are dropped (vehicle body)"),
            ParamSpec::double("max_range_m", 200.0).unit("m").range(1.0, 1e4).describe("points farther are dropped"),
            ParamSpec::double("default_position_std_m", 0.05)
                .unit("m")
                .range(1e-4, 100.0)
                .describe("pose position std when a message has no covariance"),
            ParamSpec::double("default_angle_std_deg", 0.2)
                .unit("deg")
                .range(1e-4, 90.0)
                .describe("pose angle std when a message has no covariance"),
            ParamSpec::double("default_speed_std_m_s", 0.1)
                .unit("m/s")
                .range(1e-4, 10.0)
                .describe("odometry speed std when the twist has no covariance"),
            ParamSpec::double("default_yaw_rate_std_rad_s", 0.01)
                .unit("rad/s")
                .range(1e-5, 10.0)
                .describe("yaw-rate std when odometry / IMU have no covariance"),
            ParamSpec::double("default_gnss_std_m", 1.0)
                .unit("m")
                .range(1e-3, 1e3)
                .describe("GNSS position std when NavSatFix has no covariance"),
            ParamSpec::bool("imu_attitude", false)
                .describe("use the IMU orientation's roll and pitch (when its covariance is given)"),
            ParamSpec::doubles("gnss_origin", &[])
                .unit("deg, deg, m")
                .describe("lat lon alt of the local ENU origin of the pose world frame; empty: the first fix"),
            ParamSpec::int("seed", 0).range(0.0, 1e9).describe("seed of the internal RANSAC generator"),
            ParamSpec::double("merged_cloud_max_points", 200000.0)
                .unit("points")
                .range(100.0, 1e7)
                .describe("most points in ~/merged_cloud"),
        ],
    }
}

/// One configured LiDAR.
#[derive(Debug, Clone)]
struct Sensor {
    name: String,
    topic: String,
    initial: Isometry3<f64>,
    /// Frame of its clouds (first header seen; the name until then).
    frame: String,
    /// Static mode: a few clouds kept for the merged cloud and the picture.
    kept: Vec<Vec<Vector3<f64>>>,
    sweeps_seen: usize,
}

/// Settings read from the parameters (the estimator's config plus the node's own).
#[derive(Debug, Clone)]
struct Settings {
    cfg: ml::Config,
    base_frame: String,
    static_mode: bool,
    reference: usize,
    static_max_sweeps: usize,
    min_range_m: f64,
    max_range_m: f64,
    pos_std: f64,
    ang_std: f64,
    speed_std: f64,
    yaw_rate_std: f64,
    gnss_std: f64,
    imu_attitude: bool,
    merged_max: usize,
}

/// The calibrator node.
#[derive(Debug)]
pub struct MultiLidar {
    set: Settings,
    sensors: Vec<Sensor>,
    by_topic: BTreeMap<String, usize>,
    est: ml::Calibrator,
    /// First stamp seen (s): estimator times are relative to it (f64 keeps microseconds).
    t0: Option<f64>,
    world_frame: String,
    rejected: BTreeMap<String, u32>,
    non_finite_points: u64,
    accepted: u32,
}

fn strings(p: &Params, name: &str) -> Vec<String> {
    match p.get(name) {
        Some(ParamValue::StrArray(v)) => v.clone(),
        _ => Vec::new(),
    }
}

fn iso_xyz_rpy_deg(v: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_euler_angles(v[3].to_radians(), v[4].to_radians(), v[5].to_radians()),
    )
}

fn settings(p: &Params) -> anyhow::Result<(Settings, Vec<Sensor>)> {
    let names = strings(p, "lidar_names");
    anyhow::ensure!(names.len() >= 2, "lidar_names: need >= 2 LiDARs, got {}", names.len());
    let mut topics = strings(p, "lidar_topics");
    if topics.is_empty() {
        topics = names.iter().map(|n| format!("{n}/points")).collect();
    }
    anyhow::ensure!(
        topics.len() == names.len(),
        "lidar_topics has {} entries, lidar_names {}",
        topics.len(),
        names.len()
    );
    let guess = p.f64s("initial_xyz_rpy");
    anyhow::ensure!(
        guess.len() == 6 * names.len(),
        "initial_xyz_rpy: need 6 values per LiDAR ({} for {} LiDARs), got {}",
        6 * names.len(),
        names.len(),
        guess.len()
    );
    let mut seen = std::collections::BTreeSet::new();
    for t in &topics {
        anyhow::ensure!(seen.insert(t.clone()), "lidar_topics: {t} is listed twice");
        anyhow::ensure!(!POSE_TOPICS.iter().any(|(pt, _)| pt == t), "lidar_topics: {t} is a pose topic");
    }
    let sensors: Vec<Sensor> = names
        .iter()
        .zip(&topics)
        .zip(guess.chunks(6))
        .map(|((n, t), g)| Sensor {
            name: n.clone(),
            topic: t.clone(),
            initial: iso_xyz_rpy_deg(g),
            frame: n.clone(),
            kept: Vec::new(),
            sweeps_seen: 0,
        })
        .collect();
    let reference = p.i64("reference_sensor") as usize;
    anyhow::ensure!(reference < sensors.len(), "reference_sensor {reference} >= number of LiDARs {}", sensors.len());
    let static_mode = p.str("mode") == "static_overlap";
    let target = if p.str("target") == "box" {
        let b = p.f64s("target_box");
        let bx = ml::extract::WorldBox { min: Vector3::new(b[0], b[1], b[2]), max: Vector3::new(b[3], b[4], b[5]) };
        anyhow::ensure!((bx.max - bx.min).iter().all(|d| *d > 0.0), "target_box: max must exceed min on every axis");
        ml::TargetRegion::Box(bx)
    } else {
        ml::TargetRegion::Automatic { max_extent_m: p.f64("target_max_extent_m"), margin_m: 0.5 }
    };
    let origin = p.f64s("gnss_origin");
    anyhow::ensure!(origin.is_empty() || origin.len() == 3, "gnss_origin: empty or lat lon alt, got {}", origin.len());
    let cfg = ml::Config {
        initial_vehicle_from_lidar: sensors.iter().map(|s| s.initial).collect(),
        mode: if static_mode { ml::Mode::StaticOverlap { reference } } else { ml::Mode::Motion },
        target,
        max_sweeps_per_sensor: p.i64("max_sweeps_per_sensor") as usize,
        max_points_per_sweep: p.i64("max_points_per_sweep") as usize,
        gnss_origin: (origin.len() == 3).then(|| (origin[0], origin[1], origin[2])),
        prior_translation_std_m: p.f64("prior_translation_std_m"),
        prior_rotation_std_rad: p.f64("prior_rotation_std_deg").to_radians(),
        ready_min_heading_change_rad: p.f64("ready_min_heading_change_deg").to_radians(),
        ready_min_sweeps_in_view: p.i64("ready_min_sweeps_in_view") as usize,
        seed: p.i64("seed") as u64,
        min_target_sweeps_per_sensor: p.i64("min_target_sweeps_per_sensor") as usize,
        max_restarts: p.i64("max_restarts") as usize,
        extract: ml::extract::ExtractConfig {
            ground_points_per_target_point: p.f64("ground_points_per_target_point"),
            ..ml::Config::default().extract
        },
        ..ml::Config::default()
    };
    let min_range_m = p.f64("min_range_m");
    let max_range_m = p.f64("max_range_m");
    anyhow::ensure!(max_range_m > min_range_m, "max_range_m {max_range_m} must exceed min_range_m {min_range_m}");
    Ok((
        Settings {
            cfg,
            base_frame: p.str("base_frame").to_string(),
            static_mode,
            reference,
            static_max_sweeps: p.i64("static_max_sweeps_per_sensor") as usize,
            min_range_m,
            max_range_m,
            pos_std: p.f64("default_position_std_m"),
            ang_std: p.f64("default_angle_std_deg").to_radians(),
            speed_std: p.f64("default_speed_std_m_s"),
            yaw_rate_std: p.f64("default_yaw_rate_std_rad_s"),
            gnss_std: p.f64("default_gnss_std_m"),
            imu_attitude: p.bool("imu_attitude"),
            merged_max: p.f64("merged_cloud_max_points") as usize,
        },
        sensors,
    ))
}

fn rejected_key(r: &ml::Rejected) -> &'static str {
    match r {
        ml::Rejected::UnknownSensor { .. } => "unknown_sensor",
        ml::Rejected::EmptySweep { .. } => "empty_sweep",
        ml::Rejected::NonFiniteTime => "non_finite_time",
        ml::Rejected::OutOfOrder { .. } => "out_of_order",
        ml::Rejected::BadValue => "bad_value",
        ml::Rejected::PointTimeLength { .. } => "point_time_length",
    }
}

/// Row-major 6x6 pose covariance with defaults for missing (all-zero) or unknown diagonals.
fn pose_cov(c: &[f64; 36], pos_std: f64, ang_std: f64) -> Matrix6<f64> {
    let m = Matrix6::from_row_slice(c);
    let missing = (0..6).any(|i| !m[(i, i)].is_finite() || m[(i, i)] <= 0.0 || m[(i, i)] >= UNKNOWN_VARIANCE);
    if missing {
        let (p, a) = (pos_std * pos_std, ang_std * ang_std);
        Matrix6::from_diagonal(&nalgebra::Vector6::new(p, p, p, a, a, a))
    } else {
        m
    }
}

impl MultiLidar {
    /// Build from checked parameters.
    pub fn from_params(p: &Params) -> anyhow::Result<Self> {
        let (set, sensors) = settings(p)?;
        let est = ml::Calibrator::new(set.cfg.clone())?;
        let by_topic = sensors.iter().enumerate().map(|(i, s)| (s.topic.clone(), i)).collect();
        Ok(MultiLidar {
            set,
            sensors,
            by_topic,
            est,
            t0: None,
            world_frame: "map".into(),
            rejected: BTreeMap::new(),
            non_finite_points: 0,
            accepted: 0,
        })
    }

    fn reject(&mut self, r: Rejection) -> Rejection {
        *self.rejected.entry(r.reason.clone()).or_default() += 1;
        r
    }

    fn time(&mut self, t: &Time) -> f64 {
        let s = stamp_seconds(t);
        let t0 = *self.t0.get_or_insert(s);
        s - t0
    }

    fn push_obs(&mut self, o: ml::Observation) -> Result<(), Rejection> {
        match self.est.push(o) {
            Ok(_) => {
                self.accepted += 1;
                Ok(())
            }
            Err(e) => Err(self.reject(Rejection::new(rejected_key(&e), e.to_string()))),
        }
    }

    fn push_cloud(&mut self, s: usize, m: &calib_msgs::sensor_msgs::PointCloud2) -> Result<(), Rejection> {
        let c = calib_convert::cloud::decode(m, Default::default()).map_err(|e| self.reject(e.into()))?;
        self.non_finite_points += c.dropped_non_finite as u64;
        let (lo, hi) = (self.set.min_range_m, self.set.max_range_m);
        let points: Vec<Vector3<f64>> = c
            .xyz
            .iter()
            .map(|p| p.coords)
            .filter(|p| {
                let r = p.norm();
                r >= lo && r <= hi
            })
            .collect();
        if points.is_empty() {
            return Err(self.reject(Rejection::new(
                "empty_sweep",
                format!("{}: no finite point in range ({} in the message)", self.sensors[s].name, c.xyz.len()),
            )));
        }
        if !m.header.frame_id.is_empty() && self.sensors[s].sweeps_seen == 0 {
            self.sensors[s].frame = m.header.frame_id.clone();
        }
        if self.set.static_mode && self.sensors[s].sweeps_seen >= self.set.static_max_sweeps {
            // Enough of a static scene: counted, not stored.
            self.sensors[s].sweeps_seen += 1;
            return Ok(());
        }
        let t = self.time(&m.header.stamp);
        let kept = self.set.static_mode.then(|| points.clone());
        self.push_obs(ml::Observation::Sweep(ml::Sweep { sensor: s, time_s: t, points, point_time_s: None }))?;
        self.sensors[s].sweeps_seen += 1;
        if let Some(k) = kept {
            self.sensors[s].kept.push(k);
        }
        Ok(())
    }

    fn set_world_frame(&mut self, f: &str) {
        if !f.is_empty() {
            self.world_frame = f.to_string();
        }
    }

    fn push_motion(&mut self, input: &Input) -> Result<(), Rejection> {
        if self.set.static_mode {
            return Err(self.reject(Rejection::new("static_mode", "pose input ignored in static_overlap mode")));
        }
        let iso = |p: &calib_msgs::geometry_msgs::Pose| -> Result<Isometry3<f64>, calib_convert::Error> {
            let q = calib_convert::tf::unit_quaternion(&p.orientation)?;
            let t = Vector3::new(p.position.x, p.position.y, p.position.z);
            if let Some(v) = t.iter().find(|v| !v.is_finite()) {
                return Err(calib_convert::Error::NonFinite { field: "pose position", value: *v });
            }
            Ok(Isometry3::from_parts(t.into(), q))
        };
        let (pos_std, ang_std) = (self.set.pos_std, self.set.ang_std);
        let obs = match input {
            Input::Odometry(m) => {
                self.set_world_frame(&m.header.frame_id);
                let pose = iso(&m.pose.pose).map_err(|e| self.reject(e.into()))?;
                let c = Matrix6::from_row_slice(&m.pose.covariance);
                let unknown = (0..6).any(|i| c[(i, i)] >= UNKNOWN_VARIANCE);
                let tc = &m.twist.covariance;
                let sv = if tc[0] > 0.0 && tc[0] < UNKNOWN_VARIANCE { tc[0] } else { self.set.speed_std.powi(2) };
                let wv = if tc[35] > 0.0 && tc[35] < UNKNOWN_VARIANCE { tc[35] } else { self.set.yaw_rate_std.powi(2) };
                let t = self.time(&m.header.stamp);
                ml::Observation::Odometry(ml::OdometryMeasurement {
                    time_s: t,
                    pose: (!unknown).then(|| (pose, pose_cov(&m.pose.covariance, pos_std, ang_std))),
                    forward_speed_m_s: m.twist.twist.linear.x,
                    yaw_rate_rad_s: m.twist.twist.angular.z,
                    twist_covariance: Matrix2::new(sv, 0.0, 0.0, wv),
                })
            }
            Input::PoseStamped(m) => {
                self.set_world_frame(&m.header.frame_id);
                let pose = iso(&m.pose).map_err(|e| self.reject(e.into()))?;
                let t = self.time(&m.header.stamp);
                ml::Observation::Pose(ml::PoseMeasurement {
                    time_s: t,
                    world_from_vehicle: pose,
                    covariance: pose_cov(&[0.0; 36], pos_std, ang_std),
                })
            }
            Input::PoseWithCovarianceStamped(m) => {
                self.set_world_frame(&m.header.frame_id);
                let pose = iso(&m.pose.pose).map_err(|e| self.reject(e.into()))?;
                let t = self.time(&m.header.stamp);
                ml::Observation::Pose(ml::PoseMeasurement {
                    time_s: t,
                    world_from_vehicle: pose,
                    covariance: pose_cov(&m.pose.covariance, pos_std, ang_std),
                })
            }
            Input::Imu(m) => {
                let w = m.angular_velocity.z;
                let wv = m.angular_velocity_covariance[8];
                let std = if wv > 0.0 && wv < UNKNOWN_VARIANCE { wv.sqrt() } else { self.set.yaw_rate_std };
                let att = if self.set.imu_attitude && m.orientation_covariance[0] >= 0.0 {
                    let q = calib_convert::tf::unit_quaternion(&m.orientation).map_err(|e| self.reject(e.into()))?;
                    let (r, p, _) = q.euler_angles();
                    let v = m.orientation_covariance[0].max(m.orientation_covariance[4]);
                    Some(((r, p), if v > 0.0 { v.sqrt() } else { ang_std }))
                } else {
                    None
                };
                let t = self.time(&m.header.stamp);
                ml::Observation::Imu(ml::ImuMeasurement {
                    time_s: t,
                    yaw_rate_rad_s: w,
                    yaw_rate_std_rad_s: std,
                    roll_pitch_rad: att.map(|a| a.0),
                    attitude_std_rad: att.map_or(ang_std, |a| a.1),
                })
            }
            Input::NavSatFix(m) => {
                if m.status.status < calib_msgs::sensor_msgs::NavSatStatus::STATUS_FIX {
                    return Err(self.reject(Rejection::new("gnss_no_fix", format!("status {}", m.status.status))));
                }
                let c = Matrix3::from_row_slice(&m.position_covariance);
                let cov = if m.position_covariance_type == 0 || !(0..3).all(|i| c[(i, i)] > 0.0) {
                    Matrix3::identity() * self.set.gnss_std.powi(2)
                } else {
                    c
                };
                let t = self.time(&m.header.stamp);
                ml::Observation::Gnss(ml::GnssMeasurement::Geodetic {
                    time_s: t,
                    latitude_deg: m.latitude,
                    longitude_deg: m.longitude,
                    altitude_m: m.altitude,
                    covariance_enu: cov,
                })
            }
            _ => return Err(self.reject(Rejection::new("unexpected_type", "not an input of this node"))),
        };
        self.push_obs(obs)
    }

    /// Replaces "sensor {i}" with the sensor's name in the estimator's messages.
    fn named(&self, s: &str) -> String {
        let mut out = s.to_string();
        for (i, sen) in self.sensors.iter().enumerate().rev() {
            out = out.replace(&format!("sensor {i}"), &sen.name);
        }
        out
    }

    fn reasons(&self) -> Vec<(String, u32)> {
        let mut v: Vec<(String, u32)> = self.rejected.iter().map(|(k, n)| (k.clone(), *n)).collect();
        if self.non_finite_points > 0 {
            v.push(("non_finite_points".into(), self.non_finite_points.min(u32::MAX as u64) as u32));
        }
        v
    }
}

/// `[x, y, z, roll, pitch, yaw]` (m, deg) of a transform.
fn xyz_rpy_deg(t: &Isometry3<f64>) -> [f64; 6] {
    let (r, p, y) = t.rotation.euler_angles();
    let v = t.translation.vector;
    [v.x, v.y, v.z, r.to_degrees(), p.to_degrees(), y.to_degrees()]
}

impl Calibrator for MultiLidar {
    type Result = ExtrinsicCalibration;

    fn inputs(&self) -> Vec<InputSpec> {
        let mut v: Vec<InputSpec> =
            self.sensors.iter().map(|s| InputSpec::sensor(&s.topic, InputKind::PointCloud2)).collect();
        if !self.set.static_mode {
            v.extend(POSE_TOPICS.iter().map(|(t, k)| InputSpec::optional(t, *k)));
        }
        v
    }

    fn push(&mut self, topic: &str, input: &Input, _out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        match (self.by_topic.get(topic).copied(), input) {
            (Some(s), Input::PointCloud2(m)) => self.push_cloud(s, m),
            (Some(_), _) => Err(self.reject(Rejection::new("unexpected_type", "LiDAR topics carry PointCloud2"))),
            (None, _) => self.push_motion(input),
        }
    }

    fn progress(&self) -> CalibrationProgress {
        let p = self.est.progress();
        let mut names = Vec::new();
        let mut fr = Vec::new();
        let cfg = self.est.config();
        if !self.set.static_mode {
            names.push("heading_change".to_string());
            fr.push(if cfg.ready_min_heading_change_rad > 0.0 {
                (p.heading_change_rad / cfg.ready_min_heading_change_rad).min(1.0)
            } else {
                1.0
            });
        }
        let need = if self.set.static_mode { 1 } else { cfg.ready_min_sweeps_in_view.max(1) };
        let have: Vec<usize> = p.sweeps_in_view.clone().unwrap_or_else(|| p.sweeps_per_sensor.clone());
        for (s, sen) in self.sensors.iter().enumerate() {
            let what = if p.sweeps_in_view.is_some() { "sweeps_with_target" } else { "sweeps" };
            names.push(format!("{what}/{}", sen.name));
            fr.push((have.get(s).copied().unwrap_or(0) as f64 / need as f64).min(1.0));
        }
        let reasons = self.reasons();
        let mut status = if p.ready {
            if self.set.static_mode {
                format!("ready: sweeps per sensor {:?}", p.sweeps_per_sensor)
            } else {
                format!(
                    "ready: yaw change {:.0} degrees, sweeps per sensor {:?}",
                    p.heading_change_rad.to_degrees(),
                    have
                )
            }
        } else {
            self.named(&p.reasons.join("; "))
        };
        if !self.set.static_mode && !p.expected_unobservable.is_empty() {
            let _ = write!(status, " | expected undetermined so far: {}", p.expected_unobservable.join(", "));
        }
        CalibrationProgress {
            coverage_names: names,
            coverage_fractions: fr,
            sample_unit: "sweeps and pose messages".into(),
            samples_accepted: self.accepted,
            samples_rejected: self.rejected.values().sum(),
            rejection_reasons: reasons.iter().map(|r| r.0.clone()).collect(),
            rejection_counts: reasons.iter().map(|r| r.1).collect(),
            ready: p.ready,
            status,
            ..Default::default()
        }
    }

    fn solve(&mut self, ctx: &SolveContext) -> anyhow::Result<Solved<ExtrinsicCalibration>> {
        let rep = self.est.solve().map_err(|e| anyhow::anyhow!("{}", self.named(&e.to_string())))?;
        let e = &rep.estimate;
        let n = self.sensors.len();
        let reference = self.set.reference.min(n - 1);
        let held: Vec<String> = e.observability.held_at_prior.iter().map(|h| self.named(h)).collect();
        let warnings: Vec<String> = rep.warnings.iter().map(|w| self.named(w)).collect();
        let method = if self.set.static_mode {
            "static-overlap ground-aligned point-to-plane ICP"
        } else {
            "ukf-rts poses + joint gmm registration + two-stage solve"
        };
        let mut results = Vec::new();
        for s in 0..n {
            let sen = &self.sensors[s];
            let t = e.vehicle_from_lidar[s];
            let observable: [bool; 6] = if self.set.static_mode {
                if s == e.reference { [false; 6] } else { e.observability.sensor_to_sensor[s] }
            } else {
                let common = e.observability.sensor_to_vehicle;
                let rel = e.observability.sensor_to_sensor.get(s).copied().unwrap_or([false; 6]);
                std::array::from_fn(|a| common[a] && (s == e.reference || rel[a]))
            };
            let (residual, used, rej) = if self.set.static_mode {
                let a = rep.residuals.direct_after.get(s).copied().unwrap_or_default();
                (a.rms_m, a.count as u32, 0u32)
            } else {
                let u = &rep.usage;
                let g = |v: &Vec<usize>| v.get(s).copied().unwrap_or(0) as u32;
                (
                    rep.residuals.pair_rms_final_m,
                    g(&u.views_per_sensor),
                    g(&u.no_pose) + g(&u.pose_too_uncertain) + g(&u.target_not_in_view) + g(&u.target_rejected),
                )
            };
            let mut notes: Vec<String> =
                held.iter().filter(|h| !h.contains("relative to") || h.starts_with(&sen.name)).cloned().collect();
            notes.extend(warnings.iter().cloned());
            if self.set.static_mode {
                notes.push(format!(
                    "static mode: relative to {} (held at its initial guess); the rig's sensor-to-vehicle is that guess",
                    self.sensors[e.reference].name
                ));
                if let (Some(b), Some(a)) = (rep.residuals.direct_before.get(s), rep.residuals.direct_after.get(s)) {
                    notes.push(format!(
                        "point-to-plane vs the other sensors: rms {:.4} -> {:.4} m, median |r| {:.4} -> {:.4} m",
                        b.rms_m, a.rms_m, b.median_abs_m, a.median_abs_m
                    ));
                }
            } else {
                notes.push(format!(
                    "pair rms {:.4} -> {:.4} m, registration rms {:.4} m",
                    rep.residuals.pair_rms_initial_m, rep.residuals.pair_rms_final_m, rep.residuals.registration_rms_m
                ));
            }
            notes.push(
                "covariance chart: [t, rotation vector] applied on the left in base_frame (decoupled), \
                 m and rad; held directions carry the prior variance"
                    .into(),
            );
            let c = e.covariance[s];
            let mut cov = [0.0; 36];
            for i in 0..6 {
                for j in 0..6 {
                    cov[6 * i + j] = c[(i, j)];
                }
            }
            let mut reasons = Vec::new();
            if !self.set.static_mode {
                let u = &rep.usage;
                for (k, v) in [
                    ("no vehicle pose at the sweep time", &u.no_pose),
                    ("vehicle pose too uncertain", &u.pose_too_uncertain),
                    ("target not in view", &u.target_not_in_view),
                    ("target rejected (ground / outlier / extent checks)", &u.target_rejected),
                ] {
                    if let Some(&c) = v.get(s)
                        && c > 0
                    {
                        reasons.push(format!("{c} sweeps: {k}"));
                    }
                }
            }
            let header = Header { stamp: ctx.stamp, frame_id: self.set.base_frame.clone() };
            results.push(ExtrinsicCalibration {
                header: header.clone(),
                transform: calib_convert::tf::transform_stamped(&self.set.base_frame, &sen.frame, ctx.stamp, &t),
                covariance: cov,
                observable,
                residual_rms: residual,
                residual_unit: "m".into(),
                observations_used: used,
                observations_rejected: rej,
                rejection_reasons: reasons,
                method: method.into(),
                termination: format!("{:?}", rep.termination),
                notes,
                provenance: ctx.provenance.clone(),
            });
        }
        let mut solved = Solved::new(results[reference].clone(), String::new());
        for (s, r) in results.iter().enumerate() {
            solved.transforms.push(r.transform.clone());
            solved.latched.push(Outgoing::latched(&format!("~/{}/extrinsic", self.sensors[s].name), r)?);
        }
        // Merged cloud and picture.
        let (before, after, frame): (Vec<SensorPoint>, Vec<SensorPoint>, String) = if self.set.static_mode {
            let mut b = Vec::new();
            let mut a = Vec::new();
            let total: usize = self.sensors.iter().flat_map(|s| s.kept.iter().map(Vec::len)).sum();
            let stride = total.div_ceil(self.set.merged_max.max(1)).max(1);
            for (s, sen) in self.sensors.iter().enumerate() {
                for p in sen.kept.iter().flatten().step_by(stride) {
                    b.push((s, sen.initial.transform_point(&(*p).into()).coords));
                    a.push((s, e.vehicle_from_lidar[s].transform_point(&(*p).into()).coords));
                }
            }
            (b, a, self.set.base_frame.clone())
        } else {
            (rep.target_points_initial.clone(), rep.target_points_final.clone(), self.world_frame.clone())
        };
        let stride = after.len().div_ceil(self.set.merged_max.max(1)).max(1);
        let pts: Vec<Point3<f64>> = after.iter().step_by(stride).map(|(_, p)| Point3::from(*p)).collect();
        let ids: Vec<f32> = after.iter().step_by(stride).map(|(s, _)| *s as f32).collect();
        let mut cloud = calib_convert::cloud::encode_xyzi(&pts, Some(ids.as_slice()));
        cloud.header = Header { stamp: ctx.stamp, frame_id: frame };
        solved.latched.push(Outgoing::latched("~/merged_cloud", &cloud)?);
        match picture::topdown(&before, &after, self.set.static_mode) {
            Ok(png) => solved.files.push(("topdown.png".into(), png)),
            Err(err) => solved.warnings.push(format!("top-down picture not written: {err}")),
        }
        solved.files.push(("extrinsics.yaml".into(), self.extrinsics_yaml(&results).into_bytes()));
        solved.files.push(("extrinsics.json".into(), serde_json::to_vec_pretty(&self.extrinsics_json(&results))?));
        solved.files.push(("extrinsics.urdf".into(), self.urdf(&results).into_bytes()));
        let mut summary = String::new();
        for (s, r) in results.iter().enumerate() {
            let v = xyz_rpy_deg(&e.vehicle_from_lidar[s]);
            let _ = write!(
                summary,
                "{}: xyz ({:.3}, {:.3}, {:.3}) m rpy ({:.2}, {:.2}, {:.2}) deg, {} of 6 determined; ",
                self.sensors[s].name,
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5],
                r.observable.iter().filter(|b| **b).count()
            );
        }
        let _ = write!(summary, "{:?}", rep.termination);
        solved.summary = summary;
        solved.warnings.extend(warnings);
        solved.warnings.extend(held);
        Ok(solved)
    }

    fn reconfigure(&mut self, params: &Params) -> Result<(), String> {
        if self.accepted > 0 {
            return Err(
                "multilidar_calibrator takes parameter changes only before the first message; restart it".into()
            );
        }
        *self = MultiLidar::from_params(params).map_err(|e| format!("{e:#}"))?;
        Ok(())
    }
}

impl MultiLidar {
    fn extrinsics_json(&self, results: &[ExtrinsicCalibration]) -> serde_json::Value {
        let sensors: Vec<serde_json::Value> = results
            .iter()
            .zip(&self.sensors)
            .map(|(r, s)| {
                let t = calib_convert::tf::isometry(&r.transform.transform).unwrap_or_else(|_| Isometry3::identity());
                let std: Vec<f64> = (0..6).map(|i| r.covariance[7 * i].max(0.0).sqrt()).collect();
                serde_json::json!({
                    "name": s.name,
                    "topic": s.topic,
                    "parent_frame": r.transform.header.frame_id,
                    "child_frame": r.transform.child_frame_id,
                    "xyz_rpy_deg": xyz_rpy_deg(&t),
                    "initial_xyz_rpy_deg": xyz_rpy_deg(&s.initial),
                    "quaternion_xyzw": [t.rotation.i, t.rotation.j, t.rotation.k, t.rotation.w],
                    "std_xyz_m_rot_rad": std,
                    "observable": r.observable,
                    "residual_rms_m": r.residual_rms,
                    "notes": r.notes,
                })
            })
            .collect();
        serde_json::json!({ "base_frame": self.set.base_frame, "reference": self.sensors[self.set.reference.min(self.sensors.len() - 1)].name, "sensors": sensors })
    }

    fn extrinsics_yaml(&self, results: &[ExtrinsicCalibration]) -> String {
        let mut y = format!("# {} <- LiDAR extrinsics (xyz m, rpy deg Rz*Ry*Rx, std m / rad)\n", self.set.base_frame);
        let _ = writeln!(y, "base_frame: {}", self.set.base_frame);
        let _ = writeln!(y, "sensors:");
        for (r, s) in results.iter().zip(&self.sensors) {
            let t = calib_convert::tf::isometry(&r.transform.transform).unwrap_or_else(|_| Isometry3::identity());
            let v = xyz_rpy_deg(&t);
            let std: Vec<String> = (0..6).map(|i| format!("{:.6}", r.covariance[7 * i].max(0.0).sqrt())).collect();
            let _ = writeln!(y, "  - name: {}", s.name);
            let _ = writeln!(y, "    frame: {}", r.transform.child_frame_id);
            let _ = writeln!(y, "    xyz: [{:.6}, {:.6}, {:.6}]", v[0], v[1], v[2]);
            let _ = writeln!(y, "    rpy_deg: [{:.5}, {:.5}, {:.5}]", v[3], v[4], v[5]);
            let _ = writeln!(
                y,
                "    quaternion_xyzw: [{:.9}, {:.9}, {:.9}, {:.9}]",
                t.rotation.i, t.rotation.j, t.rotation.k, t.rotation.w
            );
            let _ = writeln!(y, "    std: [{}]", std.join(", "));
            let _ = writeln!(y, "    observable: {:?}", r.observable);
            let _ = writeln!(y, "    residual_rms_m: {:.6}", r.residual_rms);
        }
        y
    }

    fn urdf(&self, results: &[ExtrinsicCalibration]) -> String {
        let mut u = String::from("<!-- arbicalib multilidar_calibrator: paste into the robot's URDF -->\n");
        for r in results {
            let t = calib_convert::tf::isometry(&r.transform.transform).unwrap_or_else(|_| Isometry3::identity());
            let (ro, pi, ya) = t.rotation.euler_angles();
            let v = t.translation.vector;
            let c = &r.transform.child_frame_id;
            let _ = writeln!(u, "<link name=\"{c}\"/>");
            let _ = writeln!(
                u,
                "<joint name=\"{c}_joint\" type=\"fixed\">\n  <parent link=\"{}\"/>\n  <child link=\"{c}\"/>\n  \
                 <origin xyz=\"{:.6} {:.6} {:.6}\" rpy=\"{:.7} {:.7} {:.7}\"/>\n</joint>",
                r.transform.header.frame_id, v.x, v.y, v.z, ro, pi, ya
            );
        }
        u
    }
}
