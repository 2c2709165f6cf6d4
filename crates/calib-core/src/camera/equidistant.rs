//! ROS / OpenCV `equidistant` fisheye (Kannala–Brandt with four coefficients):
//! `θ = atan2(|X_xy|, Z)`, `θ_d = θ(1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`,
//! `m_d = θ_d · X_xy / |X_xy|`.
use std::f64::consts::PI;

use nalgebra::{Matrix2x3, Vector2, Vector3};

use super::{
    CameraError, CameraModel, LIFT_MAX_ITERATIONS, LIFT_TOLERANCE, Pinhole, ProjectionJacobians, finish_jacobians,
};

/// Equidistant fisheye. Points are imaged while `dθ_d/dθ > 0` and `θ < π`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equidistant {
    /// Linear part.
    pub k_matrix: Pinhole,
    d: [f64; 4],
    theta_max: f64,
}

const NAMES: &[&str] = &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"];

/// Radii below this (relative to |X|) use the on-axis limit of the formulas.
const ON_AXIS: f64 = 1e-10;

impl Equidistant {
    /// Validated constructor.
    pub fn new(k_matrix: Pinhole, d: [f64; 4]) -> Result<Self, CameraError> {
        let mut s = Self { k_matrix, d: [0.0; 4], theta_max: PI };
        let mut p = k_matrix.params_vec();
        p.extend_from_slice(&d);
        s.set_params(&p)?;
        Ok(s)
    }

    /// `[k1, k2, k3, k4]` (ROS `d` order).
    pub fn d(&self) -> &[f64; 4] {
        &self.d
    }

    /// Largest incidence angle (rad) that is imaged: the first fold of `θ_d(θ)` or π.
    pub fn max_incidence(&self) -> f64 {
        self.theta_max
    }

    fn find_theta_max(&self) -> f64 {
        const STEP: f64 = 1e-3;
        let mut t = 0.0;
        while t < PI {
            let next = (t + STEP).min(PI);
            if self.theta_d(next).1 <= 0.0 {
                let (mut lo, mut hi) = (t, next);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if self.theta_d(mid).1 > 0.0 { lo = mid } else { hi = mid }
                }
                return lo;
            }
            t = next;
        }
        PI
    }

    /// `(θ_d, dθ_d/dθ)`.
    fn theta_d(&self, t: f64) -> (f64, f64) {
        let [k1, k2, k3, k4] = self.d;
        let t2 = t * t;
        let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
        let dpoly = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        (t * poly, dpoly)
    }
}

impl CameraModel for Equidistant {
    fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        let r = p.x.hypot(p.y);
        let n = p.norm();
        if !(n.is_finite() && n > 0.0) {
            return None;
        }
        let theta = r.atan2(p.z);
        let (td, dtd) = self.theta_d(theta);
        if !(dtd > 0.0 && theta < self.theta_max) {
            return None;
        }
        let md = if r < ON_AXIS * n { Vector2::new(p.x, p.y) / p.z } else { Vector2::new(p.x, p.y) * (td / r) };
        Some(self.k_matrix.to_pixel(&md))
    }

    fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        let md = self.k_matrix.to_normalised(px);
        let rd = md.norm();
        if !rd.is_finite() {
            return None;
        }
        if rd < ON_AXIS {
            return Some(Vector3::new(md.x, md.y, 1.0).normalize());
        }
        let mut t = rd.min(3.0);
        for _ in 0..LIFT_MAX_ITERATIONS {
            let (td, dtd) = self.theta_d(t);
            let res = td - rd;
            if res.abs() < LIFT_TOLERANCE * (1.0 + rd) {
                return (dtd > 0.0 && (0.0..self.theta_max).contains(&t)).then(|| {
                    let s = t.sin() / rd;
                    Vector3::new(md.x * s, md.y * s, t.cos())
                });
            }
            if dtd <= 0.0 {
                return None;
            }
            t -= res / dtd;
        }
        None
    }

    fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
        let pixel = self.project(p)?;
        let r = p.x.hypot(p.y);
        let n2 = p.norm_squared();
        let theta = r.atan2(p.z);
        let (td, dtd) = self.theta_d(theta);
        let xy = Vector2::new(p.x, p.y);
        let t2 = theta * theta;
        let t3 = t2 * theta;
        let dk = [t3, t3 * t2, t3 * t2 * t2, t3 * t2 * t2 * t2];
        let (md, dmd, scale_k) = if r < ON_AXIS * n2.sqrt() {
            // On axis θ_d/r → 1/Z and the coefficient derivatives vanish to first order.
            let iz = 1.0 / p.z;
            (xy * iz, Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz), Vector2::zeros())
        } else {
            let a = td / r;
            // dθ/dX = (Z x / (r n²), Z y / (r n²), −r / n²)
            let dtheta = Vector3::new(p.z * p.x / (r * n2), p.z * p.y / (r * n2), -r / n2);
            let dr = Vector3::new(p.x / r, p.y / r, 0.0);
            let da = dtheta * (dtd / r) - dr * (td / (r * r));
            let mut j = Matrix2x3::new(a, 0.0, 0.0, 0.0, a, 0.0);
            j += xy * da.transpose();
            (xy * a, j, xy / r)
        };
        let cols: Vec<Vector2<f64>> = dk.iter().map(|&d| scale_k * d).collect();
        let mut out = finish_jacobians(&self.k_matrix, md, dmd, &cols);
        out.pixel = pixel;
        Some(out)
    }

    fn model_name(&self) -> &'static str {
        "equidistant"
    }

    fn param_names(&self) -> &'static [&'static str] {
        NAMES
    }

    fn params(&self) -> Vec<f64> {
        let mut p = self.k_matrix.params_vec();
        p.extend_from_slice(&self.d);
        p
    }

    fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
        super::check_params("equidistant", NAMES, params)?;
        self.k_matrix = Pinhole::new(params[0], params[1], params[2], params[3])?;
        self.d.copy_from_slice(&params[4..]);
        self.theta_max = self.find_theta_max();
        Ok(())
    }

    fn pinhole(&self) -> Pinhole {
        self.k_matrix
    }
}
