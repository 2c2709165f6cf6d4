//! The error type of calib-imu.

/// Errors of calib-imu. Too little or degenerate data is not an error: it is a refusal inside
/// the [`crate::Report`] / [`crate::Progress`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A configuration value is out of range.
    #[error("invalid config: {field} = {value} ({reason})")]
    InvalidConfig {
        /// the config field
        field: &'static str,
        /// the offending value
        value: f64,
        /// what is required
        reason: &'static str,
    },
}
