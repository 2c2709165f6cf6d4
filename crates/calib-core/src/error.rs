//! The error type of calib-core.

/// Errors of calib-core's solvers (unusable input; convergence problems are reported as data).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The Jacobian returned by a problem has the wrong shape.
    #[error("Jacobian is {rows}x{cols}, expected {expected_rows}x{expected_cols}")]
    JacobianShape {
        /// rows returned
        rows: usize,
        /// columns returned
        cols: usize,
        /// number of residuals
        expected_rows: usize,
        /// number of tangent parameters
        expected_cols: usize,
    },
    /// The cost or gradient is NaN/inf at an accepted point.
    #[error("non-finite cost or gradient at iteration {iteration}")]
    NonFiniteCost {
        /// iteration (0 = initial point)
        iteration: usize,
    },
}
