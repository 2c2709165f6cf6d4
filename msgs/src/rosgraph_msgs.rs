//! rosgraph_msgs: Clock.
use crate::builtin_interfaces::Time;
use serde::{Deserialize, Serialize};

/// rosgraph_msgs/msg/Clock, carried on `/clock` for simulated time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// Current simulated time.
    pub clock: Time,
}
crate::ros_message!(
    Clock,
    "rosgraph_msgs/msg/Clock",
    "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564"
);
