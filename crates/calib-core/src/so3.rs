//! SO(3): hat/vee, exponential and logarithm, Jacobians, and conversions between rotation
//! vectors, unit quaternions and REP-103 roll/pitch/yaw.
//!
//! Conventions:
//! - A rotation vector `phi` (rad) is axis times angle; `exp(phi)` is the rotation about that axis
//!   by `|phi|` (right-handed). `log(exp(phi)) = phi` for `|phi| < pi`; at `|phi| = pi` either of the
//!   two equivalent vectors may come back.
//! - The right Jacobian satisfies `exp(phi + d) ~= exp(phi) * exp(Jr(phi) d)` and the left Jacobian
//!   `exp(phi + d) ~= exp(Jl(phi) d) * exp(phi)` for small `d`; `Jr(phi) = Jl(-phi)`.
//! - Roll/pitch/yaw are REP-103 fixed-axis X-Y-Z angles, i.e. `R = Rz(yaw) * Ry(pitch) * Rx(roll)`.
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// Below this angle (rad) the closed forms are replaced by Taylor series: the series error is
/// O(theta^4) relative, far below f64 round-off at this size.
const SMALL_ANGLE_RAD: f64 = 1e-5;

/// Skew-symmetric matrix `[w]x` with `[w]x v = w x v`.
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Inverse of [`hat`]: the vector of the skew-symmetric part of `m`.
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(0.5 * (m[(2, 1)] - m[(1, 2)]), 0.5 * (m[(0, 2)] - m[(2, 0)]), 0.5 * (m[(1, 0)] - m[(0, 1)]))
}

/// Exponential map: rotation vector (rad) to unit quaternion.
pub fn exp_quat(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    let theta = phi.norm();
    let half = 0.5 * theta;
    // sin(theta/2)/theta, series below the threshold so phi = 0 gives the identity exactly
    let k = if theta < SMALL_ANGLE_RAD { 0.5 - theta * theta / 48.0 } else { half.sin() / theta };
    UnitQuaternion::new_unchecked(Quaternion::new(half.cos(), k * phi.x, k * phi.y, k * phi.z))
}

/// Exponential map: rotation vector (rad) to rotation matrix (Rodrigues).
pub fn exp(phi: &Vector3<f64>) -> Rotation3<f64> {
    let theta2 = phi.norm_squared();
    let theta = theta2.sqrt();
    let (a, b) = if theta < SMALL_ANGLE_RAD {
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta2)
    };
    let k = hat(phi);
    Rotation3::from_matrix_unchecked(Matrix3::identity() + k * a + k * k * b)
}

/// Logarithm of a unit quaternion: rotation vector (rad) with norm in `[0, pi]`.
///
/// Stable near 0 (series) and near pi (uses `atan2` on the quaternion, not `acos` of the trace).
pub fn log_quat(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = q.quaternion();
    // q and -q are the same rotation; w >= 0 picks the angle in [0, pi]
    let (w, v) = if q.w < 0.0 { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
    let s = v.norm();
    if s < SMALL_ANGLE_RAD {
        // 2 atan(s/w)/s = (2/w)(1 - s^2/(3 w^2) + ...)
        v * (2.0 / w) * (1.0 - s * s / (3.0 * w * w))
    } else {
        v * (2.0 * s.atan2(w) / s)
    }
}

/// Logarithm of a rotation matrix: rotation vector (rad) with norm in `[0, pi]`.
pub fn log(r: &Rotation3<f64>) -> Vector3<f64> {
    // nalgebra's matrix -> quaternion conversion uses the stable largest-pivot method
    log_quat(&UnitQuaternion::from_rotation_matrix(r))
}

/// Left Jacobian `Jl(phi) = I + (1-cos t)/t^2 [phi]x + (t - sin t)/t^3 [phi]x^2`.
pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    let t = t2.sqrt();
    let (a, b) = if t < SMALL_ANGLE_RAD {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let k = hat(phi);
    Matrix3::identity() + k * a + k * k * b
}

/// Right Jacobian `Jr(phi) = Jl(-phi)`.
pub fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    left_jacobian(&-phi)
}

/// Inverse of the left Jacobian (closed form; singular at `|phi| = 2 pi`, fine for `|phi| <= pi`).
pub fn left_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    let t = t2.sqrt();
    let c =
        if t < SMALL_ANGLE_RAD { 1.0 / 12.0 + t2 / 720.0 } else { 1.0 / t2 - (1.0 + t.cos()) / (2.0 * t * t.sin()) };
    let k = hat(phi);
    Matrix3::identity() - k * 0.5 + k * k * c
}

/// Inverse of the right Jacobian, `Jr^-1(phi) = Jl^-1(-phi)`.
pub fn right_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    left_jacobian_inv(&-phi)
}

/// Right perturbation `r * exp(delta)` (the update used by the least-squares solvers).
pub fn plus(r: &Rotation3<f64>, delta: &Vector3<f64>) -> Rotation3<f64> {
    r * exp(delta)
}

/// Right difference `log(b^-1 * a)`, so that `plus(b, minus(a, b)) = a`.
pub fn minus(a: &Rotation3<f64>, b: &Rotation3<f64>) -> Vector3<f64> {
    log(&(b.inverse() * a))
}

/// Geodesic angle (rad, in `[0, pi]`) between two rotations.
pub fn angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    minus(a, b).norm()
}

/// Rotation vector (rad) to unit quaternion (same as [`exp_quat`]).
pub fn quat_from_rotvec(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    exp_quat(phi)
}

/// Unit quaternion to rotation vector (rad, norm in `[0, pi]`; same as [`log_quat`]).
pub fn rotvec_from_quat(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    log_quat(q)
}

/// REP-103 roll/pitch/yaw (rad) to a unit quaternion: `R = Rz(yaw) * Ry(pitch) * Rx(roll)`.
pub fn quat_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    UnitQuaternion::new_normalize(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

/// Unit quaternion to REP-103 `(roll, pitch, yaw)` (rad): roll, yaw in `(-pi, pi]`, pitch in
/// `[-pi/2, pi/2]`. At gimbal lock (pitch = +-pi/2) roll is set to 0 and yaw carries the rest.
pub fn rpy_from_quat(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    let r = q.to_rotation_matrix();
    let m = r.matrix();
    // m[(2,0)] = -sin(pitch); clamp guards round-off just outside [-1, 1]
    let sp = (-m[(2, 0)]).clamp(-1.0, 1.0);
    let pitch = sp.asin();
    if sp.abs() > 1.0 - 1e-12 {
        // gimbal lock: only yaw -+ roll is defined
        let yaw = (-m[(0, 1)]).atan2(m[(1, 1)]);
        (0.0, pitch, yaw)
    } else {
        let roll = m[(2, 1)].atan2(m[(2, 2)]);
        let yaw = m[(1, 0)].atan2(m[(0, 0)]);
        (roll, pitch, yaw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn curated() -> Vec<Vector3<f64>> {
        vec![
            Vector3::zeros(),
            Vector3::new(1e-9, -2e-9, 3e-9),
            Vector3::new(1e-6, 0.0, 0.0),
            Vector3::new(0.1, -0.2, 0.3),
            Vector3::new(1.0, 2.0, -0.5),
            Vector3::new(0.0, 0.0, PI - 1e-7),
            Vector3::new(1.0, 1.0, 1.0).normalize() * (PI - 1e-4),
            Vector3::new(-2.0, 0.5, 0.7),
        ]
    }

    #[test]
    fn hat_vee_roundtrip_and_cross() {
        let w = Vector3::new(0.3, -1.0, 2.0);
        let v = Vector3::new(-0.5, 0.25, 4.0);
        assert!((hat(&w) * v - w.cross(&v)).norm() < 1e-15);
        assert!((vee(&hat(&w)) - w).norm() < 1e-15);
    }

    #[test]
    fn exp_matches_nalgebra_and_log_inverts() {
        for phi in curated() {
            let r = exp(&phi);
            let reference = Rotation3::from_scaled_axis(phi);
            assert!((r.matrix() - reference.matrix()).norm() < 1e-12, "{phi}");
            let q = exp_quat(&phi);
            assert!((q.to_rotation_matrix().matrix() - r.matrix()).norm() < 1e-12);
            let back = log(&r);
            // near pi the vector may flip sign; compare rotations then
            assert!(angle_between(&exp(&back), &r) < 1e-9, "{phi} -> {back}");
            if phi.norm() < 3.0 {
                assert!((back - phi).norm() < 1e-9, "{phi} -> {back}");
            }
            assert!((log_quat(&q) - back).norm() < 1e-6 || phi.norm() > 3.0);
        }
    }

    #[test]
    fn log_exactly_pi() {
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), PI);
        let phi = log(&r);
        assert!((phi.norm() - PI).abs() < 1e-12);
        assert!(phi.x.abs() < 1e-12 && phi.z.abs() < 1e-12);
    }

    #[test]
    fn jacobians_first_order_and_inverses() {
        let h = 1e-6;
        for phi in curated().into_iter().filter(|p| p.norm() < 3.0) {
            let jr = right_jacobian(&phi);
            let jl = left_jacobian(&phi);
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                // exp(phi + d) = exp(phi) exp(Jr d): compare numerically
                let lhs = exp(&(phi + d));
                let rr = exp(&phi) * exp(&(jr * d));
                let rl = exp(&(jl * d)) * exp(&phi);
                assert!(angle_between(&lhs, &rr) < 1e-11, "Jr {phi}");
                assert!(angle_between(&lhs, &rl) < 1e-11, "Jl {phi}");
            }
            assert!((left_jacobian_inv(&phi) * jl - Matrix3::identity()).norm() < 1e-9);
            assert!((right_jacobian_inv(&phi) * jr - Matrix3::identity()).norm() < 1e-9);
        }
    }

    #[test]
    fn plus_minus_roundtrip() {
        let a = exp(&Vector3::new(0.4, -0.3, 1.2));
        let b = exp(&Vector3::new(-0.1, 0.9, 0.2));
        assert!(angle_between(&plus(&b, &minus(&a, &b)), &a) < 1e-12);
    }

    #[test]
    fn rpy_rep103() {
        // yaw only: x axis rotates towards +y
        let q = quat_from_rpy(0.0, 0.0, PI / 2.0);
        assert!((q * Vector3::x() - Vector3::y()).norm() < 1e-12);
        // composition order Rz * Ry * Rx, and agreement with nalgebra's euler convention
        for &(r, p, y) in &[(0.1, -0.2, 0.3), (-2.5, 1.2, 3.0), (0.7, -1.5, -0.4)] {
            let q = quat_from_rpy(r, p, y);
            let reference = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r);
            assert!(q.angle_to(&reference) < 1e-12);
            assert!(q.angle_to(&UnitQuaternion::from_euler_angles(r, p, y)) < 1e-12);
            let (r2, p2, y2) = rpy_from_quat(&q);
            assert!((r2 - r).abs() < 1e-10 && (p2 - p).abs() < 1e-10 && (y2 - y).abs() < 1e-10);
        }
        // gimbal lock still reproduces the rotation
        let q = quat_from_rpy(0.3, PI / 2.0, 0.2);
        let (r, p, y) = rpy_from_quat(&q);
        assert!(quat_from_rpy(r, p, y).angle_to(&q) < 1e-6);
    }

    #[test]
    fn quat_rotvec_roundtrip() {
        let phi = Vector3::new(0.2, 0.4, -0.1);
        assert!((rotvec_from_quat(&quat_from_rotvec(&phi)) - phi).norm() < 1e-14);
        // -q is the same rotation: same rotation vector
        let q = quat_from_rotvec(&phi);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((rotvec_from_quat(&neg) - phi).norm() < 1e-14);
    }
}
