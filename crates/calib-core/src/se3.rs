//! SE(3) on `nalgebra::Isometry3<f64>`.
//!
//! Conventions:
//! - An isometry named `a_from_b` maps a point in frame `b` to frame `a`: `p_a = a_from_b * p_b`.
//!   Composition chains the names: `a_from_c = a_from_b * b_from_c` ([`compose`]).
//! - **Tangent vectors are ordered `[rho; phi]`**: translation part first (m), rotation vector
//!   second (rad), as in Sophus. `exp([rho; phi])` has rotation `so3::exp(phi)` and translation
//!   `Jl(phi) * rho` (the group exponential, not "translation then rotation").
//! - Perturbations are on the right, in the body (source) frame: [`plus`]`(T, xi) = T * exp(xi)`.
use crate::so3;
use nalgebra::{Isometry3, Matrix3, Matrix3x6, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// Exponential map from the tangent `[rho; phi]` to an isometry.
pub fn exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    let rho = xi.fixed_rows::<3>(0).into_owned();
    let phi = xi.fixed_rows::<3>(3).into_owned();
    let t = so3::left_jacobian(&phi) * rho;
    Isometry3::from_parts(Translation3::from(t), so3::exp_quat(&phi))
}

/// Logarithm: isometry to tangent `[rho; phi]` with `|phi| <= pi`.
pub fn log(t: &Isometry3<f64>) -> Vector6<f64> {
    let phi = so3::log_quat(&t.rotation);
    let rho = so3::left_jacobian_inv(&phi) * t.translation.vector;
    let mut xi = Vector6::zeros();
    xi.fixed_rows_mut::<3>(0).copy_from(&rho);
    xi.fixed_rows_mut::<3>(3).copy_from(&phi);
    xi
}

/// `a_from_c = a_from_b * b_from_c`.
pub fn compose(a_from_b: &Isometry3<f64>, b_from_c: &Isometry3<f64>) -> Isometry3<f64> {
    a_from_b * b_from_c
}

/// `b_from_a` from `a_from_b`.
pub fn invert(a_from_b: &Isometry3<f64>) -> Isometry3<f64> {
    a_from_b.inverse()
}

/// Right perturbation `t * exp(xi)` (the update used by the least-squares solvers).
pub fn plus(t: &Isometry3<f64>, xi: &Vector6<f64>) -> Isometry3<f64> {
    t * exp(xi)
}

/// Right difference `log(b^-1 * a)`, so that `plus(b, minus(a, b)) = a`.
pub fn minus(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector6<f64> {
    log(&(b.inverse() * a))
}

/// Adjoint in the `[rho; phi]` ordering: `T * exp(xi) = exp(Ad(T) xi) * T`.
pub fn adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let p = so3::hat(&t.translation.vector);
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&(p * r));
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad
}

/// Jacobian of `(t * exp(xi)) * p` with respect to `xi = [rho; phi]` at `xi = 0`:
/// `[R, -R [p]x]` (3x6).
pub fn point_jacobian(t: &Isometry3<f64>, p: &Vector3<f64>) -> Matrix3x6<f64> {
    let r: Matrix3<f64> = t.rotation.to_rotation_matrix().into_inner();
    let mut j = Matrix3x6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r * so3::hat(p)));
    j
}

/// Isometry from a translation (m) and REP-103 roll/pitch/yaw (rad).
pub fn from_xyz_rpy(xyz: &Vector3<f64>, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*xyz), so3::quat_from_rpy(roll, pitch, yaw))
}

/// Isometry from a translation (m) and a unit quaternion.
pub fn from_parts(xyz: &Vector3<f64>, q: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*xyz), q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;

    fn xi(v: [f64; 6]) -> Vector6<f64> {
        Vector6::from_column_slice(&v)
    }

    fn curated() -> Vec<Vector6<f64>> {
        vec![
            Vector6::zeros(),
            xi([1.0, -2.0, 0.5, 0.0, 0.0, 0.0]),
            xi([0.1, 0.2, 0.3, 1e-9, 0.0, -1e-9]),
            xi([0.5, -0.1, 2.0, 0.3, -0.8, 1.1]),
            xi([-3.0, 1.0, 0.0, 0.0, 3.0, 0.0]),
        ]
    }

    fn hat6(x: &Vector6<f64>) -> Matrix4<f64> {
        let mut m = Matrix4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::hat(&x.fixed_rows::<3>(3).into_owned()));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&x.fixed_rows::<3>(0));
        m
    }

    #[test]
    fn exp_is_matrix_exponential_and_log_inverts() {
        for x in curated() {
            let t = exp(&x);
            let reference = hat6(&x).exp();
            assert!((t.to_homogeneous() - reference).norm() < 1e-9, "{x}");
            assert!((log(&t) - x).norm() < 1e-9, "{x}");
        }
    }

    #[test]
    fn group_laws() {
        let a = exp(&xi([0.3, -0.2, 1.0, 0.1, 0.2, -0.3]));
        let b = exp(&xi([-1.0, 0.5, 0.2, -0.7, 0.1, 0.4]));
        let p = Vector3::new(0.3, 2.0, -1.0);
        assert!((compose(&a, &b) * nalgebra::Point3::from(p) - a * (b * nalgebra::Point3::from(p))).norm() < 1e-12);
        assert!((compose(&a, &invert(&a)).to_homogeneous() - Matrix4::identity()).norm() < 1e-12);
        let inv_ab = invert(&compose(&a, &b));
        let ib_ia = compose(&invert(&b), &invert(&a));
        assert!((inv_ab.to_homogeneous() - ib_ia.to_homogeneous()).norm() < 1e-12);
        assert!((plus(&b, &minus(&a, &b)).to_homogeneous() - a.to_homogeneous()).norm() < 1e-12);
        // adjoint law
        let x = xi([0.01, 0.02, -0.03, 0.02, -0.01, 0.03]);
        let lhs = a * exp(&x);
        let rhs = exp(&(adjoint(&a) * x)) * a;
        assert!((lhs.to_homogeneous() - rhs.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn point_jacobian_numeric() {
        let t = exp(&xi([0.3, -0.2, 1.0, 0.1, 0.2, -0.3]));
        let p = Vector3::new(1.0, -0.5, 2.0);
        let j = point_jacobian(&t, &p);
        let h = 1e-6;
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = h;
            let fp = plus(&t, &d) * nalgebra::Point3::from(p);
            let fm = plus(&t, &-d) * nalgebra::Point3::from(p);
            let col = (fp - fm) / (2.0 * h);
            assert!((col - j.column(k)).norm() < 1e-8, "column {k}");
        }
    }

    #[test]
    fn from_xyz_rpy_matches_so3() {
        let t = from_xyz_rpy(&Vector3::new(1.0, 2.0, 3.0), 0.1, 0.2, 0.3);
        assert!(t.rotation.angle_to(&so3::quat_from_rpy(0.1, 0.2, 0.3)) < 1e-15);
        assert_eq!(t.translation.vector, Vector3::new(1.0, 2.0, 3.0));
        let u = from_parts(&Vector3::zeros(), so3::exp_quat(&Vector3::new(0.0, 0.0, 0.5)));
        assert!((log(&u)[5] - 0.5).abs() < 1e-15);
    }
}
