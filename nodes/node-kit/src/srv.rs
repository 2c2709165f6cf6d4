//! Service types node-kit serves. ros2-client's service API needs its own `Message` trait,
//! which can only be implemented for types of this crate (orphan rule), so they live here.
use calib_msgs::sensor_msgs::CameraInfo;
use serde::{Deserialize, Serialize};

/// std_srvs/srv/Trigger_Request (an empty request: rosidl adds one uint8 member).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// Placeholder rosidl generates for empty structures.
    pub structure_needs_at_least_one_member: u8,
}

/// std_srvs/srv/Trigger_Response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether a result was produced.
    pub success: bool,
    /// The solve's summary, or why there is no result.
    pub message: String,
}

impl ros2_client::Message for TriggerRequest {}
impl ros2_client::Message for TriggerResponse {}

/// sensor_msgs/srv/SetCameraInfo_Request: what a camera driver's `set_camera_info` takes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SetCameraInfoRequest {
    /// The calibration to store.
    pub camera_info: CameraInfo,
}

/// sensor_msgs/srv/SetCameraInfo_Response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SetCameraInfoResponse {
    /// Whether the driver stored it.
    pub success: bool,
    /// The driver's explanation.
    pub status_message: String,
}

impl ros2_client::Message for SetCameraInfoRequest {}
impl ros2_client::Message for SetCameraInfoResponse {}
