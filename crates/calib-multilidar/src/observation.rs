//! Plain-value inputs of the calibrator.

use nalgebra::{Isometry3, Matrix2, Matrix3, Matrix6, Vector3};

/// One LiDAR sweep in the sensor's own frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// Sensor index (0-based, order of `Config::initial_vehicle_from_lidar`).
    pub sensor: usize,
    /// Sweep reference time (s).
    pub time_s: f64,
    /// Points in the sensor frame (m). Non-finite points are dropped and counted.
    pub points: Vec<Vector3<f64>>,
    /// Optional per-point capture time (s), for de-skewing; same length as `points`.
    pub point_time_s: Option<Vec<f64>>,
}

/// A full vehicle pose from a localiser, in the local metric world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMeasurement {
    /// Time (s).
    pub time_s: f64,
    /// `world_from_vehicle`.
    pub world_from_vehicle: Isometry3<f64>,
    /// Covariance of x, y, z (m) and roll, pitch, yaw (rad, `Rz Ry Rx` Euler angles).
    pub covariance: Matrix6<f64>,
}

/// Wheel / visual odometry: an optional pose (same frame and layout as [`PoseMeasurement`])
/// and the body twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryMeasurement {
    /// Time (s).
    pub time_s: f64,
    /// Optional pose with its covariance (x, y, z, roll, pitch, yaw).
    pub pose: Option<(Isometry3<f64>, Matrix6<f64>)>,
    /// Forward speed (m/s).
    pub forward_speed_m_s: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate_rad_s: f64,
    /// Covariance of (forward speed, yaw rate).
    pub twist_covariance: Matrix2<f64>,
}

/// IMU: yaw rate and optionally the roll / pitch attitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuMeasurement {
    /// Time (s).
    pub time_s: f64,
    /// Yaw rate about the vehicle z axis (rad/s).
    pub yaw_rate_rad_s: f64,
    /// Its standard deviation (rad/s).
    pub yaw_rate_std_rad_s: f64,
    /// Optional (roll, pitch) attitude (rad).
    pub roll_pitch_rad: Option<(f64, f64)>,
    /// Standard deviation of roll and pitch (rad).
    pub attitude_std_rad: f64,
}

/// A GNSS position fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GnssMeasurement {
    /// Already in the local metric world frame (x east, y north, z up).
    Local {
        /// Time (s).
        time_s: f64,
        /// Position of the vehicle origin (m).
        position_m: Vector3<f64>,
        /// Covariance (m^2).
        covariance: Matrix3<f64>,
    },
    /// WGS-84 geodetic; converted to local ENU about `Config::gnss_origin` or the first fix.
    Geodetic {
        /// Time (s).
        time_s: f64,
        /// Latitude (deg).
        latitude_deg: f64,
        /// Longitude (deg).
        longitude_deg: f64,
        /// Ellipsoidal altitude (m).
        altitude_m: f64,
        /// Covariance in east, north, up (m^2).
        covariance_enu: Matrix3<f64>,
    },
}

impl GnssMeasurement {
    /// Time of the fix (s).
    pub fn time_s(&self) -> f64 {
        match self {
            Self::Local { time_s, .. } | Self::Geodetic { time_s, .. } => *time_s,
        }
    }
}

/// Anything the calibrator accepts.
#[derive(Debug, Clone, PartialEq)]
pub enum Observation {
    /// A LiDAR sweep.
    Sweep(Sweep),
    /// A localiser pose.
    Pose(PoseMeasurement),
    /// Odometry.
    Odometry(OdometryMeasurement),
    /// IMU.
    Imu(ImuMeasurement),
    /// GNSS.
    Gnss(GnssMeasurement),
}

impl Observation {
    /// Time stamp (s).
    pub fn time_s(&self) -> f64 {
        match self {
            Self::Sweep(s) => s.time_s,
            Self::Pose(p) => p.time_s,
            Self::Odometry(o) => o.time_s,
            Self::Imu(i) => i.time_s,
            Self::Gnss(g) => g.time_s(),
        }
    }
}

/// What `push` did with an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// A sweep was stored.
    Sweep {
        /// Sensor index.
        sensor: usize,
        /// Points kept.
        points: usize,
        /// Non-finite points dropped.
        dropped_non_finite: usize,
    },
    /// A motion measurement was stored.
    Motion,
}

/// Why `push` refused an observation (counted in [`crate::InputCounts`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// Sensor index not configured.
    #[error("sensor {sensor} not configured (rig has {n_sensors})")]
    UnknownSensor {
        /// Index given.
        sensor: usize,
        /// Sensors configured.
        n_sensors: usize,
    },
    /// No finite point in the sweep.
    #[error("sweep of sensor {sensor} has no finite point")]
    EmptySweep {
        /// Sensor index.
        sensor: usize,
    },
    /// Time stamp NaN or infinite.
    #[error("time stamp is not finite")]
    NonFiniteTime,
    /// Older than the previous observation of the same stream.
    #[error("time {time_s} s is before the previous {last_s} s of the same stream")]
    OutOfOrder {
        /// Time given.
        time_s: f64,
        /// Previous time of the stream.
        last_s: f64,
    },
    /// A value or covariance that is not finite or not positive.
    #[error("measurement value or covariance is not finite / positive")]
    BadValue,
    /// Per-point times of a different length than the points.
    #[error("per-point times: {got}, points: {expected}")]
    PointTimeLength {
        /// Times given.
        got: usize,
        /// Points given.
        expected: usize,
    },
}
