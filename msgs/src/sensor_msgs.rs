//! sensor_msgs: images, camera info, point clouds, IMU, magnetometer, GNSS, and the
//! SetCameraInfo service.
use crate::geometry_msgs::{Quaternion, Vector3};
use crate::std_msgs::Header;
use serde::{Deserialize, Serialize};

/// sensor_msgs/msg/Image. `B` is the pixel buffer: `Vec<u8>` (owned) or `&[u8]` (borrowed).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(bound(serialize = "B: serde_bytes::Serialize", deserialize = "B: serde_bytes::Deserialize<'de>"))]
pub struct Image<B = Vec<u8>> {
    /// Stamp and optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding, e.g. `rgb8`, `mono8`, `32FC1`.
    pub encoding: String,
    /// 1 when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step * height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: B,
}
crate::ros_message!(
    Image<B>,
    "sensor_msgs/msg/Image",
    "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
);

/// sensor_msgs/msg/CompressedImage (`format` e.g. `png`, `jpeg`, `rgb8; jpeg compressed bgr8`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(bound(serialize = "B: serde_bytes::Serialize", deserialize = "B: serde_bytes::Deserialize<'de>"))]
pub struct CompressedImage<B = Vec<u8>> {
    /// Stamp and optical frame.
    pub header: Header,
    /// Compression format.
    pub format: String,
    /// Compressed bytes.
    #[serde(with = "serde_bytes")]
    pub data: B,
}
crate::ros_message!(
    CompressedImage<B>,
    "sensor_msgs/msg/CompressedImage",
    "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"
);

/// sensor_msgs/msg/RegionOfInterest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost pixel.
    pub x_offset: u32,
    /// Topmost pixel.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether rectification should be computed for the ROI.
    pub do_rectify: bool,
}
crate::ros_message!(
    RegionOfInterest,
    "sensor_msgs/msg/RegionOfInterest",
    "RIHS01_ad16bcba5f9131dcdba6fbded19f726f5440e3c513b4fb586dd3027eeed8abb1"
);

/// sensor_msgs/msg/CameraInfo. K all zero means uncalibrated.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and optical frame.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// `plumb_bob` (5 coefficients), `rational_polynomial` (8) or `equidistant` (4).
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3x4.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}
crate::ros_message!(
    CameraInfo,
    "sensor_msgs/msg/CameraInfo",
    "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275"
);

/// sensor_msgs/msg/PointField.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointField {
    /// Field name, e.g. `x`, `intensity`, `ring`.
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// One of the datatype constants.
    pub datatype: u8,
    /// Number of elements.
    pub count: u32,
}
impl PointField {
    /// int8.
    pub const INT8: u8 = 1;
    /// uint8.
    pub const UINT8: u8 = 2;
    /// int16.
    pub const INT16: u8 = 3;
    /// uint16.
    pub const UINT16: u8 = 4;
    /// int32.
    pub const INT32: u8 = 5;
    /// uint32.
    pub const UINT32: u8 = 6;
    /// float32.
    pub const FLOAT32: u8 = 7;
    /// float64.
    pub const FLOAT64: u8 = 8;
    /// Size in bytes of one element of `datatype`, `None` for an unknown datatype.
    pub fn datatype_size(datatype: u8) -> Option<usize> {
        match datatype {
            Self::INT8 | Self::UINT8 => Some(1),
            Self::INT16 | Self::UINT16 => Some(2),
            Self::INT32 | Self::UINT32 | Self::FLOAT32 => Some(4),
            Self::FLOAT64 => Some(8),
            _ => None,
        }
    }
}
crate::ros_message!(
    PointField,
    "sensor_msgs/msg/PointField",
    "RIHS01_5c6a4750728c2bcfbbf7037225b20b02d4429634732146b742dee1726637ef01"
);

/// sensor_msgs/msg/PointCloud2. `B` is the point buffer: `Vec<u8>` or `&[u8]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(bound(serialize = "B: serde_bytes::Serialize", deserialize = "B: serde_bytes::Deserialize<'de>"))]
pub struct PointCloud2<B = Vec<u8>> {
    /// Stamp and sensor frame.
    pub header: Header,
    /// Rows (1 for unordered clouds).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// Layout of a point.
    pub fields: Vec<PointField>,
    /// Byte order of the point data.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// `row_step * height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: B,
    /// True when there are no invalid points.
    pub is_dense: bool,
}
crate::ros_message!(
    PointCloud2<B>,
    "sensor_msgs/msg/PointCloud2",
    "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5"
);

/// sensor_msgs/msg/Imu. Covariance all zero = unknown; -1 in element 0 = no estimate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Stamp and IMU frame.
    pub header: Header,
    /// Orientation.
    pub orientation: Quaternion,
    /// Row-major covariance of the orientation, rad^2.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity, rad/s.
    pub angular_velocity: Vector3,
    /// Row-major covariance, rad^2/s^2.
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force, m/s^2 (+9.81 along up when at rest).
    pub linear_acceleration: Vector3,
    /// Row-major covariance, m^2/s^4.
    pub linear_acceleration_covariance: [f64; 9],
}
crate::ros_message!(
    Imu,
    "sensor_msgs/msg/Imu",
    "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b"
);

/// sensor_msgs/msg/MagneticField (tesla).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MagneticField {
    /// Stamp and frame.
    pub header: Header,
    /// Field, tesla.
    pub magnetic_field: Vector3,
    /// Row-major covariance, tesla^2.
    pub magnetic_field_covariance: [f64; 9],
}
crate::ros_message!(
    MagneticField,
    "sensor_msgs/msg/MagneticField",
    "RIHS01_e80f32f56a20486c9923008fc1a1db07bbb273cbbf6a5b3bfa00835ee00e4dff"
);

/// sensor_msgs/msg/NavSatStatus.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct NavSatStatus {
    /// Fix status (STATUS_* constants).
    pub status: i8,
    /// Which systems were used (SERVICE_* bits).
    pub service: u16,
}
impl NavSatStatus {
    /// Unknown.
    pub const STATUS_UNKNOWN: i8 = -2;
    /// No fix.
    pub const STATUS_NO_FIX: i8 = -1;
    /// Unaugmented fix.
    pub const STATUS_FIX: i8 = 0;
    /// Satellite-based augmentation.
    pub const STATUS_SBAS_FIX: i8 = 1;
    /// Ground-based augmentation.
    pub const STATUS_GBAS_FIX: i8 = 2;
    /// Unknown service.
    pub const SERVICE_UNKNOWN: u16 = 0;
    /// GPS.
    pub const SERVICE_GPS: u16 = 1;
    /// GLONASS.
    pub const SERVICE_GLONASS: u16 = 2;
    /// COMPASS / BeiDou.
    pub const SERVICE_COMPASS: u16 = 4;
    /// Galileo.
    pub const SERVICE_GALILEO: u16 = 8;
}
crate::ros_message!(
    NavSatStatus,
    "sensor_msgs/msg/NavSatStatus",
    "RIHS01_d1ed3befa628e09571bd273b888ba1c1fd187c9a5e0006b385d7e5e9095a3204"
);

/// sensor_msgs/msg/NavSatFix.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NavSatFix {
    /// Stamp and antenna frame.
    pub header: Header,
    /// Fix status.
    pub status: NavSatStatus,
    /// Latitude, degrees (WGS84).
    pub latitude: f64,
    /// Longitude, degrees.
    pub longitude: f64,
    /// Altitude above the WGS84 ellipsoid, m.
    pub altitude: f64,
    /// Row-major ENU covariance, m^2.
    pub position_covariance: [f64; 9],
    /// COVARIANCE_TYPE_* constant.
    pub position_covariance_type: u8,
}
impl NavSatFix {
    /// Unknown covariance.
    pub const COVARIANCE_TYPE_UNKNOWN: u8 = 0;
    /// Approximated covariance.
    pub const COVARIANCE_TYPE_APPROXIMATED: u8 = 1;
    /// Diagonal known.
    pub const COVARIANCE_TYPE_DIAGONAL_KNOWN: u8 = 2;
    /// Full covariance known.
    pub const COVARIANCE_TYPE_KNOWN: u8 = 3;
}
crate::ros_message!(
    NavSatFix,
    "sensor_msgs/msg/NavSatFix",
    "RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404"
);

/// sensor_msgs/srv/SetCameraInfo: request and response.
pub mod srv {
    use super::CameraInfo;
    use serde::{Deserialize, Serialize};

    /// sensor_msgs/srv/SetCameraInfo_Request.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct SetCameraInfoRequest {
        /// The calibration to store in the driver.
        pub camera_info: CameraInfo,
    }
    crate::ros_message!(
        SetCameraInfoRequest,
        "sensor_msgs/srv/SetCameraInfo_Request",
        "RIHS01_27dc5497730fdb6930e66cb879c210e31a83022acc5bbc999f24f55286029f87"
    );

    /// sensor_msgs/srv/SetCameraInfo_Response.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct SetCameraInfoResponse {
        /// True when the driver stored the calibration.
        pub success: bool,
        /// Driver's message.
        pub status_message: String,
    }
    crate::ros_message!(
        SetCameraInfoResponse,
        "sensor_msgs/srv/SetCameraInfo_Response",
        "RIHS01_4db6d7df20cdcdc05430945e76fa58e1eab1285c15f31d26fad76e2c1b10299c"
    );
}
