//! Unified camera model (Mei–Rives): `m_d = X_xy / (ξ·|X| + Z)`.
use nalgebra::{Matrix2x3, Vector2, Vector3};

use super::{CameraError, CameraModel, Pinhole, ProjectionJacobians, finish_jacobians};

/// Unified camera model with mirror parameter `xi >= 0`.
///
/// A point is imaged when `Z/|X| > −min(ξ, 1/ξ)`; lift is closed form and valid while
/// `1 + (1 − ξ²)|m_d|² >= 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ucm {
    /// Linear part.
    pub k_matrix: Pinhole,
    /// Mirror parameter ξ (0 is the pinhole).
    pub xi: f64,
}

const NAMES: &[&str] = &["fx", "fy", "cx", "cy", "xi"];

impl Ucm {
    /// Validated constructor (`xi >= 0`).
    pub fn new(k_matrix: Pinhole, xi: f64) -> Result<Self, CameraError> {
        let mut s = Self { k_matrix, xi: 0.0 };
        s.set_params(&[k_matrix.fx, k_matrix.fy, k_matrix.cx, k_matrix.cy, xi])?;
        Ok(s)
    }

    fn min_cos(&self) -> f64 {
        if self.xi <= 0.0 { 0.0 } else { -self.xi.min(1.0 / self.xi) }
    }

    /// Unit bearing of normalised distorted coordinates.
    pub fn bearing_of_normalised(&self, md: &Vector2<f64>) -> Option<Vector3<f64>> {
        let xi = self.xi;
        let r2 = md.norm_squared();
        let arg = 1.0 + (1.0 - xi * xi) * r2;
        if !(arg >= 0.0 && r2.is_finite()) {
            return None;
        }
        let f = (xi + arg.sqrt()) / (1.0 + r2);
        let b = Vector3::new(f * md.x, f * md.y, f - xi);
        (b.z > self.min_cos()).then_some(b)
    }
}

impl CameraModel for Ucm {
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        let rho = p.norm();
        if !(rho.is_finite() && rho > 0.0 && p.z / rho > self.min_cos()) {
            return None;
        }
        let den = self.xi * rho + p.z;
        (den > 0.0).then(|| self.k_matrix.to_pixel(&(Vector2::new(p.x, p.y) / den)))
    }

    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.bearing_of_normalised(&self.k_matrix.to_normalised(px))
    }

    fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
        self.project(p)?;
        let rho = p.norm();
        let den = self.xi * rho + p.z;
        let xy = Vector2::new(p.x, p.y);
        let md = xy / den;
        let dden = p * (self.xi / rho) + Vector3::z();
        let mut dmd = Matrix2x3::new(1.0 / den, 0.0, 0.0, 0.0, 1.0 / den, 0.0);
        dmd -= (xy / (den * den)) * dden.transpose();
        let dmd_dxi = -xy * (rho / (den * den));
        Some(finish_jacobians(&self.k_matrix, md, dmd, &[dmd_dxi]))
    }

    fn model_name(&self) -> &'static str {
        "ucm"
    }

    fn param_names(&self) -> &'static [&'static str] {
        NAMES
    }

    fn params(&self) -> Vec<f64> {
        let k = &self.k_matrix;
        vec![k.fx, k.fy, k.cx, k.cy, self.xi]
    }

    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
        super::check_params("ucm", NAMES, params)?;
        if params[4] < 0.0 {
            return Err(CameraError::InvalidParam { name: "xi", value: params[4], why: "must be >= 0" });
        }
        self.k_matrix = Pinhole::new(params[0], params[1], params[2], params[3])?;
        self.xi = params[4];
        Ok(())
    }

    fn pinhole(&self) -> Pinhole {
        self.k_matrix
    }
}
