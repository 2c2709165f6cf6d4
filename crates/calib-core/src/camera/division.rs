//! One-parameter division model (Fitzgibbon): the ray of `m_d` is `(m_d, 1 + λ·|m_d|²)`.
use nalgebra::{Matrix2x3, Vector2, Vector3};

use super::{CameraError, CameraModel, Pinhole, ProjectionJacobians, finish_jacobians};

/// Division camera. Lift is closed form; projection is
/// `m_d = 2·X_xy / (Z + sqrt(Z² − 4λ|X_xy|²))`.
///
/// Valid pixels satisfy `1 − λ|m_d|² > 0` (the branch on which lift and projection are
/// inverse); for `λ < 0` that is every pixel, and rays with `Z <= 0` can be imaged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Division {
    /// Linear part.
    pub k_matrix: Pinhole,
    /// Division coefficient λ on normalised coordinates.
    pub lambda: f64,
}

const NAMES: &[&str] = &["fx", "fy", "cx", "cy", "lambda"];

impl Division {
    /// Validated constructor.
    pub fn new(k_matrix: Pinhole, lambda: f64) -> Result<Self, CameraError> {
        let mut s = Self { k_matrix, lambda: 0.0 };
        s.set_params(&[k_matrix.fx, k_matrix.fy, k_matrix.cx, k_matrix.cy, lambda])?;
        Ok(s)
    }

    /// The (non-unit) ray `(m_d, 1 + λ|m_d|²)` of normalised distorted coordinates.
    pub fn ray_of_normalised(&self, md: &Vector2<f64>) -> Option<Vector3<f64>> {
        let r2 = md.norm_squared();
        (r2.is_finite() && 1.0 - self.lambda * r2 > 0.0).then(|| Vector3::new(md.x, md.y, 1.0 + self.lambda * r2))
    }

    fn denominator(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        let r2 = p.x * p.x + p.y * p.y;
        let disc = p.z * p.z - 4.0 * self.lambda * r2;
        if !(disc >= 0.0 && p.iter().all(|v| v.is_finite())) {
            return None;
        }
        let s = disc.sqrt();
        let den = p.z + s;
        // den > 0 selects the branch with 1 − λ|m_d|² > 0; den = 0 only at the origin ray.
        (den > 1e-300 * (1.0 + p.z.abs())).then_some((den, s))
    }
}

impl CameraModel for Division {
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        let (den, _) = self.denominator(p)?;
        let md = Vector2::new(p.x, p.y) * (2.0 / den);
        (1.0 - self.lambda * md.norm_squared() > 0.0).then(|| self.k_matrix.to_pixel(&md))
    }

    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        let md = self.k_matrix.to_normalised(px);
        self.ray_of_normalised(&md).map(|x| x.normalize())
    }

    fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
        self.project(p)?;
        let (den, s) = self.denominator(p)?;
        let l = self.lambda;
        let xy = Vector2::new(p.x, p.y);
        let md = xy * (2.0 / den);
        if s <= 0.0 {
            return None;
        }
        // d den / dX = (−4λ x / s, −4λ y / s, 1 + Z / s); d den / dλ = −2 R² / s.
        let dden = Vector3::new(-4.0 * l * p.x / s, -4.0 * l * p.y / s, 1.0 + p.z / s);
        let a = 2.0 / den;
        let mut dmd = Matrix2x3::new(a, 0.0, 0.0, 0.0, a, 0.0);
        dmd -= (xy * (2.0 / (den * den))) * dden.transpose();
        let dden_dl = -2.0 * xy.norm_squared() / s;
        let dmd_dl = -xy * (2.0 / (den * den)) * dden_dl;
        Some(finish_jacobians(&self.k_matrix, md, dmd, &[dmd_dl]))
    }

    fn model_name(&self) -> &'static str {
        "division"
    }

    fn param_names(&self) -> &'static [&'static str] {
        NAMES
    }

    fn params(&self) -> Vec<f64> {
        let k = &self.k_matrix;
        vec![k.fx, k.fy, k.cx, k.cy, self.lambda]
    }

    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
        super::check_params("division", NAMES, params)?;
        self.k_matrix = Pinhole::new(params[0], params[1], params[2], params[3])?;
        self.lambda = params[4];
        Ok(())
    }

    fn pinhole(&self) -> Pinhole {
        self.k_matrix
    }
}
