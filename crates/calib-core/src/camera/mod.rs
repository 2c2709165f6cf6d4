//! Camera models shared by every calibrator (pinhole, simple radial, division, UCM and the
//! CameraInfo models plumb_bob, rational_polynomial, equidistant).
//!
//! Pixel coordinates: (u, v) with the origin at the centre of the top-left pixel, u to the
//! right, v down. Points are in the camera optical frame (x right, y down, z forward).
//!
//! Every model maps a point `X` to normalised distorted coordinates `m_d` and then to the pixel
//! `(fx·m_d.x + cx, fy·m_d.y + cy)`. The parameter vector of every model starts with
//! `[fx, fy, cx, cy]` (pixels) followed by its distortion coefficients in the order of
//! [`CameraModel::param_names`] (for the CameraInfo models that is the order of ROS `d`).
//! Distortion coefficients act on normalised coordinates (OpenCV / ROS convention).
use nalgebra::{Matrix2, Matrix2x3, Matrix2xX, Vector2, Vector3};

mod division;
mod equidistant;
mod fields;
mod info;
mod opencv;
mod pinhole;
mod simple_radial;
#[cfg(test)]
mod tests;
mod ucm;

pub use division::Division;
pub use equidistant::Equidistant;
pub use fields::{FieldSample, PerspectiveFields, field_at, roll_pitch_from_up, up_from_roll_pitch};
pub use info::{Camera, CameraInfoParts};
pub use opencv::{PlumbBob, RationalPolynomial};
pub use pinhole::Pinhole;
pub use simple_radial::SimpleRadial;
pub use ucm::Ucm;

/// Largest number of Newton iterations of an iterative lift.
pub const LIFT_MAX_ITERATIONS: usize = 50;
/// Convergence threshold of iterative lifts, on the normalised-coordinate residual.
pub const LIFT_TOLERANCE: f64 = 1e-12;

/// Errors of the camera module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// Wrong parameter vector length.
    #[error("camera model {model} takes {expected} parameters, got {got}")]
    ParamCount {
        /// Model name.
        model: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A parameter is not finite or out of the model's range.
    #[error("camera parameter {name} = {value} is invalid: {why}")]
    InvalidParam {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Why it is rejected.
        why: &'static str,
    },
    /// Unknown CameraInfo `distortion_model` string.
    #[error(
        "unknown distortion model {0:?} (known: plumb_bob, rational_polynomial, equidistant, pinhole, simple_radial, division, ucm)"
    )]
    UnknownModel(String),
    /// Wrong number of distortion coefficients for a CameraInfo model.
    #[error("distortion model {model} needs {expected} coefficients in d, got {got}")]
    DistortionCount {
        /// Model name.
        model: &'static str,
        /// Accepted length(s), as text.
        expected: &'static str,
        /// Given length.
        got: usize,
    },
    /// K is not an upper-triangular zero-skew camera matrix.
    #[error("K is not a zero-skew camera matrix: {why} (K = {k:?})")]
    BadK {
        /// Why.
        why: &'static str,
        /// The matrix, row major.
        k: [f64; 9],
    },
    /// Zero image size.
    #[error("image size {width}x{height} is invalid")]
    BadImageSize {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
}

/// Pixel of a point together with the Jacobians of the pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectionJacobians {
    /// The pixel.
    pub pixel: Vector2<f64>,
    /// d pixel / d point (2x3).
    pub d_point: Matrix2x3<f64>,
    /// d pixel / d parameters (2 x `num_params`), columns in the order of `params()`.
    pub d_params: Matrix2xX<f64>,
}

/// What every camera model offers. Implementations live in the submodules of this module.
pub trait CameraModel {
    /// Pixel of a point in the optical frame; `None` when the point cannot be imaged
    /// (behind the camera, outside the model's valid domain).
    fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>>;
    /// Unit bearing (optical frame) of a pixel; `None` outside the model's valid domain
    /// (or, for iterative inverses, when the iteration did not converge).
    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>>;
    /// Pixel and its analytic Jacobians w.r.t. the point and the parameters; `None` where
    /// [`CameraModel::project`] is `None`.
    fn project_with_jacobians(&self, p_cam: &Vector3<f64>) -> Option<ProjectionJacobians>;
    /// Name of the model (the CameraInfo `distortion_model` string where one exists).
    fn model_name(&self) -> &'static str;
    /// Names of the parameters, in the order of [`CameraModel::params`].
    fn param_names(&self) -> &'static [&'static str];
    /// Number of parameters.
    fn num_params(&self) -> usize {
        self.param_names().len()
    }
    /// The parameter vector `[fx, fy, cx, cy, distortion...]`.
    fn params(&self) -> Vec<f64>;
    /// Set the parameter vector (same layout as [`CameraModel::params`]); validated.
    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError>;
    /// The linear part (fx, fy, cx, cy).
    fn pinhole(&self) -> Pinhole;
}

/// Checks length and finiteness of a parameter slice.
pub(crate) fn check_params(
    model: &'static str,
    names: &'static [&'static str],
    params: &[f64],
) -> Result<(), CameraError> {
    if params.len() != names.len() {
        return Err(CameraError::ParamCount { model, expected: names.len(), got: params.len() });
    }
    for (name, &value) in names.iter().zip(params) {
        if !value.is_finite() {
            return Err(CameraError::InvalidParam { name, value, why: "not finite" });
        }
    }
    Pinhole::new(params[0], params[1], params[2], params[3]).map(|_| ())
}

/// Assembles pixel Jacobians from normalised-plane ones: `dmd_dx` is d m_d / d point and
/// `dmd_ddist` d m_d / d distortion coefficients (2 x n).
pub(crate) fn finish_jacobians(
    k: &Pinhole,
    md: Vector2<f64>,
    dmd_dx: Matrix2x3<f64>,
    dmd_ddist: &[Vector2<f64>],
) -> ProjectionJacobians {
    let f = Matrix2::new(k.fx, 0.0, 0.0, k.fy);
    let mut d_params = Matrix2xX::zeros(4 + dmd_ddist.len());
    d_params[(0, 0)] = md.x;
    d_params[(1, 1)] = md.y;
    d_params[(0, 2)] = 1.0;
    d_params[(1, 3)] = 1.0;
    for (j, col) in dmd_ddist.iter().enumerate() {
        d_params.set_column(4 + j, &(f * col));
    }
    ProjectionJacobians { pixel: k.to_pixel(&md), d_point: f * dmd_dx, d_params }
}

/// d (X_xy / Z) / d X for Z != 0.
pub(crate) fn perspective_division_jacobian(p: &Vector3<f64>) -> Matrix2x3<f64> {
    let iz = 1.0 / p.z;
    Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz)
}

/// Unit vector of (m, 1).
pub(crate) fn bearing_of_normalised(m: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(m.x, m.y, 1.0).normalize()
}
