//! Closed-form fits on point sets: the rigid alignment of two corresponding point sets
//! (Kabsch / Umeyama without scale) and the algebraic sphere.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3, Vector4};

/// Kabsch / Umeyama without scale: the rigid `T = (R, t)` minimising `sum |b_i - (R a_i + t)|^2`
/// over corresponding points. `None` for fewer than 3 pairs, sets of different length, or a
/// failed SVD. A reflection is never returned (the smallest singular direction is flipped
/// instead); for collinear points the rotation about their line is arbitrary.
pub fn kabsch(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<Isometry3<f64>> {
    let n = a.len();
    if n < 3 || b.len() != n {
        return None;
    }
    let ma = a.iter().fold(Vector3::zeros(), |s, p| s + p) / n as f64;
    let mb = b.iter().fold(Vector3::zeros(), |s, p| s + p) / n as f64;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ma) * (q - mb).transpose();
    }
    let svd = h.svd(true, true);
    let u = svd.u?;
    let v = svd.v_t?.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rot = Rotation3::from_matrix_unchecked(r);
    let t = mb - rot * ma;
    Some(Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rot)))
}

/// RMS of `b_i - T a_i` after [`kabsch`]; `None` where the fit is.
pub fn kabsch_rms(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<f64> {
    let t = kabsch(a, b)?;
    let ss: f64 = a.iter().zip(b).map(|(p, q)| (t.transform_vector(p) + t.translation.vector - q).norm_squared()).sum();
    Some((ss / a.len() as f64).sqrt())
}

/// Algebraic free-radius sphere fit, linear in `(c, |c|^2 - r^2)`: `|p|^2 - 2 c.p + d = 0`
/// solved in least squares about the points' mean (for conditioning). Returns the centre and
/// the radius; `None` for fewer than 4 points or a degenerate (e.g. coplanar) set.
pub fn algebraic_sphere(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, f64)> {
    if points.len() < 4 {
        return None;
    }
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / points.len() as f64;
    let mut ata = Matrix4::zeros();
    let mut atb = Vector4::zeros();
    for p in points {
        let q = p - mean;
        let row = Vector4::new(2.0 * q.x, 2.0 * q.y, 2.0 * q.z, 1.0);
        ata += row * row.transpose();
        atb += row * q.norm_squared();
    }
    let x = ata.lu().solve(&atb)?;
    let c = Vector3::new(x[0], x[1], x[2]);
    let r2 = x[3] + c.norm_squared();
    (r2 > 0.0 && c.iter().all(|v| v.is_finite())).then(|| (c + mean, r2.sqrt()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn points() -> Vec<Vector3<f64>> {
        (0..40)
            .map(|i| {
                let t = i as f64 * 0.37;
                Vector3::new(t.cos() * (1.0 + 0.1 * t), (1.7 * t).sin(), 0.05 * t * t - 0.3)
            })
            .collect()
    }

    #[test]
    fn kabsch_recovers_an_exact_rigid_motion_and_never_a_reflection() {
        let a = points();
        let t = Isometry3::from_parts(
            Translation3::new(0.4, -2.0, 1.5),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.1, 2.0)),
        );
        let b: Vec<Vector3<f64>> = a.iter().map(|p| t.transform_vector(p) + t.translation.vector).collect();
        let e = kabsch(&a, &b).unwrap();
        assert!((e.translation.vector - t.translation.vector).norm() < 1e-9);
        assert!(e.rotation.angle_to(&t.rotation) < 1e-9);
        assert!(kabsch_rms(&a, &b).unwrap() < 1e-9);
        // A mirrored copy: the best proper rotation, determinant +1, with a non-zero residual.
        let m: Vec<Vector3<f64>> = b.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
        let e = kabsch(&a, &m).unwrap();
        assert!((e.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-9);
        assert!(kabsch_rms(&a, &m).unwrap() > 0.1);
        assert!(kabsch(&a[..2], &b[..2]).is_none());
        assert!(kabsch(&a, &b[..5]).is_none());
    }

    #[test]
    fn algebraic_sphere_is_exact_on_a_sphere_cap_and_refuses_a_plane() {
        let c = Vector3::new(3.0, -1.0, 7.5);
        let r = 0.3;
        // A 60-degree cap: the sphere as a LiDAR sees it.
        let cap: Vec<Vector3<f64>> = (0..200)
            .map(|i| {
                let th = (i % 20) as f64 / 19.0 * 1.0;
                let ph = (i / 20) as f64 / 10.0 * std::f64::consts::TAU;
                c + Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), -th.cos()) * r
            })
            .collect();
        let (ce, re) = algebraic_sphere(&cap).unwrap();
        assert!((ce - c).norm() < 1e-9 && (re - r).abs() < 1e-9, "{ce} {re}");
        let plane: Vec<Vector3<f64>> = (0..30).map(|i| Vector3::new(i as f64 % 6.0, (i / 6) as f64, 2.0)).collect();
        assert!(algebraic_sphere(&plane).is_none());
        assert!(algebraic_sphere(&cap[..3]).is_none());
    }
}
