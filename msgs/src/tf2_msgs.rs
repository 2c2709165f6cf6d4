//! tf2_msgs: TFMessage.
use crate::geometry_msgs::TransformStamped;
use serde::{Deserialize, Serialize};

/// tf2_msgs/msg/TFMessage, carried on `/tf` and `/tf_static`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}
crate::ros_message!(
    TFMessage,
    "tf2_msgs/msg/TFMessage",
    "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
);
