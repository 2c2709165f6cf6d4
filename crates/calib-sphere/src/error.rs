//! The error type of calib-sphere: unusable input or configuration. Rejected scenes and poor
//! geometry are data (see [`crate::RejectReason`] and the report), not errors.

/// Errors of calib-sphere.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SphereError {
    /// Image buffer size does not match width x height x channels.
    #[error("image {width}x{height} needs {expected} bytes, got {got}")]
    ImageSize {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// Expected byte count.
        expected: usize,
        /// Given byte count.
        got: usize,
    },
    /// A configuration value is out of range.
    #[error("config {field} = {value} is invalid: {why}")]
    InvalidConfig {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
        /// Why.
        why: &'static str,
    },
    /// Too few usable scenes for the extrinsic solve.
    #[error("extrinsic solve needs >= {min} usable scenes, got {got}")]
    NotEnoughScenes {
        /// Minimum.
        min: usize,
        /// Available.
        got: usize,
    },
    /// The sphere centres lie on (nearly) a line: rotation about it is unobservable.
    #[error(
        "scene centres are collinear (second/first spread ratio {ratio:.4} < {min_ratio}): move the ball sideways and up/down, not only along one line"
    )]
    CollinearScenes {
        /// Ratio of the second to the first principal spread.
        ratio: f64,
        /// Threshold.
        min_ratio: f64,
    },
    /// The ball never moved between scenes.
    #[error(
        "the ball never moves: RMS spread of the LiDAR centres {spread_m:.3} m < {min_m} m; place it at different positions"
    )]
    BallNeverMoves {
        /// RMS distance of the centres to their mean, m.
        spread_m: f64,
        /// Threshold, m.
        min_m: f64,
    },
    /// The least-squares solver rejected its input.
    #[error("least-squares solver: {0}")]
    Solver(#[from] calib_core::Error),
}
