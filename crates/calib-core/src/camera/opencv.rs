//! OpenCV / ROS `plumb_bob` (k1 k2 t1 t2 k3) and `rational_polynomial`
//! (k1 k2 t1 t2 k3 k4 k5 k6) models on `m = X_xy / Z`:
//!
//! ```text
//! radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
//! x_d = x·radial + 2 t1 x y + t2 (r² + 2x²)
//! y_d = y·radial + t1 (r² + 2y²) + 2 t2 x y
//! ```
//!
//! Projection is rejected where the distortion map folds (det of its Jacobian <= 0) or the
//! rational denominator is not positive; lift is a damped Newton iteration with a
//! convergence check.
use nalgebra::{Matrix2, Vector2, Vector3};

use super::{
    CameraError, CameraModel, LIFT_MAX_ITERATIONS, LIFT_TOLERANCE, Pinhole, ProjectionJacobians, bearing_of_normalised,
    finish_jacobians, perspective_division_jacobian,
};

/// Coefficients in ROS `d` order of the rational polynomial model.
type Coeffs = [f64; 8];

struct Distorted {
    md: Vector2<f64>,
    /// d m_d / d m.
    d: Matrix2<f64>,
}

fn distort(m: &Vector2<f64>, c: &Coeffs) -> Option<Distorted> {
    let [k1, k2, t1, t2, k3, k4, k5, k6] = *c;
    let (x, y) = (m.x, m.y);
    let r2 = x * x + y * y;
    let a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    let b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
    if !(b > 0.0 && r2.is_finite()) {
        return None;
    }
    let radial = a / b;
    let da = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
    let db = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2);
    let dradial = (da * b - a * db) / (b * b);
    let md = Vector2::new(
        x * radial + 2.0 * t1 * x * y + t2 * (r2 + 2.0 * x * x),
        y * radial + t1 * (r2 + 2.0 * y * y) + 2.0 * t2 * x * y,
    );
    let d = Matrix2::identity() * radial
        + m * m.transpose() * (2.0 * dradial)
        + Matrix2::new(
            2.0 * t1 * y + 6.0 * t2 * x,
            2.0 * t1 * x + 2.0 * t2 * y,
            2.0 * t1 * x + 2.0 * t2 * y,
            6.0 * t1 * y + 2.0 * t2 * x,
        );
    Some(Distorted { md, d })
}

fn coeff_jacobian(m: &Vector2<f64>, c: &Coeffs) -> [Vector2<f64>; 8] {
    let [k1, k2, _, _, k3, k4, k5, k6] = *c;
    let (x, y) = (m.x, m.y);
    let r2 = x * x + y * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let a = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
    let b = 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
    let num = m / b;
    let den = -m * (a / (b * b));
    [
        num * r2,
        num * r4,
        Vector2::new(2.0 * x * y, r2 + 2.0 * y * y),
        Vector2::new(r2 + 2.0 * x * x, 2.0 * x * y),
        num * r6,
        den * r2,
        den * r4,
        den * r6,
    ]
}

/// Radial profile `r · radial(r²)` and its derivative; `None` where the denominator is <= 0.
fn radial_profile(c: &Coeffs, r: f64) -> Option<(f64, f64)> {
    let [k1, k2, _, _, k3, k4, k5, k6] = *c;
    let r2 = r * r;
    let a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    let b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
    if b <= 0.0 {
        return None;
    }
    let da = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
    let db = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2);
    let radial = a / b;
    Some((r * radial, radial + 2.0 * r2 * (da * b - a * db) / (b * b)))
}

/// Largest undistorted radius up to which the radial profile is increasing (the image of
/// larger radii folds back onto the image), found by a scan and bisection.
fn fold_radius(c: &Coeffs) -> f64 {
    const STEP: f64 = 5e-3;
    const R_SCAN_MAX: f64 = 20.0;
    let ok = |r: f64| radial_profile(c, r).is_some_and(|(_, d)| d > 0.0);
    let mut r = 0.0;
    while r < R_SCAN_MAX {
        let next = r + STEP;
        if !ok(next) {
            let (mut lo, mut hi) = (r, next);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if ok(mid) { lo = mid } else { hi = mid }
            }
            return lo;
        }
        r = next;
    }
    f64::INFINITY
}

fn project_opencv(k: &Pinhole, c: &Coeffs, r_fold: f64, p: &Vector3<f64>) -> Option<Vector2<f64>> {
    if !(p.z > 0.0 && p.iter().all(|v| v.is_finite())) {
        return None;
    }
    let m = Vector2::new(p.x / p.z, p.y / p.z);
    if m.norm() >= r_fold {
        return None;
    }
    let d = distort(&m, c)?;
    (d.d.determinant() > 0.0).then(|| k.to_pixel(&d.md))
}

/// Newton inverse of the distortion with step halving; `None` if it does not converge.
fn undistort(c: &Coeffs, r_fold: f64, md: &Vector2<f64>) -> Option<Vector2<f64>> {
    if !md.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut m = *md;
    let mut d = distort(&m, c)?;
    let mut res = d.md - md;
    let tol = LIFT_TOLERANCE * (1.0 + md.norm());
    for _ in 0..LIFT_MAX_ITERATIONS {
        if res.norm() < tol {
            return (d.d.determinant() > 0.0 && m.norm() < r_fold).then_some(m);
        }
        let step = d.d.lu().solve(&res)?;
        let mut t = 1.0;
        loop {
            let cand = m - step * t;
            if let Some(dc) = distort(&cand, c) {
                let rc = dc.md - md;
                if rc.norm() < res.norm() {
                    m = cand;
                    d = dc;
                    res = rc;
                    break;
                }
            }
            t *= 0.5;
            if t < 1e-6 {
                return None;
            }
        }
    }
    None
}

fn jacobians_opencv(k: &Pinhole, c: &Coeffs, r_fold: f64, p: &Vector3<f64>, n: usize) -> Option<ProjectionJacobians> {
    project_opencv(k, c, r_fold, p)?;
    let m = Vector2::new(p.x / p.z, p.y / p.z);
    let d = distort(&m, c)?;
    let cj = coeff_jacobian(&m, c);
    Some(finish_jacobians(k, d.md, d.d * perspective_division_jacobian(p), &cj[..n]))
}

macro_rules! opencv_model {
    ($ty:ident, $name:literal, $n:literal, $names:expr, $doc:literal) => {
        #[doc = $doc]
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $ty {
            /// Linear part.
            pub k_matrix: Pinhole,
            d: [f64; $n],
            r_fold: f64,
        }

        impl $ty {
            const NAMES: &'static [&'static str] = $names;

            /// Validated constructor; `d` in ROS order.
            pub fn new(k_matrix: Pinhole, d: [f64; $n]) -> Result<Self, CameraError> {
                let mut s = Self { k_matrix, d: [0.0; $n], r_fold: f64::INFINITY };
                let mut p = k_matrix.params_vec();
                p.extend_from_slice(&d);
                s.set_params(&p)?;
                Ok(s)
            }

            /// Distortion coefficients in ROS `d` order.
            pub fn d(&self) -> &[f64; $n] {
                &self.d
            }

            /// Undistorted radius (normalised) beyond which the distortion folds back;
            /// points beyond it are not imaged.
            pub fn fold_radius(&self) -> f64 {
                self.r_fold
            }

            fn coeffs(&self) -> Coeffs {
                let mut c = [0.0; 8];
                c[..$n].copy_from_slice(&self.d);
                c
            }

            /// Undistorted normalised coordinates of distorted ones (`None`: no convergence).
            pub fn undistort(&self, md: &Vector2<f64>) -> Option<Vector2<f64>> {
                undistort(&self.coeffs(), self.r_fold, md)
            }
        }

        impl CameraModel for $ty {
            fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
                project_opencv(&self.k_matrix, &self.coeffs(), self.r_fold, p)
            }

            fn lift(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
                let md = self.k_matrix.to_normalised(px);
                self.undistort(&md).map(|m| bearing_of_normalised(&m))
            }

            fn project_with_jacobians(&self, p: &Vector3<f64>) -> Option<ProjectionJacobians> {
                jacobians_opencv(&self.k_matrix, &self.coeffs(), self.r_fold, p, $n)
            }

            fn model_name(&self) -> &'static str {
                $name
            }

            fn param_names(&self) -> &'static [&'static str] {
                Self::NAMES
            }

            fn params(&self) -> Vec<f64> {
                let mut p = self.k_matrix.params_vec();
                p.extend_from_slice(&self.d);
                p
            }

            fn set_params(&mut self, params: &[f64]) -> Result<(), CameraError> {
                super::check_params($name, Self::NAMES, params)?;
                self.k_matrix = Pinhole::new(params[0], params[1], params[2], params[3])?;
                self.d.copy_from_slice(&params[4..]);
                self.r_fold = fold_radius(&self.coeffs());
                Ok(())
            }

            fn pinhole(&self) -> Pinhole {
                self.k_matrix
            }
        }
    };
}

opencv_model!(
    PlumbBob,
    "plumb_bob",
    5,
    &["fx", "fy", "cx", "cy", "k1", "k2", "t1", "t2", "k3"],
    "ROS `plumb_bob` (OpenCV 5-coefficient Brown–Conrady): `d = [k1, k2, t1, t2, k3]`."
);
opencv_model!(
    RationalPolynomial,
    "rational_polynomial",
    8,
    &["fx", "fy", "cx", "cy", "k1", "k2", "t1", "t2", "k3", "k4", "k5", "k6"],
    "ROS `rational_polynomial` (OpenCV 8-coefficient): `d = [k1, k2, t1, t2, k3, k4, k5, k6]`."
);
