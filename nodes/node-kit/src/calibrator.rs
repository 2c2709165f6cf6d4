//! The trait a calibrator implements, and the values that cross it.
use calib_bag::Qos;
use calib_msgs::arbicalib_msgs::{CalibrationProgress, Provenance};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::TransformStamped;
use calib_msgs::{RosMessage, geometry_msgs as g, nav_msgs, sensor_msgs as s, tf2_msgs};
use serde::Serialize;

use crate::params::Params;

/// An input message, owned.
#[derive(Debug, Clone, PartialEq)]
#[allow(missing_docs, clippy::large_enum_variant)]
pub enum Input {
    Imu(s::Imu),
    MagneticField(s::MagneticField),
    PointCloud2(s::PointCloud2),
    Image(s::Image),
    CompressedImage(s::CompressedImage),
    CameraInfo(s::CameraInfo),
    Odometry(nav_msgs::Odometry),
    TFMessage(tf2_msgs::TFMessage),
    PoseStamped(g::PoseStamped),
    PoseWithCovarianceStamped(g::PoseWithCovarianceStamped),
    NavSatFix(s::NavSatFix),
}

/// Which message type an input topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum InputKind {
    Imu,
    MagneticField,
    PointCloud2,
    Image,
    CompressedImage,
    CameraInfo,
    Odometry,
    TFMessage,
    PoseStamped,
    PoseWithCovarianceStamped,
    NavSatFix,
}

impl InputKind {
    /// ROS type name.
    pub fn ros_name(self) -> &'static str {
        match self {
            InputKind::Imu => s::Imu::ROS_NAME,
            InputKind::MagneticField => s::MagneticField::ROS_NAME,
            InputKind::PointCloud2 => <s::PointCloud2>::ROS_NAME,
            InputKind::Image => <s::Image>::ROS_NAME,
            InputKind::CompressedImage => <s::CompressedImage>::ROS_NAME,
            InputKind::CameraInfo => s::CameraInfo::ROS_NAME,
            InputKind::Odometry => nav_msgs::Odometry::ROS_NAME,
            InputKind::TFMessage => tf2_msgs::TFMessage::ROS_NAME,
            InputKind::PoseStamped => g::PoseStamped::ROS_NAME,
            InputKind::PoseWithCovarianceStamped => g::PoseWithCovarianceStamped::ROS_NAME,
            InputKind::NavSatFix => s::NavSatFix::ROS_NAME,
        }
    }
}

impl Input {
    /// Header stamp (first transform's for TFMessage).
    pub fn stamp(&self) -> Option<Time> {
        Some(match self {
            Input::Imu(m) => m.header.stamp,
            Input::MagneticField(m) => m.header.stamp,
            Input::PointCloud2(m) => m.header.stamp,
            Input::Image(m) => m.header.stamp,
            Input::CompressedImage(m) => m.header.stamp,
            Input::CameraInfo(m) => m.header.stamp,
            Input::Odometry(m) => m.header.stamp,
            Input::TFMessage(m) => m.transforms.first()?.header.stamp,
            Input::PoseStamped(m) => m.header.stamp,
            Input::PoseWithCovarianceStamped(m) => m.header.stamp,
            Input::NavSatFix(m) => m.header.stamp,
        })
    }
    /// Decode a bag message of `kind`.
    pub fn decode(kind: InputKind, m: &calib_bag::RawMessage<'_>) -> Result<Input, calib_bag::BagError> {
        Ok(match kind {
            InputKind::Imu => Input::Imu(m.decode()?),
            InputKind::MagneticField => Input::MagneticField(m.decode()?),
            InputKind::PointCloud2 => Input::PointCloud2(m.decode()?),
            InputKind::Image => Input::Image(m.decode()?),
            InputKind::CompressedImage => Input::CompressedImage(m.decode()?),
            InputKind::CameraInfo => Input::CameraInfo(m.decode()?),
            InputKind::Odometry => Input::Odometry(m.decode()?),
            InputKind::TFMessage => Input::TFMessage(m.decode()?),
            InputKind::PoseStamped => Input::PoseStamped(m.decode()?),
            InputKind::PoseWithCovarianceStamped => Input::PoseWithCovarianceStamped(m.decode()?),
            InputKind::NavSatFix => Input::NavSatFix(m.decode()?),
        })
    }
}

/// QoS an input subscribes with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputQos {
    /// Sensor data: best effort, keep last (matches reliable and best-effort publishers).
    Sensor,
    /// Latched inputs (e.g. a static camera_info): reliable + transient_local.
    Latched,
}

/// One input topic.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSpec {
    /// Topic as the calibrator names it (relative, e.g. `imu/data_raw`; remappable).
    pub topic: String,
    /// Message type.
    pub kind: InputKind,
    /// QoS.
    pub qos: InputQos,
    /// Whether silence on it is a problem (WARN / STALE).
    pub required: bool,
}

impl InputSpec {
    /// A required sensor-data input.
    pub fn sensor(topic: &str, kind: InputKind) -> Self {
        InputSpec { topic: topic.into(), kind, qos: InputQos::Sensor, required: true }
    }
    /// An optional sensor-data input.
    pub fn optional(topic: &str, kind: InputKind) -> Self {
        InputSpec { required: false, ..Self::sensor(topic, kind) }
    }
}

/// Why a message was not used. `reason` is a short stable key (counted per key), `detail`
/// the specific numbers (logged, rate-limited).
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    /// Short key, e.g. `non_finite`, `image_too_short`.
    pub reason: String,
    /// Details.
    pub detail: String,
}

impl Rejection {
    /// New rejection.
    pub fn new(reason: &str, detail: impl Into<String>) -> Self {
        Rejection { reason: reason.into(), detail: detail.into() }
    }
}

impl From<calib_convert::Error> for Rejection {
    fn from(e: calib_convert::Error) -> Self {
        use calib_convert::Error as E;
        let reason = match &e {
            E::MissingField { .. } => "cloud_missing_field",
            E::BadDatatype { .. } => "cloud_bad_datatype",
            E::FieldOutsidePoint { .. } | E::ZeroPointStep { .. } | E::RowStepTooSmall { .. } => "cloud_bad_layout",
            E::DataTooShort { what: "Image", .. } => "image_too_short",
            E::DataTooShort { .. } => "cloud_too_short",
            E::StepTooSmall { .. } => "image_bad_step",
            E::UnsupportedEncoding(_) => "image_unsupported_encoding",
            E::Decode { .. } => "image_decode_failed",
            E::NonFinite { .. } => "non_finite",
            E::ZeroVector { .. } => "zero_vector",
            E::BadQuaternion { .. } => "bad_quaternion",
        };
        Rejection::new(reason, e.to_string())
    }
}

/// A message a calibrator publishes (and node-kit records into `output.mcap`).
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Topic (relative, `~/x` or absolute; resolved and remapped by node-kit).
    pub topic: String,
    /// ROS type.
    pub type_name: &'static str,
    /// CDR with its 4-byte encapsulation header.
    pub cdr: Vec<u8>,
    /// QoS offered.
    pub qos: Qos,
    /// Log time to record it at in `output.mcap` (default: the time it was produced). Used
    /// for streams regenerated after a bag-mode solve, e.g. the corrected data of the whole bag.
    pub log_time_ns: Option<u64>,
}

impl Outgoing {
    /// Encode `msg` for `topic`.
    pub fn new<T: Serialize + RosMessage>(topic: &str, msg: &T, qos: Qos) -> anyhow::Result<Self> {
        let cdr = calib_bag::cdr::encode(msg).map_err(|e| anyhow::anyhow!("encoding {}: {e}", T::ROS_NAME))?;
        Ok(Outgoing { topic: topic.into(), type_name: T::ROS_NAME, cdr, qos, log_time_ns: None })
    }
    /// A stream (reliable, volatile, keep last 10), e.g. a corrected sensor stream.
    pub fn stream<T: Serialize + RosMessage>(topic: &str, msg: &T) -> anyhow::Result<Self> {
        Self::new(topic, msg, Qos::DEFAULT)
    }
    /// Record this message at `ns` (nanoseconds since the epoch) in `output.mcap`.
    pub fn at_nanos(mut self, ns: u64) -> Self {
        self.log_time_ns = Some(ns);
        self
    }
    /// A latched output (reliable, transient_local, depth 1), e.g. calibrated camera_info.
    pub fn latched<T: Serialize + RosMessage>(topic: &str, msg: &T) -> anyhow::Result<Self> {
        Self::new(topic, msg, Qos::LATCHED)
    }
}

/// What a solve produced.
#[derive(Debug, Clone)]
pub struct Solved<R> {
    /// The result message (published latched on the result topic, written as
    /// result.yaml / result.json).
    pub result: R,
    /// Transforms for `/tf_static` (all in one TFMessage).
    pub transforms: Vec<TransformStamped>,
    /// Extra latched outputs (calibrated camera_info, overlays).
    pub latched: Vec<Outgoing>,
    /// Extra files for the output directory (name, bytes), written atomically.
    pub files: Vec<(String, Vec<u8>)>,
    /// One line for the log and the bag-mode summary.
    pub summary: String,
    /// Quality warnings (diagnostics WARN).
    pub warnings: Vec<String>,
    /// Services to call with the result (live mode only; a bag run does not call them).
    pub service_calls: Vec<ServiceCall>,
}

/// A service call a solve asks for, e.g. storing a camera calibration in the camera driver.
#[derive(Debug, Clone, PartialEq)]
pub enum ServiceCall {
    /// sensor_msgs/srv/SetCameraInfo on `service` (relative names resolve like topics: a camera
    /// driver serves `<camera namespace>/set_camera_info`). The outcome is logged and a failure
    /// (no server within 10 s, no answer within 5 s, `success: false`) is a diagnostics warning.
    SetCameraInfo {
        /// Service name.
        service: String,
        /// The calibration to store.
        camera_info: calib_msgs::sensor_msgs::CameraInfo,
    },
}

impl ServiceCall {
    /// The service name as given.
    pub fn service(&self) -> &str {
        match self {
            ServiceCall::SetCameraInfo { service, .. } => service,
        }
    }
}

impl<R> Solved<R> {
    /// A result with nothing else.
    pub fn new(result: R, summary: impl Into<String>) -> Self {
        Solved {
            result,
            transforms: vec![],
            latched: vec![],
            files: vec![],
            summary: summary.into(),
            warnings: vec![],
            service_calls: vec![],
        }
    }
}

/// What a solve knows about its context.
#[derive(Debug, Clone)]
pub struct SolveContext {
    /// Provenance to embed in the result.
    pub provenance: Provenance,
    /// Stamp of the newest accepted input (stamp outputs with it, not with wall time).
    pub stamp: Time,
}

/// How the node is being run, told to the calibrator once before the first input
/// ([`Calibrator::set_mode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunMode {
    /// Subscribed to live DDS topics: streams in `out` are published as they come.
    Live,
    /// Reading a bag with `--bag`: streams are recorded into `output.mcap`; anything that should
    /// cover the whole bag belongs in [`Calibrator::finish_bag`].
    Bag,
}

/// A calibrator as node-kit drives it. Implementations wrap a pure estimator.
pub trait Calibrator: Send + 'static {
    /// The result message.
    type Result: Serialize + RosMessage + Clone + Send + 'static;
    /// Input topics.
    fn inputs(&self) -> Vec<InputSpec>;
    /// Take one message of input `topic` (as named in [`InputSpec::topic`]). Streams to
    /// publish (corrected data, overlays) go into `out`.
    fn push(&mut self, topic: &str, input: &Input, out: &mut Vec<Outgoing>) -> Result<(), Rejection>;
    /// Progress (node-kit stamps it and adds its own rejection counts).
    fn progress(&self) -> CalibrationProgress;
    /// Solve on everything accepted so far (runs off the async executor).
    fn solve(&mut self, ctx: &SolveContext) -> anyhow::Result<Solved<Self::Result>>;
    /// Bag mode only, after the final successful solve: messages regenerated for the whole bag
    /// with the final calibration (e.g. corrected sensor streams, with [`Outgoing::at_nanos`] set
    /// to each input's log time). They are recorded into `output.mcap`. Default: none.
    fn finish_bag(&mut self, _out: &mut Vec<Outgoing>) {}
    /// Called once, before the first input, with the mode the node runs in. Default: ignored.
    fn set_mode(&mut self, _mode: RunMode) {}
    /// Topic of the latched result.
    fn result_topic(&self) -> String {
        "~/result".into()
    }
    /// Parameters changed at run time (`ros2 param set`); values are already checked.
    fn reconfigure(&mut self, _params: &Params) -> Result<(), String> {
        Ok(())
    }
}
