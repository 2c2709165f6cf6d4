//! ROS 2 (Jazzy) wire types for arbicalib.
//!
//! Hand-written serde structs whose field order is the IDL's field order (all CDR needs), with
//! `serde_bytes` on every `uint8[]` and fixed-size arrays (`float64[9]`) as Rust arrays, so the
//! CDR layout is exactly the ROS one. For every type, [`RosMessage`] gives its ROS name and RIHS01
//! type hash, and [`registry`] its `.msg` text; [`schema_text`] builds the rosbag2 / MCAP
//! `ros2msg` schema (the definition followed by each dependency under a line of 80 `=`).
//!
//! Types carrying a large `uint8[]` payload ([`sensor_msgs::Image`],
//! [`sensor_msgs::CompressedImage`], [`sensor_msgs::PointCloud2`]) are generic over the byte
//! container: the default `Vec<u8>` owns its data (what DDS and most code use), while `&[u8]`
//! borrows from a decoded buffer without copying the payload.
#![deny(missing_docs)]

pub mod arbicalib_msgs;
pub mod builtin_interfaces;
pub mod diagnostic_msgs;
pub mod geometry_msgs;
pub mod nav_msgs;
pub mod registry;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tf2_msgs;

mod fixed_array;

pub use registry::{TypeInfo, dds_type_name, schema_text, type_info};

/// A ROS 2 message type of this crate.
pub trait RosMessage {
    /// Fully qualified ROS name, e.g. `sensor_msgs/msg/Imu`.
    const ROS_NAME: &'static str;
    /// RIHS01 type hash as Jazzy computes it (`RIHS01_<64 hex>`), stored by rosbag2 in the
    /// channel metadata `topic_type_hash`.
    const TYPE_HASH: &'static str;
}

macro_rules! ros_message {
    ($ty:ident $(<$g:ident>)?, $name:literal, $hash:literal) => {
        impl$(<$g>)? $crate::RosMessage for $ty$(<$g>)? {
            const ROS_NAME: &'static str = $name;
            const TYPE_HASH: &'static str = $hash;
        }
    };
}
pub(crate) use ros_message;
