//! Seeded synthetic scenes with ground truth. Every generator takes an explicit seed or RNG
//! (never the clock) so a scene is reproducible from its parameters. Scene builders live here
//! and nowhere else.
#![deny(missing_docs)]
#[cfg(feature = "bag")]
pub mod basic;
pub mod imu;
#[cfg(feature = "bag")]
pub mod imu_bag;
pub mod multilidar;
#[cfg(feature = "bag")]
pub mod multilidar_bag;
pub mod perspective;
#[cfg(feature = "bag")]
pub mod perspective_bag;
pub mod sphere;
#[cfg(feature = "bag")]
pub mod sphere_bag;
