//! Private geometry helpers of this crate.
//!
//! calib-core does not yet provide SE(3) helpers with the decoupled parameterisation used here;
//! these are candidates for moving there (the lead decides).

use calib_core::hash::IntHashMap;
use nalgebra::{Isometry3, Matrix3, SymmetricEigen, Translation3, UnitQuaternion, Vector3, Vector6};

/// Wraps an angle to (-pi, pi].
pub(crate) fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    }
    r
}

/// Decoupled SE(3) chart: `x = [t (m), omega (rad, rotation vector)]`, `T = (exp(omega), t)`.
pub(crate) fn iso_from_vec(x: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x[0], x[1], x[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(x[3], x[4], x[5])),
    )
}

/// Inverse of [`iso_from_vec`].
pub(crate) fn vec_from_iso(t: &Isometry3<f64>) -> Vector6<f64> {
    let w = t.rotation.scaled_axis();
    Vector6::new(t.translation.x, t.translation.y, t.translation.z, w.x, w.y, w.z)
}

/// Rotation from roll, pitch, yaw (rad): `Rz(yaw) * Ry(pitch) * Rx(roll)`.
pub(crate) fn rot_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// Symmetric 3x3 eigen-decomposition with eigenvalues sorted ascending (columns match).
pub(crate) fn sym_eigen_sorted(m: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let e = SymmetricEigen::new(*m);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]));
    let vals = Vector3::new(e.eigenvalues[idx[0]], e.eigenvalues[idx[1]], e.eigenvalues[idx[2]]);
    let vecs = Matrix3::from_columns(&[
        e.eigenvectors.column(idx[0]).into_owned(),
        e.eigenvectors.column(idx[1]).into_owned(),
        e.eigenvectors.column(idx[2]).into_owned(),
    ]);
    (vals, vecs)
}

/// Integer voxel key of a point.
pub(crate) fn voxel_key(p: &Vector3<f64>, cell: f64) -> (i64, i64, i64) {
    ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64)
}

/// A uniform-grid spatial hash over a fixed point set, for radius queries.
pub(crate) struct Grid {
    cell: f64,
    map: IntHashMap<(i64, i64, i64), Vec<usize>>,
}

impl Grid {
    /// Builds a grid with the given cell size (m) over `pts`.
    pub(crate) fn new(pts: &[Vector3<f64>], cell: f64) -> Self {
        let mut map: IntHashMap<(i64, i64, i64), Vec<usize>> =
            IntHashMap::with_capacity_and_hasher(pts.len(), Default::default());
        for (i, p) in pts.iter().enumerate() {
            map.entry(voxel_key(p, cell)).or_default().push(i);
        }
        Self { cell, map }
    }

    /// Calls `f(index)` for every stored point in the 27 cells around `p` (a superset of the
    /// points within `cell` of `p`).
    pub(crate) fn for_each_near(&self, p: &Vector3<f64>, mut f: impl FnMut(usize)) {
        let (kx, ky, kz) = voxel_key(p, self.cell);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(v) = self.map.get(&(kx + dx, ky + dy, kz + dz)) {
                        for &i in v {
                            f(i);
                        }
                    }
                }
            }
        }
    }
}

impl Grid {
    /// Whether at least `k` stored points other than `skip` lie within `sqrt(r2)` of `p` (`r2`
    /// at most the cell size squared); stops counting at `k`.
    pub(crate) fn has_neighbours(
        &self,
        pts: &[Vector3<f64>],
        p: &Vector3<f64>,
        r2: f64,
        skip: usize,
        k: usize,
    ) -> bool {
        if k == 0 {
            return true;
        }
        let (kx, ky, kz) = voxel_key(p, self.cell);
        let mut n = 0usize;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(v) = self.map.get(&(kx + dx, ky + dy, kz + dz)) {
                        for &i in v {
                            if i != skip && (pts[i] - p).norm_squared() <= r2 {
                                n += 1;
                                if n >= k {
                                    return true;
                                }
                            }
                        }
                    }
                }
            }
        }
        false
    }
}

/// Voxel-grid downsampling: the centroid of the points in each occupied voxel, sorted by key so
/// the result does not depend on hash order.
pub(crate) fn voxel_downsample(pts: &[Vector3<f64>], cell: f64) -> Vec<Vector3<f64>> {
    let mut map: IntHashMap<(i64, i64, i64), (Vector3<f64>, usize)> = IntHashMap::default();
    for p in pts {
        let e = map.entry(voxel_key(p, cell)).or_insert((Vector3::zeros(), 0));
        e.0 += p;
        e.1 += 1;
    }
    let mut v: Vec<_> = map.into_iter().collect();
    v.sort_by_key(|(k, _)| *k);
    v.into_iter().map(|(_, (s, n))| s / n as f64).collect()
}

/// Median of a slice (NaN-safe ordering); 0 for an empty slice.
pub(crate) fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

/// Robust normal of a local neighbourhood: (centroid, unit normal, eigenvalues ascending).
pub(crate) fn local_plane(pts: &[Vector3<f64>]) -> Option<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
    if pts.len() < 3 {
        return None;
    }
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let mut m = Matrix3::zeros();
    for p in pts {
        let d = p - c;
        m += d * d.transpose();
    }
    m /= pts.len() as f64;
    let (vals, vecs) = sym_eigen_sorted(&m);
    Some((c, vecs.column(0).into_owned(), vals))
}

/// Most worker threads of [`par_map`].
const MAX_THREADS: usize = 8;

/// `items.iter().map(f).collect()` on up to `available_parallelism` scoped threads (contiguous
/// chunks, results in input order, so the output is identical to the sequential map).
pub(crate) fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(usize, &T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(MAX_THREADS).min(items.len());
    if threads <= 1 {
        return items.iter().enumerate().map(|(i, x)| f(i, x)).collect();
    }
    let chunk = items.len().div_ceil(threads);
    let f = &f;
    std::thread::scope(|sc| {
        let handles: Vec<_> = items
            .chunks(chunk)
            .enumerate()
            .map(|(c, part)| {
                sc.spawn(move || part.iter().enumerate().map(|(i, x)| f(c * chunk + i, x)).collect::<Vec<R>>())
            })
            .collect();
        // A panicking worker is a bug in `f`; re-raise it here rather than return a partial map.
        handles.into_iter().flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn par_map_matches_sequential_map() {
        let v: Vec<usize> = (0..1001).collect();
        let want: Vec<usize> = v.iter().map(|x| x * x + 1).collect();
        assert_eq!(par_map(&v, |i, x| x * x + 1 + (i - x)), want);
        assert!(par_map(&[] as &[usize], |_, x| *x).is_empty());
    }

    #[test]
    fn chart_round_trip() {
        let x = Vector6::new(0.1, -0.2, 0.3, 0.01, -0.5, 0.2);
        let y = vec_from_iso(&iso_from_vec(&x));
        assert!((x - y).norm() < 1e-12);
    }

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
    }

    #[test]
    fn rpy_matches_zyx() {
        let q = rot_rpy(0.1, 0.2, 0.3);
        let (r, p, y) = q.euler_angles();
        assert!((r - 0.1).abs() < 1e-12 && (p - 0.2).abs() < 1e-12 && (y - 0.3).abs() < 1e-12);
        let m = q.to_rotation_matrix();
        let mz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1);
        assert!((m.matrix() - mz.to_rotation_matrix().matrix()).norm() < 1e-12);
    }
}
