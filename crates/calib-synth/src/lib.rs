//! Seeded synthetic scenes with ground truth. Every generator takes an explicit seed or RNG
//! (never the clock) so a scene is reproducible from its parameters. Scene builders live here
//! and nowhere else.
#![deny(missing_docs)]
#[cfg(feature = "bag")]
pub mod basic;
pub mod imu;
pub mod multilidar;
pub mod perspective;
pub mod sphere;
