//! The unit sphere of up directions: Householder chart (GeoCalib `SphericalManifold`,
//! Hertzberg et al. B.2) with the last coordinate as pivot.
use nalgebra::{Matrix3, Matrix3x2, Vector2, Vector3};

/// Householder vector and β of `x` (pivot: last element). GeoCalib adds 1e-14 to σ so the
/// chart stays defined at `x ∥ e_z` (pitch ±90°).
fn householder(x: &Vector3<f64>) -> (Vector3<f64>, f64) {
    let sigma = (x.x * x.x + x.y * x.y).max(1e-14);
    let nrm = x.norm();
    let vp = if x.z < 0.0 { x.z - nrm } else { -sigma / (x.z + nrm) };
    let beta = 2.0 * vp * vp / (sigma + vp * vp);
    (Vector3::new(x.x / vp, x.y / vp, 1.0), beta)
}

fn householder_matrix(x: &Vector3<f64>) -> Matrix3<f64> {
    let (v, beta) = householder(x);
    Matrix3::identity() - v * v.transpose() * beta
}

/// Orthonormal tangent basis `B(u)` (3x2, columns ⟂ u); `∂(u ⊞ δ)/∂δ = B` at δ = 0.
pub fn tangent_basis(u: &Vector3<f64>) -> Matrix3x2<f64> {
    householder_matrix(u).fixed_columns::<2>(0).into_owned()
}

/// `u ⊞ δ`: move `u` by the geodesic angle `|δ|` (radians) along `B(u)·δ`.
pub fn sphere_plus(u: &Vector3<f64>, d: &Vector2<f64>) -> Vector3<f64> {
    let nd = d.norm();
    let sinc = if nd < 1e-12 { 1.0 } else { nd.sin() / nd };
    let e = Vector3::new(sinc * d.x, sinc * d.y, nd.cos());
    (householder_matrix(u) * e).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chart_is_orthonormal_and_moves_by_the_geodesic_angle() {
        for u in [Vector3::new(0.1, -0.9, 0.3), Vector3::new(-0.5, -0.5, -0.7), Vector3::new(0.0, -1.0, 0.0)] {
            let u = u.normalize();
            let b = tangent_basis(&u);
            assert!((b.transpose() * b - nalgebra::Matrix2::identity()).norm() < 1e-12);
            assert!((b.transpose() * u).norm() < 1e-12);
            let d = Vector2::new(0.02, -0.01);
            let moved = sphere_plus(&u, &d);
            assert!((moved.dot(&u).acos() - d.norm()).abs() < 1e-12);
            let h = 1e-7;
            let num = (sphere_plus(&u, &Vector2::new(h, 0.0)) - sphere_plus(&u, &Vector2::new(-h, 0.0))) / (2.0 * h);
            assert!((num - b.column(0)).norm() < 1e-7);
        }
    }
}
