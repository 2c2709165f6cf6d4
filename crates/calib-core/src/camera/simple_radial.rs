//! One-parameter radial (Brown) model: `m_d = m·(1 + k·|m|²)` with `m = X_xy / Z`.
use nalgebra::{Matrix2, Vector2, Vector3};

use super::{
    CameraError, CameraModel, LIFT_MAX_ITERATIONS, LIFT_TOLERANCE, Pinhole, ProjectionJacobians, bearing_of_normalised,
    finish_jacobians, perspective_division_jacobian,
};

/// Simple radial camera (GeoCalib / COLMAP "simple radial" with two focal lengths).
///
/// For `k < 0` the distortion is monotone only for `|m| < 1/sqrt(-3k)`; points beyond are
/// rejected by `project` and pixels beyond the image of that radius by `lift`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimpleRadial {
    /// Linear part.
    pub k_matrix: Pinhole,
    /// Radial coefficient on normalised coordinates.
    pub k: f64,
}

const NAMES: &[&str] = &["fx", "fy", "cx", "cy", "k"];

impl SimpleRadial {
    /// Validated constructor.
    pub fn new(k_matrix: Pinhole, k: f64) -> Result<Self, CameraError> {
        let mut s = Self { k_matrix, k: 0.0 };
        s.set_params(&[k_matrix.fx, k_matrix.fy, k_matrix.cx, k_matrix.cy, k])?;
        Ok(s)
    }

    /// Largest undistorted radius² inside the monotone domain (infinite for `k >= 0`).
    pub fn max_radius2(&self) -> f64 {
        if self.k < 0.0 { 1.0 / (-3.0 * self.k) } else { f64::INFINITY }
    }

    /// Undistorted normalised coordinates of distorted ones (Newton on the radius).
    pub fn undistort(&self, md: &Vector2<f64>) -> Option<Vector2<f64>> {
        let rd = md.norm();
        if !rd.is_finite() {
            return None;
        }
        if rd == 0.0 || self.k == 0.0 {
            return Some(*md);
        }
        let k = self.k;
        let rmax = self.max_radius2().sqrt();
        let mut r = rd.min(0.999 * rmax);
        for _ in 0..LIFT_MAX_ITERATIONS {
            let res = r + k * r * r * r - rd;
            if res.abs() < LIFT_TOLERANCE * (1.0 + rd) {
                return (r * r < self.max_radius2()).then(|| md * (r / rd));
            }
            let d = 1.0 + 3.0 * k * r * r;
            if d <= 0.0 {
                return None;
            }
            r = (r - res / d).clamp(0.0, 0.999_999 * rmax);
        }
        None
    }
}

impl CameraModel for SimpleRadial {
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if !(p.z > 0.0 && p.iter().all(|v| v.is_finite())) {
            return None;
        }
        let m = Vector2::new(p.x / p.z, p.y / p.z);
        let r2 = m.norm_squared();
        (r2 < self.max_radius2()).then(|| self.k_matrix.to_pixel(&(m * (1.0 + self.k * r2))))
    }

    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        let md = self.k_matrix.to_normalised(px);
        self.undistort(&md).map(|m| bearing_of_normalised(&m))
    }

    fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
        self.project(p)?;
        let m = Vector2::new(p.x / p.z, p.y / p.z);
        let r2 = m.norm_squared();
        let md = m * (1.0 + self.k * r2);
        let d = Matrix2::identity() * (1.0 + self.k * r2) + m * m.transpose() * (2.0 * self.k);
        Some(finish_jacobians(&self.k_matrix, md, d * perspective_division_jacobian(p), &[m * r2]))
    }

    fn model_name(&self) -> &'static str {
        "simple_radial"
    }

    fn param_names(&self) -> &'static [&'static str] {
        NAMES
    }

    fn params(&self) -> Vec<f64> {
        let k = &self.k_matrix;
        vec![k.fx, k.fy, k.cx, k.cy, self.k]
    }

    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
        super::check_params("simple_radial", NAMES, params)?;
        self.k_matrix = Pinhole::new(params[0], params[1], params[2], params[3])?;
        self.k = params[4];
        Ok(())
    }

    fn pinhole(&self) -> Pinhole {
        self.k_matrix
    }
}
