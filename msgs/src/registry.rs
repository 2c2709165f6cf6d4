//! Every message type of this crate by ROS name: `.msg` text, RIHS01 hash, DDS type name and
//! the rosbag2 / MCAP `ros2msg` schema text.
use crate::RosMessage;

/// Static description of one message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeInfo {
    /// ROS name, `pkg/msg/Type` (or `pkg/srv/Type_Request`).
    pub name: &'static str,
    /// The `.msg` text (fields and constants; nested types fully qualified or package-relative).
    pub definition: &'static str,
    /// RIHS01 type hash.
    pub type_hash: &'static str,
}

macro_rules! info {
    ($ty:ty, $def:expr) => {
        TypeInfo { name: <$ty as RosMessage>::ROS_NAME, definition: $def, type_hash: <$ty as RosMessage>::TYPE_HASH }
    };
}

use crate::{
    arbicalib_msgs as a, builtin_interfaces as b, diagnostic_msgs as d, geometry_msgs as g, nav_msgs as n,
    rosgraph_msgs as r, sensor_msgs as s, std_msgs as st, tf2_msgs as t,
};

const XYZ: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const STAMP: &str = "int32 sec\nuint32 nanosec\n";

/// All types, sorted by name.
pub static TYPES: &[TypeInfo] = &[
    info!(a::CalibrationProgress, include_str!("../msg/CalibrationProgress.msg")),
    info!(a::CameraCalibration, include_str!("../msg/CameraCalibration.msg")),
    info!(a::ExtrinsicCalibration, include_str!("../msg/ExtrinsicCalibration.msg")),
    info!(a::ImuCalibration, include_str!("../msg/ImuCalibration.msg")),
    info!(a::Provenance, include_str!("../msg/Provenance.msg")),
    info!(a::ViewGravity, include_str!("../msg/ViewGravity.msg")),
    info!(b::Duration, STAMP),
    info!(b::Time, STAMP),
    info!(d::DiagnosticArray, "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n"),
    info!(
        d::DiagnosticStatus,
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\n\
         string hardware_id\ndiagnostic_msgs/KeyValue[] values\n"
    ),
    info!(d::KeyValue, "string key\nstring value\n"),
    info!(g::Point, XYZ),
    info!(g::Pose, "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
    info!(g::PoseStamped, "std_msgs/Header header\ngeometry_msgs/Pose pose\n"),
    info!(g::PoseWithCovariance, "geometry_msgs/Pose pose\nfloat64[36] covariance\n"),
    info!(g::PoseWithCovarianceStamped, "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n"),
    info!(g::Quaternion, "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
    info!(g::Transform, "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
    info!(g::TransformStamped, "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"),
    info!(g::Twist, "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"),
    info!(g::TwistWithCovariance, "geometry_msgs/Twist twist\nfloat64[36] covariance\n"),
    info!(g::Vector3, XYZ),
    info!(g::Vector3Stamped, "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n"),
    info!(
        n::Odometry,
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n\
         geometry_msgs/TwistWithCovariance twist\n"
    ),
    info!(r::Clock, "builtin_interfaces/Time clock\n"),
    info!(
        s::CameraInfo,
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n\
         float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n\
         sensor_msgs/RegionOfInterest roi\n"
    ),
    info!(s::CompressedImage, "std_msgs/Header header\nstring format\nuint8[] data\n"),
    info!(
        s::Image,
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n\
         uint32 step\nuint8[] data\n"
    ),
    info!(
        s::Imu,
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
         geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
         geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n"
    ),
    info!(
        s::MagneticField,
        "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\nfloat64[9] magnetic_field_covariance\n"
    ),
    info!(
        s::NavSatFix,
        "uint8 COVARIANCE_TYPE_UNKNOWN=0\nuint8 COVARIANCE_TYPE_APPROXIMATED=1\n\
         uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\nuint8 COVARIANCE_TYPE_KNOWN=3\nstd_msgs/Header header\n\
         sensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\n\
         float64[9] position_covariance\nuint8 position_covariance_type\n"
    ),
    info!(
        s::NavSatStatus,
        "int8 STATUS_UNKNOWN=-2\nint8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\n\
         int8 STATUS_GBAS_FIX=2\nuint16 SERVICE_UNKNOWN=0\nuint16 SERVICE_GPS=1\nuint16 SERVICE_GLONASS=2\n\
         uint16 SERVICE_COMPASS=4\nuint16 SERVICE_GALILEO=8\nint8 status\nuint16 service\n"
    ),
    info!(
        s::PointCloud2,
        "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n\
         bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"
    ),
    info!(
        s::PointField,
        "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\n\
         uint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n"
    ),
    info!(s::RegionOfInterest, "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"),
    info!(s::srv::SetCameraInfoRequest, "sensor_msgs/CameraInfo camera_info\n"),
    info!(s::srv::SetCameraInfoResponse, "bool success\nstring status_message\n"),
    info!(st::Header, "builtin_interfaces/Time stamp\nstring frame_id\n"),
    info!(st::StringMsg, "string data\n"),
    info!(t::TFMessage, "geometry_msgs/TransformStamped[] transforms\n"),
];

/// Description of a type by ROS name (`pkg/msg/Type`; `pkg/Type` is accepted too).
pub fn type_info(name: &str) -> Option<&'static TypeInfo> {
    let full = normalize(name)?;
    TYPES.iter().find(|t| t.name == full)
}

/// `pkg/Type` -> `pkg/msg/Type`; names that already have an interface kind are kept.
fn normalize(name: &str) -> Option<String> {
    let mut parts = name.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(p), Some(t), None, None) => Some(format!("{p}/msg/{t}")),
        (Some(p), Some(k), Some(t), None) => Some(format!("{p}/{k}/{t}")),
        _ => None,
    }
}

/// DDS type name: `sensor_msgs/msg/Imu` -> `sensor_msgs::msg::dds_::Imu_`.
pub fn dds_type_name(name: &str) -> Option<String> {
    let full = normalize(name)?;
    let mut parts = full.split('/');
    let (p, k, t) = (parts.next()?, parts.next()?, parts.next()?);
    Some(format!("{p}::{k}::dds_::{t}_"))
}

/// Nested message types named by the fields of a definition, fully qualified, in field order.
/// `package` resolves package-relative names (`Provenance` inside arbicalib_msgs).
fn nested_types(definition: &str, package: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in definition.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else { continue };
        if line.contains('=') && !line.contains(' ') {
            continue;
        }
        let base = ty.split(['[', '<']).next().unwrap_or(ty);
        if is_primitive(base) {
            continue;
        }
        let full = match base.split_once('/') {
            Some((p, t)) => format!("{p}/msg/{t}"),
            None if base == "Header" => "std_msgs/msg/Header".to_string(),
            None => format!("{package}/msg/{base}"),
        };
        out.push(full);
    }
    out
}

fn is_primitive(t: &str) -> bool {
    matches!(
        t,
        "bool"
            | "byte"
            | "char"
            | "float32"
            | "float64"
            | "int8"
            | "uint8"
            | "int16"
            | "uint16"
            | "int32"
            | "uint32"
            | "int64"
            | "uint64"
            | "string"
            | "wstring"
    )
}

/// The rosbag2 / MCAP schema text (encoding `ros2msg`) of a type: its definition, then each
/// dependency once, depth first in field order, as a line of 80 `=`, `MSG: pkg/Type`, and its
/// definition. `None` when the type or one of its dependencies is unknown.
pub fn schema_text(name: &str) -> Option<String> {
    let root = type_info(name)?;
    let mut out = String::from(root.definition);
    let mut seen: Vec<String> = vec![root.name.to_string()];
    let mut stack: Vec<String> = nested_types(root.definition, package_of(root.name)).into_iter().rev().collect();
    while let Some(dep) = stack.pop() {
        if seen.contains(&dep) {
            continue;
        }
        let info = type_info(&dep)?;
        if !out.ends_with('\n') {
            out.push('\n');
        }
        out.push_str(&"=".repeat(80));
        out.push('\n');
        out.push_str("MSG: ");
        out.push_str(&dep.replacen("/msg/", "/", 1));
        out.push('\n');
        out.push_str(info.definition);
        stack.extend(nested_types(info.definition, package_of(info.name)).into_iter().rev());
        seen.push(dep);
    }
    Some(out)
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_is_sorted_unique_and_complete() {
        for w in TYPES.windows(2) {
            assert!(w[0].name < w[1].name, "{} !< {}", w[0].name, w[1].name);
        }
        for t in TYPES {
            assert!(t.type_hash.starts_with("RIHS01_") && t.type_hash.len() == 71, "{}", t.name);
            assert!(schema_text(t.name).is_some(), "schema of {} has an unknown dependency", t.name);
        }
    }

    #[test]
    fn schema_layout_matches_rosbag2() {
        let s = schema_text("geometry_msgs/msg/PoseStamped").unwrap();
        let sep = "=".repeat(80);
        let parts: Vec<&str> = s.split(&format!("{sep}\n")).collect();
        assert_eq!(parts[0], "std_msgs/Header header\ngeometry_msgs/Pose pose\n");
        assert!(parts[1].starts_with("MSG: std_msgs/Header\n"));
        assert!(parts[2].starts_with("MSG: builtin_interfaces/Time\n"));
        assert!(parts[3].starts_with("MSG: geometry_msgs/Pose\n"));
        assert_eq!(parts.len(), 6);
    }

    #[test]
    fn package_relative_names_resolve() {
        let s = schema_text("arbicalib_msgs/msg/ImuCalibration").unwrap();
        assert!(s.contains("MSG: arbicalib_msgs/Provenance\n"));
        assert_eq!(dds_type_name("sensor_msgs/msg/Imu").unwrap(), "sensor_msgs::msg::dds_::Imu_");
        assert_eq!(type_info("sensor_msgs/Imu").unwrap().name, "sensor_msgs/msg/Imu");
    }
}
