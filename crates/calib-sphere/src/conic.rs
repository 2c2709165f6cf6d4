//! Exact geometry of the image of a sphere, and general conic / ellipse tools.
//!
//! Conics are symmetric 3x3 matrices `C` with `x^T C x = 0` for homogeneous points `x`.
//! The contour of a sphere of radius `r` centred at `C` (camera frame, `D = |C|`,
//! `c = C / D`, `sin(alpha) = r / D`) is, in normalised coordinates `x = (X/Z, Y/Z, 1)`,
//! `M = c c^T - cos^2(alpha) I`; in pixels of a pinhole `K` it is `K^-T M K^-1`.
//! `M` has eigenvalue `sin^2(alpha)` (eigenvector `c`) and `-cos^2(alpha)` (double), which
//! gives the exact inverse [`sphere_from_normalised_conic`].
use nalgebra::{Matrix3, SymmetricEigen, Vector2, Vector3};
use rand::Rng;

/// Contour conic of a sphere in normalised image coordinates; `None` if the camera centre is
/// inside (or on) the sphere or the radius is not positive.
pub fn sphere_conic_normalised(center: &Vector3<f64>, radius_m: f64) -> Option<Matrix3<f64>> {
    let d = center.norm();
    if !(radius_m > 0.0 && d > radius_m) {
        return None;
    }
    let c = center / d;
    let cos2 = 1.0 - (radius_m / d).powi(2);
    Some(c * c.transpose() - Matrix3::identity() * cos2)
}

/// Pixel conic `K^-T M K^-1` for a pinhole matrix `K`.
pub fn sphere_conic_pixel(k: &Matrix3<f64>, center: &Vector3<f64>, radius_m: f64) -> Option<Matrix3<f64>> {
    let m = sphere_conic_normalised(center, radius_m)?;
    let ki = k.try_inverse()?;
    Some(ki.transpose() * m * ki)
}

/// Sphere recovered from its contour conic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphereFromConic {
    /// Unit direction of the centre (camera frame, z > 0).
    pub direction: Vector3<f64>,
    /// Sine of the half-angle of the contour cone.
    pub sin_alpha: f64,
    /// Distance camera to centre, m.
    pub depth_m: f64,
    /// Centre in the camera frame, m.
    pub center: Vector3<f64>,
}

/// Exact inverse: any conic in normalised coordinates (arbitrary scale and sign) to the sphere
/// centre. The distinct eigenvalue is the one whose sign differs from the other two; with
/// noise the other two are averaged. `None` if the conic is not the image of a sphere in front
/// of the camera.
pub fn sphere_from_normalised_conic(m: &Matrix3<f64>, radius_m: f64) -> Option<SphereFromConic> {
    let sym = (m + m.transpose()) * 0.5;
    let eig = SymmetricEigen::new(sym);
    let w = eig.eigenvalues;
    let pos = (0..3).filter(|&i| w[i] > 0.0).count();
    let idx = match pos {
        1 => (0..3).find(|&i| w[i] > 0.0)?,
        2 => (0..3).find(|&i| w[i] <= 0.0)?,
        _ => return None,
    };
    let others: Vec<usize> = (0..3).filter(|&i| i != idx).collect();
    let l1 = w[idx];
    let l2 = 0.5 * (w[others[0]] + w[others[1]]);
    let sin2 = l1 / (l1 - l2);
    if !(sin2 > 0.0 && sin2 < 1.0) {
        return None;
    }
    let mut c: Vector3<f64> = eig.eigenvectors.column(idx).into_owned();
    c /= c.norm();
    if c.z < 0.0 {
        c = -c;
    }
    if c.z <= 0.0 {
        return None;
    }
    let sin_alpha = sin2.sqrt();
    let depth_m = radius_m / sin_alpha;
    Some(SphereFromConic { direction: c, sin_alpha, depth_m, center: c * depth_m })
}

/// Exact inverse from a pixel conic of a pinhole `K`: forms `K^T C K` first.
pub fn sphere_from_pixel_conic(k: &Matrix3<f64>, c_pix: &Matrix3<f64>, radius_m: f64) -> Option<SphereFromConic> {
    sphere_from_normalised_conic(&(k.transpose() * c_pix * k), radius_m)
}

/// An ellipse in the plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipse {
    /// Centre.
    pub center: Vector2<f64>,
    /// Semi-major axis (>= semi-minor).
    pub semi_major: f64,
    /// Semi-minor axis.
    pub semi_minor: f64,
    /// Angle of the major axis from +u towards +v, rad.
    pub angle_rad: f64,
}

impl Ellipse {
    /// Unit vector along the major axis.
    pub fn major_dir(&self) -> Vector2<f64> {
        Vector2::new(self.angle_rad.cos(), self.angle_rad.sin())
    }

    /// Normalised algebraic radius `x'^2/a^2 + y'^2/b^2` of a point (1 on the ellipse).
    pub fn algebraic_radius(&self, p: &Vector2<f64>) -> f64 {
        let d = p - self.center;
        let u = self.major_dir();
        let x = d.dot(&u);
        let y = -d.x * u.y + d.y * u.x;
        (x / self.semi_major).powi(2) + (y / self.semi_minor).powi(2)
    }

    /// Point on the ellipse at parameter angle `t` (rad).
    pub fn point(&self, t: f64) -> Vector2<f64> {
        let u = self.major_dir();
        let v = Vector2::new(-u.y, u.x);
        self.center + u * (self.semi_major * t.cos()) + v * (self.semi_minor * t.sin())
    }

    /// Axis ratio a/b (>= 1).
    pub fn axis_ratio(&self) -> f64 {
        self.semi_major / self.semi_minor
    }
}

/// Ellipse parameters of a conic; `None` if it is not a real ellipse.
pub fn ellipse_from_conic(c: &Matrix3<f64>) -> Option<Ellipse> {
    let a2 = c.fixed_view::<2, 2>(0, 0).into_owned();
    let b = Vector2::new(c[(0, 2)], c[(1, 2)]);
    let center = a2.lu().solve(&(-b))?;
    let f0 = c[(2, 2)] + b.dot(&center);
    let eig = SymmetricEigen::new(a2);
    let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
    if !(l0 * l1 > 0.0) || !(-f0 / l0 > 0.0) || !(-f0 / l1 > 0.0) {
        return None;
    }
    let s0 = (-f0 / l0).sqrt();
    let s1 = (-f0 / l1).sqrt();
    let (major, minor, vi) = if s0 >= s1 { (s0, s1, 0) } else { (s1, s0, 1) };
    let v = eig.eigenvectors.column(vi);
    Some(Ellipse { center, semi_major: major, semi_minor: minor, angle_rad: v[1].atan2(v[0]) })
}

/// Conic of an ellipse, scaled so that points inside have `x^T C x < 0`.
pub fn conic_from_ellipse(e: &Ellipse) -> Matrix3<f64> {
    let (c, s) = (e.angle_rad.cos(), e.angle_rad.sin());
    let r = nalgebra::Matrix2::new(c, -s, s, c);
    let d = nalgebra::Matrix2::new(1.0 / e.semi_major.powi(2), 0.0, 0.0, 1.0 / e.semi_minor.powi(2));
    let a2 = r * d * r.transpose();
    let b = -a2 * e.center;
    let f = e.center.dot(&(a2 * e.center)) - 1.0;
    Matrix3::new(a2[(0, 0)], a2[(0, 1)], b.x, a2[(1, 0)], a2[(1, 1)], b.y, b.x, b.y, f)
}

/// Sampson distance `|x^T C x| / |2 (C x)_{1:2}|` of a point to a conic (pixels when the conic
/// is in pixels).
pub fn sampson_distance(c: &Matrix3<f64>, p: &Vector2<f64>) -> f64 {
    let x = Vector3::new(p.x, p.y, 1.0);
    let cx = c * x;
    let g = 2.0 * (cx.x * cx.x + cx.y * cx.y).sqrt();
    if g <= 0.0 {
        return f64::INFINITY;
    }
    x.dot(&cx).abs() / g
}

/// Signed Sampson distance (negative inside an ellipse scaled as [`conic_from_ellipse`]).
pub fn sampson_signed(c: &Matrix3<f64>, p: &Vector2<f64>) -> f64 {
    let x = Vector3::new(p.x, p.y, 1.0);
    let cx = c * x;
    let g = 2.0 * (cx.x * cx.x + cx.y * cx.y).sqrt();
    if g <= 0.0 {
        return f64::INFINITY;
    }
    x.dot(&cx) / g
}

/// Closed forms of the sphere contour for a pinhole of focal `f` (px), off-axis angle
/// `theta_c` of the centre and half-angle `alpha` (spec A.3.4 item 4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContourClosedForm {
    /// Semi-major axis, px: `f sin(a) cos(a) / kappa`.
    pub semi_major: f64,
    /// Semi-minor axis, px: `f sin(a) / sqrt(kappa)`.
    pub semi_minor: f64,
    /// Distance principal point to ellipse centre, px: `f sin(t) cos(t) / kappa`.
    pub principal_to_ellipse_center: f64,
    /// Distance principal point to the image of the sphere centre, px: `f tan(t)`.
    pub principal_to_center_image: f64,
}

/// Closed forms with `kappa = cos^2(theta_c) - sin^2(alpha)`.
pub fn contour_closed_form(f: f64, theta_c: f64, alpha: f64) -> ContourClosedForm {
    let kappa = theta_c.cos().powi(2) - alpha.sin().powi(2);
    ContourClosedForm {
        semi_major: f * alpha.sin() * alpha.cos() / kappa,
        semi_minor: f * alpha.sin() / kappa.sqrt(),
        principal_to_ellipse_center: f * theta_c.sin() * theta_c.cos() / kappa,
        principal_to_center_image: f * theta_c.tan(),
    }
}

/// Depth from the minor axis: `sin^2(alpha) = b~^2 cos^2(theta_c) / (1 + b~^2)`, `b~ = b / f`.
pub fn sin2_alpha_from_minor_axis(semi_minor_over_f: f64, theta_c: f64) -> f64 {
    let b2 = semi_minor_over_f * semi_minor_over_f;
    b2 * theta_c.cos().powi(2) / (1.0 + b2)
}

/// MARSCalib's bisector construction (spec A.3.4 item 3) done with the exact major-axis
/// vertices: returns the image of the sphere centre and the depth. Square pixels `f`,
/// principal point `p`, undistorted ellipse.
pub fn bisector_center(p: &Vector2<f64>, ellipse: &Ellipse, f: f64, radius_m: f64) -> (Vector2<f64>, f64) {
    let d = ellipse.center - p;
    let nd = d.norm();
    if nd < 1e-12 {
        let alpha = (ellipse.semi_major / f).atan();
        return (*p, radius_m / alpha.sin());
    }
    let e = d / nd;
    let th_f = (nd + ellipse.semi_major).atan2(f);
    let th_g = (nd - ellipse.semi_major).atan2(f);
    let th_c = 0.5 * (th_f + th_g);
    let alpha = 0.5 * (th_f - th_g);
    (p + e * (f * th_c.tan()), radius_m / alpha.sin())
}

/// Real eigenvalues of a 3x3 matrix (roots of the characteristic cubic).
fn real_eigenvalues3(m: &Matrix3<f64>) -> Vec<f64> {
    // det(lambda I - M) = lambda^3 + a lambda^2 + b lambda + c
    let tr = m.trace();
    let minors = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)] - m[(0, 2)] * m[(2, 0)]
        + m[(1, 1)] * m[(2, 2)]
        - m[(1, 2)] * m[(2, 1)];
    let det = m.determinant();
    let (a, b, c) = (-tr, minors, -det);
    // Depressed cubic t^3 + p t + q with lambda = t - a/3.
    let p = b - a * a / 3.0;
    let q = 2.0 * a * a * a / 27.0 - a * b / 3.0 + c;
    let shift = -a / 3.0;
    let disc = (q / 2.0).powi(2) + (p / 3.0).powi(3);
    if disc > 0.0 {
        let s = disc.sqrt();
        vec![(-q / 2.0 + s).cbrt() + (-q / 2.0 - s).cbrt() + shift]
    } else if p.abs() < 1e-300 {
        vec![shift]
    } else {
        let r = (-p / 3.0).sqrt();
        let phi = (-q / (2.0 * r * r * r)).clamp(-1.0, 1.0).acos();
        (0..3).map(|k| 2.0 * r * ((phi + 2.0 * std::f64::consts::PI * k as f64) / 3.0).cos() + shift).collect()
    }
}

/// Null vector of a (near-)singular 3x3 matrix: the largest cross product of two rows.
fn null_vector3(a: &Matrix3<f64>) -> Vector3<f64> {
    let r0: Vector3<f64> = a.row(0).transpose();
    let r1: Vector3<f64> = a.row(1).transpose();
    let r2: Vector3<f64> = a.row(2).transpose();
    let cands = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let mut best = cands[0];
    for c in &cands[1..] {
        if c.norm() > best.norm() {
            best = *c;
        }
    }
    best
}

/// Direct least-squares ellipse fit (Fitzgibbon, in the numerically stable Halir-Flusser
/// form) on points normalised to zero mean and unit RMS radius. `None` for fewer than 5
/// points or when no ellipse solution exists.
pub fn fit_ellipse_direct(points: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len();
    if n < 5 {
        return None;
    }
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n as f64;
    let rms = (points.iter().map(|p| (p - mean).norm_squared()).sum::<f64>() / n as f64).sqrt();
    if !(rms > 0.0) {
        return None;
    }
    let s = 1.0 / rms;
    let mut s1 = Matrix3::zeros();
    let mut s2 = Matrix3::zeros();
    let mut s3 = Matrix3::zeros();
    for p in points {
        let x = (p.x - mean.x) * s;
        let y = (p.y - mean.y) * s;
        let d1 = Vector3::new(x * x, x * y, y * y);
        let d2 = Vector3::new(x, y, 1.0);
        s1 += d1 * d1.transpose();
        s2 += d1 * d2.transpose();
        s3 += d2 * d2.transpose();
    }
    let s3i = s3.try_inverse()?;
    let t = -s3i * s2.transpose();
    let m = s1 + s2 * t;
    // C1^-1 M with C1 = [[0,0,2],[0,-1,0],[2,0,0]]
    let mm =
        Matrix3::from_rows(&[(m.row(2) * 0.5).into_owned(), (-m.row(1)).into_owned(), (m.row(0) * 0.5).into_owned()]);
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for lambda in real_eigenvalues3(&mm) {
        let v = null_vector3(&(mm - Matrix3::identity() * lambda));
        let nv = v.norm();
        if !(nv > 0.0) {
            continue;
        }
        let v = v / nv;
        let cond = 4.0 * v[0] * v[2] - v[1] * v[1];
        if cond > 0.0 {
            // The ellipse solution is the eigenvector with a positive constraint; with noise
            // pick the smallest non-negative eigenvalue among them.
            if best.is_none_or(|(l, _)| lambda.abs() < l) {
                best = Some((lambda.abs(), v));
            }
        }
    }
    let (_, a1) = best?;
    let a2 = t * a1;
    let cn =
        Matrix3::new(a1[0], a1[1] / 2.0, a2[0] / 2.0, a1[1] / 2.0, a1[2], a2[1] / 2.0, a2[0] / 2.0, a2[1] / 2.0, a2[2]);
    // Normalisation x_n = N x
    let nmat = Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0);
    let c = nmat.transpose() * cn * nmat;
    let scale = c.norm();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    Some(c / scale)
}

/// Settings of [`ransac_ellipse`].
#[derive(Clone, Debug, PartialEq)]
pub struct EllipseRansacConfig {
    /// Inlier threshold on the Sampson distance, px.
    pub inlier_px: f64,
    /// Maximum number of random draws.
    pub max_iterations: usize,
    /// Largest accepted axis ratio a/b for a draw.
    pub max_axis_ratio: f64,
    /// Refit / re-select rounds on the consensus set.
    pub refine_rounds: usize,
    /// Smallest accepted semi-minor axis, px.
    pub min_semi_minor_px: f64,
    /// Largest accepted semi-major axis, px.
    pub max_semi_major_px: f64,
}

impl Default for EllipseRansacConfig {
    fn default() -> Self {
        Self {
            inlier_px: 1.5,
            max_iterations: 300,
            max_axis_ratio: 1.3,
            refine_rounds: 3,
            min_semi_minor_px: 4.0,
            max_semi_major_px: 1e5,
        }
    }
}

/// Result of [`ransac_ellipse`].
#[derive(Clone, Debug, PartialEq)]
pub struct EllipseFit {
    /// Conic (unit Frobenius norm).
    pub conic: Matrix3<f64>,
    /// Its ellipse parameters.
    pub ellipse: Ellipse,
    /// Inlier flags, one per input point.
    pub inliers: Vec<bool>,
}

impl EllipseFit {
    /// Number of inliers.
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|&&b| b).count()
    }
}

fn ellipse_ok(c: &Matrix3<f64>, cfg: &EllipseRansacConfig) -> Option<Ellipse> {
    let e = ellipse_from_conic(c)?;
    if e.axis_ratio() > cfg.max_axis_ratio
        || e.semi_minor < cfg.min_semi_minor_px
        || e.semi_major > cfg.max_semi_major_px
    {
        return None;
    }
    Some(e)
}

/// RANSAC over minimal sets of 6 points with the direct fit, Sampson-distance inliers, then
/// refits on the consensus set (spec A.3.3 "recommended robust fit").
pub fn ransac_ellipse<R: Rng + ?Sized>(
    points: &[Vector2<f64>],
    cfg: &EllipseRansacConfig,
    rng: &mut R,
) -> Option<EllipseFit> {
    let n = points.len();
    if n < 6 {
        return None;
    }
    let mut best: Option<(usize, Vec<bool>)> = None;
    let mut iters = cfg.max_iterations;
    let mut it = 0;
    let mut sample = [Vector2::zeros(); 6];
    while it < iters {
        it += 1;
        let mut idx = [0usize; 6];
        for k in 0..6 {
            loop {
                let i = rng.random_range(0..n);
                if !idx[..k].contains(&i) {
                    idx[k] = i;
                    break;
                }
            }
            sample[k] = points[idx[k]];
        }
        let Some(c) = fit_ellipse_direct(&sample) else {
            continue;
        };
        if ellipse_ok(&c, cfg).is_none() {
            continue;
        }
        let inl: Vec<bool> = points.iter().map(|p| sampson_distance(&c, p) < cfg.inlier_px).collect();
        let count = inl.iter().filter(|&&b| b).count();
        if best.as_ref().is_none_or(|(bc, _)| count > *bc) {
            let w = count as f64 / n as f64;
            if w > 0.0 {
                let need = ((1.0 - 0.999f64).ln() / (1.0 - w.powi(6)).max(1e-12).ln()).ceil();
                if need.is_finite() && need >= 0.0 {
                    iters = iters.min((need as usize).max(20));
                }
            }
            best = Some((count, inl));
        }
    }
    let (_, mut inl) = best?;
    let mut conic = None;
    for _ in 0..cfg.refine_rounds.max(1) {
        let sel: Vec<Vector2<f64>> = points.iter().zip(&inl).filter(|(_, b)| **b).map(|(p, _)| *p).collect();
        let Some(c) = fit_ellipse_direct(&sel) else {
            break;
        };
        if ellipse_ok(&c, cfg).is_none() {
            break;
        }
        inl = points.iter().map(|p| sampson_distance(&c, p) < cfg.inlier_px).collect();
        conic = Some(c);
    }
    let conic = conic?;
    let ellipse = ellipse_from_conic(&conic)?;
    Some(EllipseFit { conic, ellipse, inliers: inl })
}

/// Fraction of occupied 10-degree bins of the polar angles of points about a centre.
pub fn angular_coverage(points: &[Vector2<f64>], center: &Vector2<f64>) -> f64 {
    const BINS: usize = 36;
    let mut occ = [false; BINS];
    for p in points {
        let a = (p.y - center.y).atan2(p.x - center.x);
        let b = (((a + std::f64::consts::PI) / (2.0 * std::f64::consts::PI)) * BINS as f64).floor() as usize;
        occ[b.min(BINS - 1)] = true;
    }
    occ.iter().filter(|&&b| b).count() as f64 / BINS as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn k800() -> Matrix3<f64> {
        Matrix3::new(800.0, 0.0, 640.0, 0.0, 800.0, 360.0, 0.0, 0.0, 1.0)
    }

    fn random_sphere(rng: &mut ChaCha8Rng) -> (Vector3<f64>, f64) {
        loop {
            let d = rng.random_range(0.5..6.0);
            let th = rng.random_range(0.0f64..40.0).to_radians();
            let ph = rng.random_range(0.0..std::f64::consts::TAU);
            let r = rng.random_range(0.05..0.25);
            if r < 0.9 * d {
                let c = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                return (c * d, r);
            }
        }
    }

    /// Port of sphere_proj_check.py: closed forms, bisector construction and eigen inverse
    /// against the exact conic, relative 1e-9 (round-off of a 3x3 eigen-solve is ~1e-12).
    #[test]
    fn exact_conic_formulas() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let k = k800();
        let f = 800.0;
        let p = Vector2::new(640.0, 360.0);
        for _ in 0..2000 {
            let (c, r) = random_sphere(&mut rng);
            let d = c.norm();
            let cp = sphere_conic_pixel(&k, &c, r).unwrap();
            let e = ellipse_from_conic(&cp).unwrap();
            let th = (c.z / d).acos();
            let alpha = (r / d).asin();
            let cf = contour_closed_form(f, th, alpha);
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
            assert!(rel(e.semi_major, cf.semi_major) < 1e-9);
            assert!(rel(e.semi_minor, cf.semi_minor) < 1e-9);
            assert!(rel((e.center - p).norm(), cf.principal_to_ellipse_center) < 1e-9);
            let proj = Vector2::new(f * c.x / c.z + 640.0, f * c.y / c.z + 360.0);
            assert!(rel((proj - p).norm(), cf.principal_to_center_image) < 1e-9);
            let s2 = sin2_alpha_from_minor_axis(e.semi_minor / f, th);
            assert!(rel(s2, alpha.sin().powi(2)) < 1e-9);
            // Bisector with exact vertices.
            let (ci, dep) = bisector_center(&p, &e, f, r);
            assert!((ci - proj).norm() < 1e-9 * proj.norm());
            assert!(rel(dep, d) < 1e-9);
            // Eigen inverse, also with arbitrary scale and sign.
            let s = sphere_from_pixel_conic(&k, &(cp * -3.7), r).unwrap();
            assert!((s.center - c).norm() < 1e-9 * d, "{} vs {}", s.center, c);
            // Major axis is radial.
            let radial = (e.center - p).normalize();
            if (e.center - p).norm() > 1e-6 {
                assert!((e.major_dir().dot(&radial).abs() - 1.0).abs() < 1e-9);
            }
            // Ellipse centre farther from P than the centre image.
            assert!(cf.principal_to_ellipse_center >= cf.principal_to_center_image - 1e-9);
        }
    }

    #[test]
    fn ellipse_roundtrip_and_direct_fit() {
        let e = Ellipse { center: Vector2::new(100.0, 50.0), semi_major: 40.0, semi_minor: 30.0, angle_rad: 0.4 };
        let c = conic_from_ellipse(&e);
        let e2 = ellipse_from_conic(&c).unwrap();
        assert!((e2.center - e.center).norm() < 1e-9);
        assert!((e2.semi_major - 40.0).abs() < 1e-9 && (e2.semi_minor - 30.0).abs() < 1e-9);
        let pts: Vec<_> = (0..50).map(|i| e.point(i as f64 * 0.1)).collect();
        let cf = fit_ellipse_direct(&pts).unwrap();
        let ef = ellipse_from_conic(&cf).unwrap();
        // Noise-free points: the direct fit is exact up to round-off.
        assert!((ef.center - e.center).norm() < 1e-6, "{:?}", ef);
        assert!((ef.semi_major - 40.0).abs() < 1e-6);
        for p in &pts {
            assert!(sampson_distance(&cf, p) < 1e-6);
        }
        assert!(sampson_signed(&c, &(e.center + Vector2::new(5.0, 1.0))) < 0.0);
    }

    #[test]
    fn ransac_rejects_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let e = Ellipse { center: Vector2::new(300.0, 200.0), semi_major: 60.0, semi_minor: 55.0, angle_rad: -0.3 };
        let mut pts: Vec<_> = (0..200)
            .map(|i| {
                let p = e.point(i as f64 * std::f64::consts::TAU / 200.0);
                p + Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3))
            })
            .collect();
        // 40 % outliers inside the disc (damage edges).
        for _ in 0..130 {
            pts.push(e.center + Vector2::new(rng.random_range(-40.0..40.0), rng.random_range(-40.0..40.0)));
        }
        let fit = ransac_ellipse(&pts, &EllipseRansacConfig::default(), &mut rng).unwrap();
        // +-0.3 px uniform noise on 200 points: centre within 0.1 px.
        assert!((fit.ellipse.center - e.center).norm() < 0.1, "{:?}", fit.ellipse);
        assert!(fit.inlier_count() >= 200);
    }
}

/// Sphere centre direction and half-angle from three contour bearings (exact, minimal).
///
/// Every contour ray `n` (unit) of a sphere makes the same angle `alpha` with the centre
/// direction `c`: `n . c = cos(alpha)`. With `v = c / cos(alpha)` this is linear,
/// `n_i . v = 1` for three rays, so `c = v / |v|` and `cos(alpha) = 1 / |v|`. Returns
/// `(c, alpha)`; `None` for (near-)coplanar rays or a solution behind the camera.
pub fn cone_from_three_rays(n: &[Vector3<f64>; 3]) -> Option<(Vector3<f64>, f64)> {
    let m = Matrix3::from_rows(&[n[0].transpose(), n[1].transpose(), n[2].transpose()]);
    let v = m.lu().solve(&Vector3::new(1.0, 1.0, 1.0))?;
    let norm = v.norm();
    if !(norm.is_finite() && norm > 1.0) || v.z <= 0.0 {
        return None;
    }
    Some((v / norm, (1.0 / norm).acos()))
}

/// Settings of [`ransac_sphere_contour`].
#[derive(Clone, Debug, PartialEq)]
pub struct ContourRansacConfig {
    /// Sphere radius, m.
    pub radius_m: f64,
    /// Accepted depth range of the centre, m (size prior).
    pub min_depth_m: f64,
    /// Accepted depth range of the centre, m.
    pub max_depth_m: f64,
    /// Inlier threshold on the angular distance to the cone, rad.
    pub inlier_rad: f64,
    /// Draws.
    pub iterations: usize,
}

/// Result of [`ransac_sphere_contour`].
#[derive(Clone, Debug, PartialEq)]
pub struct ContourRansac {
    /// Sphere centre in the camera frame, m.
    pub center: Vector3<f64>,
    /// Inlier flags, one per ray.
    pub inliers: Vec<bool>,
}

/// RANSAC over contour bearings with the 3-point minimal solver [`cone_from_three_rays`]:
/// the sphere-specific model (3 DoF) is much more robust than a 5-DoF ellipse against edges
/// of the background and of the support, and the size prior prunes draws directly.
pub fn ransac_sphere_contour<R: Rng + ?Sized>(
    rays: &[Vector3<f64>],
    cfg: &ContourRansacConfig,
    rng: &mut R,
) -> Option<ContourRansac> {
    let n = rays.len();
    if n < 6 {
        return None;
    }
    let sin_min = cfg.radius_m / cfg.max_depth_m;
    let sin_max = (cfg.radius_m / cfg.min_depth_m).min(1.0);
    // |acos(r.c) - alpha| < thr  <=>  cos(alpha + thr) < r.c < cos(alpha - thr) (acos is
    // monotonic on [-1, 1]); no acos per ray and draw.
    let bounds = |alpha: f64| -> (f64, f64) {
        let lo = (alpha + cfg.inlier_rad).min(std::f64::consts::PI).cos();
        let hi = if alpha - cfg.inlier_rad <= 0.0 { f64::INFINITY } else { (alpha - cfg.inlier_rad).cos() };
        (lo, hi)
    };
    let is_inlier = |r: &Vector3<f64>, c: &Vector3<f64>, (lo, hi): (f64, f64)| {
        let d = r.dot(c).clamp(-1.0, 1.0);
        d > lo && d < hi
    };
    let count = |c: &Vector3<f64>, alpha: f64| -> usize {
        let b = bounds(alpha);
        rays.iter().filter(|r| is_inlier(r, c, b)).count()
    };
    let mut best: Option<(usize, Vector3<f64>, f64)> = None;
    for _ in 0..cfg.iterations {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n);
        let k = rng.random_range(0..n);
        if i == j || j == k || i == k {
            continue;
        }
        let Some((c, alpha)) = cone_from_three_rays(&[rays[i], rays[j], rays[k]]) else {
            continue;
        };
        let s = alpha.sin();
        if s < sin_min || s > sin_max {
            continue;
        }
        let cnt = count(&c, alpha);
        if best.as_ref().is_none_or(|b| cnt > b.0) {
            best = Some((cnt, c, alpha));
        }
    }
    let (_, mut c, mut alpha) = best?;
    // Polish: least squares of n_i . v = 1 over the inliers, twice.
    for _ in 0..2 {
        let b = bounds(alpha);
        let sel: Vec<&Vector3<f64>> = rays.iter().filter(|r| is_inlier(r, &c, b)).collect();
        if sel.len() < 3 {
            break;
        }
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for r in &sel {
            ata += *r * r.transpose();
            atb += **r;
        }
        let Some(v) = ata.lu().solve(&atb) else { break };
        let norm = v.norm();
        if !(norm > 1.0) || v.z <= 0.0 {
            break;
        }
        c = v / norm;
        alpha = (1.0 / norm).acos();
    }
    let b = bounds(alpha);
    let inliers: Vec<bool> = rays.iter().map(|r| is_inlier(r, &c, b)).collect();
    let depth = cfg.radius_m / alpha.sin();
    Some(ContourRansac { center: c * depth, inliers })
}
