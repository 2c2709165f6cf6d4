//! Typed decode of a bag message by its schema name into the calib-msgs type of that name.
use calib_msgs::{
    RosMessage, arbicalib_msgs as a, builtin_interfaces as b, diagnostic_msgs as d, geometry_msgs as g, nav_msgs as n,
    rosgraph_msgs as r, sensor_msgs as s, std_msgs as st, tf2_msgs as t,
};

use crate::error::BagError;
use crate::reader::RawMessage;

macro_rules! any_message {
    ($($variant:ident($ty:ty)),* $(,)?) => {
        /// A decoded message of any type calib-msgs knows. Payload-carrying types borrow their
        /// bytes from the reader's buffer.
        #[derive(Debug, Clone, PartialEq)]
        #[allow(missing_docs)]
        pub enum AnyMessage<'a> {
            $($variant($ty),)*
        }

        impl<'a> AnyMessage<'a> {
            /// Decode `msg` by its channel's schema name. `Ok(None)` when calib-msgs has no
            /// type of that name (the caller counts it as skipped).
            pub fn decode(msg: &RawMessage<'a>) -> Result<Option<AnyMessage<'a>>, BagError> {
                let name = msg.channel.type_name.as_str();
                $(
                    if name == <$ty as RosMessage>::ROS_NAME {
                        return msg.decode::<$ty>().map(|m| Some(AnyMessage::$variant(m)));
                    }
                )*
                Ok(None)
            }

            /// ROS name of the message's type.
            pub fn type_name(&self) -> &'static str {
                match self {
                    $(AnyMessage::$variant(_) => <$ty as RosMessage>::ROS_NAME,)*
                }
            }
        }
    };
}

any_message!(
    CalibrationProgress(a::CalibrationProgress),
    CameraCalibration(a::CameraCalibration),
    ExtrinsicCalibration(a::ExtrinsicCalibration),
    ImuCalibration(a::ImuCalibration),
    Provenance(a::Provenance),
    ViewGravity(a::ViewGravity),
    Duration(b::Duration),
    Time(b::Time),
    DiagnosticArray(d::DiagnosticArray),
    DiagnosticStatus(d::DiagnosticStatus),
    KeyValue(d::KeyValue),
    Point(g::Point),
    Pose(g::Pose),
    PoseStamped(g::PoseStamped),
    PoseWithCovariance(g::PoseWithCovariance),
    PoseWithCovarianceStamped(g::PoseWithCovarianceStamped),
    Quaternion(g::Quaternion),
    Transform(g::Transform),
    TransformStamped(g::TransformStamped),
    Twist(g::Twist),
    TwistWithCovariance(g::TwistWithCovariance),
    Vector3(g::Vector3),
    Vector3Stamped(g::Vector3Stamped),
    Odometry(n::Odometry),
    Clock(r::Clock),
    CameraInfo(s::CameraInfo),
    CompressedImage(s::CompressedImage<&'a [u8]>),
    Image(s::Image<&'a [u8]>),
    Imu(s::Imu),
    MagneticField(s::MagneticField),
    NavSatFix(s::NavSatFix),
    NavSatStatus(s::NavSatStatus),
    PointCloud2(s::PointCloud2<&'a [u8]>),
    PointField(s::PointField),
    RegionOfInterest(s::RegionOfInterest),
    Header(st::Header),
    StringMsg(st::StringMsg),
    TFMessage(t::TFMessage),
);
