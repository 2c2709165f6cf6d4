//! Conversions between ROS 2 messages (calib-msgs) and the plain values estimators take.
//!
//! - [`cloud`]: `sensor_msgs/PointCloud2` of any field layout, datatype and byte order to
//!   `xyz` (+ intensity, ring, per-point time when present).
//! - [`image`]: `sensor_msgs/Image` (mono8, mono16, rgb8, bgr8, rgba8, bgra8, 8UC1) and
//!   `CompressedImage` (PNG, JPEG) to gray8 / rgb8 pixel buffers.
//! - [`imu`]: `Imu` / `MagneticField` to nalgebra vectors, refusing NaN, infinities and
//!   impossible all-zero readings; covariance conventions of REP-145.
//! - [`tf`]: `geometry_msgs/Transform` <-> `nalgebra::Isometry3<f64>` (`parent_from_child`).
//!
//! Every malformed input is an [`Error`] naming the numbers involved, never a panic, so a node
//! can count, report and drop it. No async, no DDS: this crate is pure.
#![deny(missing_docs)]

pub mod cloud;
mod error;
pub mod image;
pub mod imu;
pub mod tf;

pub use error::Error;

/// Seconds of a ROS stamp as `f64`.
pub fn stamp_seconds(t: &calib_msgs::builtin_interfaces::Time) -> f64 {
    t.as_secs_f64()
}
