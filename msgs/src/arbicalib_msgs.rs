//! arbicalib_msgs: the project's own result messages. The `.msg` definitions are in `msgs/msg/`
//! (a ROS interface package buildable with colcon); these structs mirror them field by field.
use crate::builtin_interfaces::Time;
use crate::geometry_msgs::{Quaternion, TransformStamped, Vector3};
use crate::sensor_msgs::CameraInfo;
use crate::std_msgs::Header;
use serde::{Deserialize, Serialize};

/// arbicalib_msgs/msg/Provenance: where a result came from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Robot identifier.
    pub robot_id: String,
    /// Fleet identifier.
    pub fleet_id: String,
    /// Fully qualified node name.
    pub node_name: String,
    /// [`Provenance::SOURCE_LIVE`] or [`Provenance::SOURCE_BAG`].
    pub source: u8,
    /// Bag path when the source is a bag.
    pub bag_path: String,
    /// Stamp of the first observation used.
    pub data_start: Time,
    /// Stamp of the last observation used.
    pub data_end: Time,
    /// Software version, e.g. `arbicalib 0.1.0`.
    pub software_version: String,
    /// Wall-clock time of the solve.
    pub solve_time: Time,
}
impl Provenance {
    /// Data came from live DDS subscriptions.
    pub const SOURCE_LIVE: u8 = 0;
    /// Data came from a rosbag2 file.
    pub const SOURCE_BAG: u8 = 1;
}
crate::ros_message!(
    Provenance,
    "arbicalib_msgs/msg/Provenance",
    "RIHS01_8382024674059bdd7cb2f79d01b36df681959e687e74e864d44b49688fb1f6f6"
);

/// arbicalib_msgs/msg/ViewGravity: gravity of one camera view.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewGravity {
    /// Image stamp.
    pub stamp: Time,
    /// Unit gravity ("down") in the optical frame.
    pub gravity: Vector3,
    /// Row-major covariance of `gravity`.
    pub gravity_covariance: [f64; 9],
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Roll standard deviation, rad.
    pub roll_std: f64,
    /// Pitch standard deviation, rad.
    pub pitch_std: f64,
    /// Whether the view was used in the final solve.
    pub used: bool,
    /// Why the view was rejected (empty when used).
    pub rejection_reason: String,
}
crate::ros_message!(
    ViewGravity,
    "arbicalib_msgs/msg/ViewGravity",
    "RIHS01_db3efca640f4f5688bad71fb44c1b21fef584aa1ca2843b071e508882c7d453e"
);

/// arbicalib_msgs/msg/CameraCalibration: intrinsics and per-view gravity with quality.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// Stamp and optical frame.
    pub header: Header,
    /// The calibration in CameraInfo form.
    pub camera_info: CameraInfo,
    /// Native model fitted.
    pub camera_model: String,
    /// Native parameters.
    pub model_params: Vec<f64>,
    /// Names of the native parameters.
    pub model_param_names: Vec<String>,
    /// Standard deviations of the native parameters.
    pub model_param_std: Vec<f64>,
    /// Row-major covariance of the native parameters.
    pub intrinsics_covariance: Vec<f64>,
    /// Vertical field of view, rad.
    pub vfov: f64,
    /// Its standard deviation, rad.
    pub vfov_std: f64,
    /// RMS pixel difference between native model and camera_info's model.
    pub distortion_conversion_rms_px: f64,
    /// Per-view gravity.
    pub views: Vec<ViewGravity>,
    /// Residual RMS.
    pub residual_rms: f64,
    /// Residual median.
    pub residual_median: f64,
    /// Unit of the residuals.
    pub residual_unit: String,
    /// Views used.
    pub views_used: u32,
    /// Views rejected.
    pub views_rejected: u32,
    /// Solver iterations.
    pub iterations: u32,
    /// Termination reason.
    pub termination: String,
    /// Notes on quality and observability.
    pub notes: Vec<String>,
    /// Provenance.
    pub provenance: Provenance,
}
crate::ros_message!(
    CameraCalibration,
    "arbicalib_msgs/msg/CameraCalibration",
    "RIHS01_8c1945d7296732f420bd385df893293f73f8c06a911a3e155085d64bbe9599cb"
);

/// arbicalib_msgs/msg/ExtrinsicCalibration: `transform` maps child-frame points into the parent
/// frame (parent_from_child), as on `/tf_static`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtrinsicCalibration {
    /// Stamp.
    pub header: Header,
    /// parent_from_child.
    pub transform: TransformStamped,
    /// Row-major 6x6 covariance over the left perturbation [x y z rx ry rz] in the parent frame.
    #[serde(with = "crate::fixed_array")]
    pub covariance: [f64; 36],
    /// Which of the 6 directions the data determined (false = held at the prior).
    pub observable: [bool; 6],
    /// Residual RMS.
    pub residual_rms: f64,
    /// Unit of the residuals.
    pub residual_unit: String,
    /// Observations used.
    pub observations_used: u32,
    /// Observations rejected.
    pub observations_rejected: u32,
    /// Rejection reasons.
    pub rejection_reasons: Vec<String>,
    /// Method.
    pub method: String,
    /// Termination reason.
    pub termination: String,
    /// Notes.
    pub notes: Vec<String>,
    /// Provenance.
    pub provenance: Provenance,
}
impl Default for ExtrinsicCalibration {
    fn default() -> Self {
        ExtrinsicCalibration {
            header: Header::default(),
            transform: TransformStamped::default(),
            covariance: [0.0; 36],
            observable: [false; 6],
            residual_rms: 0.0,
            residual_unit: String::new(),
            observations_used: 0,
            observations_rejected: 0,
            rejection_reasons: Vec::new(),
            method: String::new(),
            termination: String::new(),
            notes: Vec::new(),
            provenance: Provenance::default(),
        }
    }
}
crate::ros_message!(
    ExtrinsicCalibration,
    "arbicalib_msgs/msg/ExtrinsicCalibration",
    "RIHS01_5ce7b2465c3415201a8d2dcbd1eedc6c9b780a06f35ce3c34407952f78822da2"
);

/// arbicalib_msgs/msg/ImuCalibration: accelerometer and magnetometer calibration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ImuCalibration {
    /// Stamp and accelerometer frame.
    pub header: Header,
    /// Accelerometer gain, row-major.
    pub accel_gain: [f64; 9],
    /// Accelerometer bias, m/s^2.
    pub accel_bias: [f64; 3],
    /// Magnetometer gain, row-major.
    pub mag_gain: [f64; 9],
    /// Magnetometer bias, tesla.
    pub mag_bias: [f64; 3],
    /// Rotation from magnetometer axes to accelerometer axes.
    pub accel_from_mag: Quaternion,
    /// Dip angle, rad.
    pub magnetic_dip: f64,
    /// Its standard deviation, rad.
    pub magnetic_dip_std: f64,
    /// Field magnitude, tesla.
    pub field_norm: f64,
    /// Gravity magnitude, m/s^2.
    pub gravity_norm: f64,
    /// Accelerometer noise covariance, row-major, m^2/s^4.
    pub accel_noise_covariance: [f64; 9],
    /// Magnetometer noise covariance, row-major, tesla^2.
    pub mag_noise_covariance: [f64; 9],
    /// Parameter names.
    pub parameter_names: Vec<String>,
    /// Parameter values.
    pub parameter_values: Vec<f64>,
    /// Parameter standard deviations.
    pub parameter_std: Vec<f64>,
    /// Accelerometer residual RMS, m/s^2.
    pub accel_residual_rms: f64,
    /// Magnetometer residual RMS, tesla.
    pub mag_residual_rms: f64,
    /// Dip residual RMS, rad.
    pub dip_residual_rms: f64,
    /// Static sets used.
    pub sets_used: u32,
    /// Static sets rejected.
    pub sets_rejected: u32,
    /// Termination reason.
    pub termination: String,
    /// Notes.
    pub notes: Vec<String>,
    /// Provenance.
    pub provenance: Provenance,
}
crate::ros_message!(
    ImuCalibration,
    "arbicalib_msgs/msg/ImuCalibration",
    "RIHS01_42ab23fe6231b6f96a6e4daf73a594915bc4034e182fa7e820aec94709a98e2d"
);

/// arbicalib_msgs/msg/CalibrationProgress, published on `~/progress`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibrationProgress {
    /// Stamp.
    pub header: Header,
    /// Names of the coverage measures.
    pub coverage_names: Vec<String>,
    /// Coverage fractions in [0, 1].
    pub coverage_fractions: Vec<f64>,
    /// Unit of the samples.
    pub sample_unit: String,
    /// Samples accepted.
    pub samples_accepted: u32,
    /// Samples rejected.
    pub samples_rejected: u32,
    /// Rejection reasons.
    pub rejection_reasons: Vec<String>,
    /// Count of each reason.
    pub rejection_counts: Vec<u32>,
    /// Ready to solve.
    pub ready: bool,
    /// Status line.
    pub status: String,
}
crate::ros_message!(
    CalibrationProgress,
    "arbicalib_msgs/msg/CalibrationProgress",
    "RIHS01_9a9ce03aaffcac73c9d905e5e5cf46c1d94b08f8362f243e83680ebcfd0d8f2b"
);
