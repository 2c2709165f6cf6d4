//! The error type of this crate.

/// Errors of the multi-LiDAR calibrator. Bad configuration and unusable input only; poor
/// observability or non-convergence is reported as data in [`crate::Report`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum Error {
    /// A configuration value is out of its valid range.
    #[error("config `{key}` = {value} is out of range ({expected})")]
    BadConfig {
        /// Name of the offending field.
        key: &'static str,
        /// The value given.
        value: f64,
        /// The valid range in words.
        expected: &'static str,
    },
    /// The rig needs at least two sensors.
    #[error("need >= 2 sensors, config has {got}")]
    TooFewSensors {
        /// Number of sensors configured.
        got: usize,
    },
    /// Not enough motion measurements to estimate vehicle poses.
    #[error("vehicle-pose filter needs >= {min} motion measurements, got {got}")]
    TooFewMotionMeasurements {
        /// Minimum needed.
        min: usize,
        /// Number available.
        got: usize,
    },
    /// No sensor has enough usable target sweeps.
    #[error("need target sweeps from >= 2 sensors; sensors with >= {min} usable sweeps: {got}")]
    TooFewTargetSweeps {
        /// Minimum sweeps per sensor.
        min: usize,
        /// Sensors that have that many.
        got: usize,
    },
    /// A registration needs points.
    #[error("registration needs >= {min} points in view {view}, got {got}")]
    TooFewPoints {
        /// Index of the view.
        view: usize,
        /// Minimum.
        min: usize,
        /// Got.
        got: usize,
    },
    /// The filter covariance stopped being positive definite.
    #[error("filter covariance not positive definite at t = {time_s} s")]
    NotPositiveDefinite {
        /// Time of the failing step.
        time_s: f64,
    },
    /// Mismatched input lengths.
    #[error("input length mismatch: {what} has {got}, expected {expected}")]
    LengthMismatch {
        /// What was mismatched.
        what: &'static str,
        /// Got.
        got: usize,
        /// Expected.
        expected: usize,
    },
}
