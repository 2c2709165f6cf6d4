//! Pinhole model without distortion.
use nalgebra::{Vector2, Vector3};

use super::{
    CameraError, CameraModel, ProjectionJacobians, bearing_of_normalised, finish_jacobians,
    perspective_division_jacobian,
};

/// Pinhole camera: `pixel = (fx·x/z + cx, fy·y/z + cy)`; points need `z > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
}

const NAMES: &[&str] = &["fx", "fy", "cx", "cy"];

impl Pinhole {
    /// Validated constructor: focal lengths finite and positive, centre finite.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self, CameraError> {
        for (name, value) in [("fx", fx), ("fy", fy)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::InvalidParam { name, value, why: "focal length must be finite and > 0" });
            }
        }
        for (name, value) in [("cx", cx), ("cy", cy)] {
            if !value.is_finite() {
                return Err(CameraError::InvalidParam { name, value, why: "not finite" });
            }
        }
        Ok(Self { fx, fy, cx, cy })
    }

    /// Pixel of normalised coordinates.
    pub fn to_pixel(&self, m: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * m.x + self.cx, self.fy * m.y + self.cy)
    }

    /// Normalised coordinates of a pixel.
    pub fn to_normalised(&self, px: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy)
    }

    /// `[fx, fy, cx, cy]`.
    pub fn params_vec(&self) -> Vec<f64> {
        vec![self.fx, self.fy, self.cx, self.cy]
    }

    /// Row-major 3x3 camera matrix (ROS `K`).
    pub fn k_matrix(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }
}

impl CameraModel for Pinhole {
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p.z > 0.0 && p.iter().all(|v| v.is_finite())).then(|| self.to_pixel(&Vector2::new(p.x / p.z, p.y / p.z)))
    }

    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        let m = self.to_normalised(px);
        m.iter().all(|v| v.is_finite()).then(|| bearing_of_normalised(&m))
    }

    fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
        self.project(p)?;
        let m = Vector2::new(p.x / p.z, p.y / p.z);
        Some(finish_jacobians(self, m, perspective_division_jacobian(p), &[]))
    }

    fn model_name(&self) -> &'static str {
        "pinhole"
    }

    fn param_names(&self) -> &'static [&'static str] {
        NAMES
    }

    fn params(&self) -> Vec<f64> {
        vec![self.fx, self.fy, self.cx, self.cy]
    }

    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
        super::check_params("pinhole", NAMES, params)?;
        *self = Self::new(params[0], params[1], params[2], params[3])?;
        Ok(())
    }

    fn pinhole(&self) -> Pinhole {
        *self
    }
}
