//! The extrinsic solve `camera_from_lidar` from sphere-centre pairs (spec A.5, recommended).
//!
//! Per scene k: LiDAR centre `X_k` (covariance `S_X,k`) and the undistorted normalised image of
//! the centre `m_k` (covariance `S_m,k`) plus the camera-side 3-D centre `C_k` from the
//! apparent size. Residual (normalised image plane, whitened):
//! `r_k = L_k^T (pi(T X_k) - m_k)`, `L_k L_k^T = (S_m,k + J_pi R S_X,k R^T J_pi^T)^-1`,
//! `pi(x, y, z) = (x/z, y/z)`. Cauchy loss on each whitened component, LM on SE(3) with the
//! right perturbation of calib-core (`T exp(xi)`, `xi = [rho; phi]`).
//!
//! Initialisation: EPnP on the centre rays `(X_k, m_k)` and Kabsch on `(X_k, C_k)` (3-D/3-D),
//! both inside RANSAC (5-scene EPnP and 3-scene Kabsch hypotheses) from 6 scenes on; the
//! candidate with the most pixel inliers (then the smallest median error) starts the LM.
use calib_core::camera::CameraModel;
use calib_core::geometry::kabsch;
use calib_core::lm::{self, LeastSquaresProblem, LmConfig, Termination};
use calib_core::robust::RobustLoss;
use calib_core::{se3, so3};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix2, Matrix2x3, Matrix3, Matrix6, SymmetricEigen, Vector2, Vector3};
use rand::Rng;

use crate::error::SphereError;

/// One scene's pair of centres.
#[derive(Clone, Debug, PartialEq)]
pub struct CenterPair {
    /// LiDAR centre, m.
    pub lidar_m: Vector3<f64>,
    /// Its covariance, m^2.
    pub lidar_cov: Matrix3<f64>,
    /// Undistorted normalised image of the centre.
    pub image_normalised: Vector2<f64>,
    /// Its covariance.
    pub image_normalised_cov: Matrix2<f64>,
    /// Image of the centre, px (distorted image).
    pub image_px: Vector2<f64>,
    /// Camera-side 3-D centre from the apparent size, m.
    pub camera_m: Vector3<f64>,
}

/// Settings of the extrinsic solve.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtrinsicConfig {
    /// Cauchy scale on the whitened residual components.
    pub cauchy_scale: f64,
    /// A scene is an outlier if its reprojection error exceeds this (px) and ...
    pub outlier_min_px: f64,
    /// ... `outlier_k` times the robust (MAD) scale of the reprojection errors.
    pub outlier_k: f64,
    /// Largest number of outlier removal passes.
    pub max_outlier_passes: usize,
    /// Minimum scenes for a solve.
    pub min_scenes: usize,
    /// Collinearity: second/first principal spread of the LiDAR centres must exceed this.
    pub min_spread_ratio: f64,
    /// The ball must move: RMS spread of the LiDAR centres at least this, m.
    pub min_spread_m: f64,
    /// RANSAC triplet draws for the initialisation (used from 6 scenes on).
    pub ransac_iterations: usize,
    /// RANSAC inlier threshold on the reprojection error, px.
    pub ransac_inlier_px: f64,
    /// Compute the leave-one-out spread.
    pub leave_one_out: bool,
}

impl Default for ExtrinsicConfig {
    fn default() -> Self {
        Self {
            cauchy_scale: 3.0,
            outlier_min_px: 3.0,
            outlier_k: 5.0,
            max_outlier_passes: 5,
            min_scenes: 4,
            min_spread_ratio: 0.05,
            min_spread_m: 0.05,
            ransac_iterations: 200,
            ransac_inlier_px: 15.0,
            leave_one_out: true,
        }
    }
}

/// Per-scene result.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneResidual {
    /// Index into the input.
    pub index: usize,
    /// Reprojection error (projected LiDAR centre minus image centre), px.
    pub residual_px: Vector2<f64>,
    /// Squared Mahalanobis norm of the residual under the scene's own covariance.
    pub mahalanobis2: f64,
    /// Why it was removed, `None` if used.
    pub rejected: Option<String>,
}

/// Leave-one-scene-out spread of the estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct LeaveOneOut {
    /// Largest rotation change, rad.
    pub max_rotation_rad: f64,
    /// RMS rotation change, rad.
    pub rms_rotation_rad: f64,
    /// Largest translation change, m.
    pub max_translation_m: f64,
    /// RMS translation change, m.
    pub rms_translation_m: f64,
}

/// Result of [`solve_extrinsic`].
#[derive(Clone, Debug)]
pub struct ExtrinsicSolution {
    /// The estimate: `p_camera = camera_from_lidar * p_lidar`.
    pub camera_from_lidar: Isometry3<f64>,
    /// Initial guess.
    pub initial: Isometry3<f64>,
    /// The initialiser that produced it.
    pub init_method: InitMethod,
    /// Covariance of the right-perturbation tangent `[rho; phi]` (m, rad), scaled by the
    /// reduced chi-square when that exceeds 1.
    pub covariance: Matrix6<f64>,
    /// Standard deviation of the translation, m.
    pub std_translation_m: Vector3<f64>,
    /// Standard deviation of the rotation vector, rad.
    pub std_rotation_rad: Vector3<f64>,
    /// RMS reprojection error of the used scenes, px.
    pub reprojection_rms_px: f64,
    /// Reduced chi-square of the whitened residuals.
    pub chi2_reduced: f64,
    /// Per-scene residuals (all input scenes).
    pub scenes: Vec<SceneResidual>,
    /// Scenes used.
    pub used: usize,
    /// Scenes removed as outliers.
    pub rejected: usize,
    /// Leave-one-out spread (`None` if disabled or fewer than min_scenes + 1 used).
    pub leave_one_out: Option<LeaveOneOut>,
    /// Solver termination of the final solve.
    pub termination: Termination,
}

/// EPnP (Lepetit, Moreno-Noguer, Fua 2009) on normalised image points: `camera_from_world`
/// with `m_i ~ pi(T p_i)`. Four control points on the principal axes of the points; the
/// solution in the null space of the 2n x 12 system with 1, 2 or 3 null vectors (linearised
/// distance constraints), each refined by Gauss-Newton on the four betas; the candidate with the
/// smallest reprojection error wins. Needs >= 4 points, not all on a line.
pub fn epnp(world: &[Vector3<f64>], image: &[Vector2<f64>]) -> Option<Isometry3<f64>> {
    let n = world.len();
    if n < 4 || image.len() != n {
        return None;
    }
    let c0 = world.iter().fold(Vector3::zeros(), |s, p| s + p) / n as f64;
    let mut a = Matrix3::zeros();
    for p in world {
        let d = p - c0;
        a += d * d.transpose() / n as f64;
    }
    let eig = SymmetricEigen::new(a);
    let lmax = eig.eigenvalues.max();
    if !(lmax > 0.0) {
        return None;
    }
    let mut ctrl = [c0; 4];
    for k in 0..3 {
        // A (near-)planar set keeps a small third axis so the barycentric system stays
        // invertible; its null-space dimension then grows, which N = 2, 3 absorb.
        let l = eig.eigenvalues[k].max(1e-4 * lmax);
        ctrl[k + 1] = c0 + eig.eigenvectors.column(k) * l.sqrt();
    }
    let cm = Matrix3::from_columns(&[ctrl[1] - c0, ctrl[2] - c0, ctrl[3] - c0]);
    let cinv = cm.try_inverse()?;
    let alphas: Vec<[f64; 4]> = world
        .iter()
        .map(|p| {
            let b = cinv * (p - c0);
            [1.0 - b.x - b.y - b.z, b.x, b.y, b.z]
        })
        .collect();
    let mut m = DMatrix::<f64>::zeros(2 * n, 12);
    for (i, (al, q)) in alphas.iter().zip(image).enumerate() {
        for j in 0..4 {
            m[(2 * i, 3 * j)] = al[j];
            m[(2 * i, 3 * j + 2)] = -al[j] * q.x;
            m[(2 * i + 1, 3 * j + 1)] = al[j];
            m[(2 * i + 1, 3 * j + 2)] = -al[j] * q.y;
        }
    }
    let mtm = m.transpose() * &m;
    let e = SymmetricEigen::new(mtm);
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]));
    let v: Vec<DVector<f64>> = order[..4].iter().map(|&i| e.eigenvectors.column(i).into_owned()).collect();
    let pairs: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let d2: Vec<f64> = pairs.iter().map(|&(i, j)| (ctrl[i] - ctrl[j]).norm_squared()).collect();
    // dv[k][p]: difference of null vector k between the two control points of pair p.
    let dv: Vec<Vec<Vector3<f64>>> = v
        .iter()
        .map(|vk| {
            pairs
                .iter()
                .map(|&(i, j)| {
                    Vector3::new(vk[3 * i] - vk[3 * j], vk[3 * i + 1] - vk[3 * j + 1], vk[3 * i + 2] - vk[3 * j + 2])
                })
                .collect()
        })
        .collect();
    let mut candidates: Vec<[f64; 4]> = Vec::new();
    // N = 1.
    {
        let num: f64 = (0..6).map(|p| dv[0][p].norm() * d2[p].sqrt()).sum();
        let den: f64 = (0..6).map(|p| dv[0][p].norm_squared()).sum();
        if den > 0.0 {
            candidates.push([num / den, 0.0, 0.0, 0.0]);
        }
    }
    // N = 2: unknowns b11, b12, b22.
    {
        let mut l = DMatrix::<f64>::zeros(6, 3);
        for p in 0..6 {
            l[(p, 0)] = dv[0][p].dot(&dv[0][p]);
            l[(p, 1)] = 2.0 * dv[0][p].dot(&dv[1][p]);
            l[(p, 2)] = dv[1][p].dot(&dv[1][p]);
        }
        if let Ok(b) = l.svd(true, true).solve(&DVector::from_column_slice(&d2), 1e-12)
            && b[0].abs() > 1e-18
        {
            let b1 = b[0].abs().sqrt();
            candidates.push([b1, b[1] / b1 * b[0].signum(), 0.0, 0.0]);
        }
    }
    // N = 3: unknowns b11, b12, b13, b22, b23, b33.
    {
        let mut l = DMatrix::<f64>::zeros(6, 6);
        for p in 0..6 {
            let (x, y, z) = (&dv[0][p], &dv[1][p], &dv[2][p]);
            l[(p, 0)] = x.dot(x);
            l[(p, 1)] = 2.0 * x.dot(y);
            l[(p, 2)] = 2.0 * x.dot(z);
            l[(p, 3)] = y.dot(y);
            l[(p, 4)] = 2.0 * y.dot(z);
            l[(p, 5)] = z.dot(z);
        }
        if let Ok(b) = l.svd(true, true).solve(&DVector::from_column_slice(&d2), 1e-12)
            && b[0].abs() > 1e-18
        {
            let b1 = b[0].abs().sqrt();
            let s = b[0].signum();
            candidates.push([b1, b[1] / b1 * s, b[2] / b1 * s, 0.0]);
        }
    }
    let mut best: Option<(f64, Isometry3<f64>)> = None;
    for mut beta in candidates {
        // Gauss-Newton on the four betas: |sum_k beta_k dv_k|^2 = d^2 for the six pairs.
        for _ in 0..8 {
            let mut jt_j = nalgebra::Matrix4::<f64>::zeros();
            let mut jt_r = nalgebra::Vector4::<f64>::zeros();
            for p in 0..6 {
                let w: Vector3<f64> = (0..4).map(|k| dv[k][p] * beta[k]).sum();
                let r = w.norm_squared() - d2[p];
                let g = nalgebra::Vector4::from_iterator((0..4).map(|k| 2.0 * w.dot(&dv[k][p])));
                jt_j += g * g.transpose();
                jt_r += g * r;
            }
            let Some(step) = (jt_j + nalgebra::Matrix4::identity() * 1e-12).lu().solve(&jt_r) else {
                break;
            };
            for k in 0..4 {
                beta[k] -= step[k];
            }
        }
        let x: DVector<f64> = (0..4).map(|k| &v[k] * beta[k]).fold(DVector::zeros(12), |a, b| a + b);
        let cc: Vec<Vector3<f64>> = (0..4).map(|j| Vector3::new(x[3 * j], x[3 * j + 1], x[3 * j + 2])).collect();
        let mut cam: Vec<Vector3<f64>> =
            alphas.iter().map(|al| (0..4).map(|j| cc[j] * al[j]).sum::<Vector3<f64>>()).collect();
        if cam.iter().map(|p| p.z).sum::<f64>() < 0.0 {
            for p in cam.iter_mut() {
                *p = -*p;
            }
        }
        let Some(t) = kabsch(world, &cam) else {
            continue;
        };
        let err: f64 = world
            .iter()
            .zip(image)
            .map(|(p, q)| {
                let c = (t * nalgebra::Point3::from(*p)).coords;
                if c.z > 1e-9 { (project_n(&c) - q).norm_squared() } else { f64::INFINITY }
            })
            .sum();
        if err.is_finite() && best.as_ref().is_none_or(|(be, _)| err < *be) {
            best = Some((err, t));
        }
    }
    best.map(|(_, t)| t)
}

fn project_n(q: &Vector3<f64>) -> Vector2<f64> {
    Vector2::new(q.x / q.z, q.y / q.z)
}

fn proj_jac(q: &Vector3<f64>) -> Matrix2x3<f64> {
    Matrix2x3::new(1.0 / q.z, 0.0, -q.x / (q.z * q.z), 0.0, 1.0 / q.z, -q.y / (q.z * q.z))
}

/// Whitening `L^T` (2x2) of a covariance, with a floor so a singular one cannot blow up.
fn whitener(cov: &Matrix2<f64>) -> Matrix2<f64> {
    let floor = 1e-14;
    let c = cov + Matrix2::identity() * floor;
    match c.try_inverse().and_then(|i| i.cholesky()) {
        Some(ch) => ch.l().transpose(),
        None => Matrix2::identity() / floor.sqrt(),
    }
}

struct Problem<'a> {
    pairs: Vec<&'a CenterPair>,
    whiteners: Vec<Matrix2<f64>>,
}

impl Problem<'_> {
    fn new<'a>(pairs: Vec<&'a CenterPair>, t: &Isometry3<f64>) -> Problem<'a> {
        let r = t.rotation.to_rotation_matrix().into_inner();
        let whiteners = pairs
            .iter()
            .map(|p| {
                let q = t * nalgebra::Point3::from(p.lidar_m);
                let j = proj_jac(&q.coords);
                let s = p.image_normalised_cov + j * r * p.lidar_cov * r.transpose() * j.transpose();
                whitener(&s)
            })
            .collect();
        Problem { pairs, whiteners }
    }
}

impl LeastSquaresProblem for Problem<'_> {
    type Params = Isometry3<f64>;
    fn num_params(&self) -> usize {
        6
    }
    fn residuals(&self, t: &Isometry3<f64>) -> DVector<f64> {
        let mut r = DVector::zeros(2 * self.pairs.len());
        for (k, (p, w)) in self.pairs.iter().zip(&self.whiteners).enumerate() {
            let q = (t * nalgebra::Point3::from(p.lidar_m)).coords;
            let e =
                if q.z > 1e-6 { w * (project_n(&q) - p.image_normalised) } else { Vector2::new(f64::NAN, f64::NAN) };
            r[2 * k] = e.x;
            r[2 * k + 1] = e.y;
        }
        r
    }
    fn jacobian(&self, t: &Isometry3<f64>) -> Option<DMatrix<f64>> {
        let mut j = DMatrix::zeros(2 * self.pairs.len(), 6);
        for (k, (p, w)) in self.pairs.iter().zip(&self.whiteners).enumerate() {
            let q = (t * nalgebra::Point3::from(p.lidar_m)).coords;
            let jk = w * proj_jac(&q) * se3::point_jacobian(t, &p.lidar_m);
            j.view_mut((2 * k, 0), (2, 6)).copy_from(&jk);
        }
        Some(j)
    }
    fn retract(&self, t: &Isometry3<f64>, d: &DVector<f64>) -> Isometry3<f64> {
        let xi = nalgebra::Vector6::from_iterator(d.iter().copied());
        se3::plus(t, &xi)
    }
}

fn pixel_residual(camera: &dyn CameraModel, t: &Isometry3<f64>, p: &CenterPair) -> Option<Vector2<f64>> {
    let q = (t * nalgebra::Point3::from(p.lidar_m)).coords;
    Some(camera.project(&q)? - p.image_px)
}

fn run_lm(
    pairs: Vec<&CenterPair>,
    init: Isometry3<f64>,
    cfg: &ExtrinsicConfig,
) -> Result<lm::LmReport<Isometry3<f64>>, SphereError> {
    let lmcfg =
        LmConfig { loss: RobustLoss::Cauchy { c: cfg.cauchy_scale }, max_iterations: 100, ..LmConfig::default() };
    // Two passes: the whitening depends on the rotation and depth of the estimate.
    let prob = Problem::new(pairs.clone(), &init);
    let rep = lm::solve(&prob, init, &lmcfg)?;
    let prob = Problem::new(pairs, &rep.params);
    Ok(lm::solve(&prob, rep.params, &lmcfg)?)
}

/// Checks the scene geometry: enough scenes, the ball moves, centres not collinear.
pub fn check_geometry(pairs: &[&CenterPair], cfg: &ExtrinsicConfig) -> Result<(), SphereError> {
    if pairs.len() < cfg.min_scenes {
        return Err(SphereError::NotEnoughScenes { min: cfg.min_scenes, got: pairs.len() });
    }
    let n = pairs.len() as f64;
    let mean = pairs.iter().fold(Vector3::zeros(), |s, p| s + p.lidar_m) / n;
    let mut cov = Matrix3::zeros();
    for p in pairs {
        let d = p.lidar_m - mean;
        cov += d * d.transpose() / n;
    }
    let spread = cov.trace().sqrt();
    if spread < cfg.min_spread_m {
        return Err(SphereError::BallNeverMoves { spread_m: spread, min_m: cfg.min_spread_m });
    }
    let mut ev: Vec<f64> = SymmetricEigen::new(cov).eigenvalues.iter().copied().collect();
    ev.sort_unstable_by(|a, b| b.total_cmp(a));
    let ratio = (ev[1].max(0.0) / ev[0]).sqrt();
    if ratio < cfg.min_spread_ratio {
        return Err(SphereError::CollinearScenes { ratio, min_ratio: cfg.min_spread_ratio });
    }
    Ok(())
}

/// Pixel errors of the scenes under `t` (infinite where the centre is behind the camera).
fn pixel_errors(camera: &dyn CameraModel, t: &Isometry3<f64>, pairs: &[&CenterPair]) -> Vec<f64> {
    pairs.iter().map(|p| pixel_residual(camera, t, p).map_or(f64::INFINITY, |e| e.norm())).collect()
}

/// Inlier count and median pixel error of an initial guess.
type InitScore = (usize, f64);

/// Ranks an initial guess: more inliers first, then the smaller median pixel error.
fn init_score(camera: &dyn CameraModel, t: &Isometry3<f64>, pairs: &[&CenterPair], thr: f64) -> (usize, f64) {
    let e = pixel_errors(camera, t, pairs);
    let inl = e.iter().filter(|&&x| x < thr).count();
    (inl, calib_core::stats::median(&e).unwrap_or(f64::INFINITY))
}

fn better(a: (usize, f64), b: (usize, f64)) -> bool {
    a.0 > b.0 || (a.0 == b.0 && a.1 < b.1)
}

/// Which initialiser produced the starting pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitMethod {
    /// EPnP on the centre rays (inside RANSAC from 6 scenes on).
    Epnp,
    /// Kabsch on the 3-D/3-D pairs (camera centres from the apparent size).
    Kabsch,
}

fn initialise<R: Rng + ?Sized>(
    pairs: &[&CenterPair],
    camera: &dyn CameraModel,
    cfg: &ExtrinsicConfig,
    rng: &mut R,
) -> Option<(Isometry3<f64>, InitMethod)> {
    let a: Vec<Vector3<f64>> = pairs.iter().map(|p| p.lidar_m).collect();
    let b: Vec<Vector3<f64>> = pairs.iter().map(|p| p.camera_m).collect();
    let m: Vec<Vector2<f64>> = pairs.iter().map(|p| p.image_normalised).collect();
    let n = pairs.len();
    let thr = cfg.ransac_inlier_px;
    let mut cands: Vec<(Isometry3<f64>, InitMethod)> = Vec::new();
    if let Some(t) = kabsch(&a, &b) {
        cands.push((t, InitMethod::Kabsch));
    }
    if let Some(t) = epnp(&a, &m) {
        cands.push((t, InitMethod::Epnp));
    }
    if n >= 6 {
        // RANSAC: 3-scene Kabsch and 5-scene EPnP hypotheses, scored by the inlier count of
        // the pixel residual; the best consensus set is re-solved by its own method.
        let mut best: Option<(InitScore, Vec<usize>, InitMethod)> = None;
        let mut idx: Vec<usize> = (0..n).collect();
        for it in 0..cfg.ransac_iterations {
            let method = if it % 2 == 0 { InitMethod::Epnp } else { InitMethod::Kabsch };
            let k = if method == InitMethod::Epnp { 5 } else { 3 };
            for i in 0..k {
                let j = rng.random_range(i..n);
                idx.swap(i, j);
            }
            let s = &idx[..k];
            let t = match method {
                InitMethod::Epnp => {
                    let w: Vec<Vector3<f64>> = s.iter().map(|&i| a[i]).collect();
                    let q: Vec<Vector2<f64>> = s.iter().map(|&i| m[i]).collect();
                    epnp(&w, &q)
                }
                InitMethod::Kabsch => {
                    let w: Vec<Vector3<f64>> = s.iter().map(|&i| a[i]).collect();
                    let c: Vec<Vector3<f64>> = s.iter().map(|&i| b[i]).collect();
                    kabsch(&w, &c)
                }
            };
            let Some(t) = t else { continue };
            let e = pixel_errors(camera, &t, pairs);
            let inl: Vec<usize> = (0..n).filter(|&i| e[i] < thr).collect();
            let score = (inl.len(), calib_core::stats::median(&e).unwrap_or(f64::INFINITY));
            if best.as_ref().is_none_or(|(bs, _, _)| better(score, *bs)) {
                best = Some((score, inl, method));
            }
        }
        if let Some((_, inl, method)) = best {
            let w: Vec<Vector3<f64>> = inl.iter().map(|&i| a[i]).collect();
            let t = match method {
                InitMethod::Epnp if inl.len() >= 4 => epnp(&w, &inl.iter().map(|&i| m[i]).collect::<Vec<_>>()),
                _ if inl.len() >= 3 => kabsch(&w, &inl.iter().map(|&i| b[i]).collect::<Vec<_>>()),
                _ => None,
            };
            if let Some(t) = t {
                cands.push((t, method));
            }
        }
    }
    let mut best: Option<(InitScore, (Isometry3<f64>, InitMethod))> = None;
    for c in cands {
        let sc = init_score(camera, &c.0, pairs, thr);
        if best.as_ref().is_none_or(|(bs, _)| better(sc, *bs)) {
            best = Some((sc, c));
        }
    }
    best.map(|(_, c)| c)
}

/// Solves `camera_from_lidar` from centre pairs. Refuses (Err) with fewer than
/// `min_scenes`, collinear centres, or a ball that never moves; outlier scenes are removed
/// (with a reason) and reported.
pub fn solve_extrinsic<R: Rng + ?Sized>(
    pairs: &[CenterPair],
    camera: &dyn CameraModel,
    cfg: &ExtrinsicConfig,
    rng: &mut R,
) -> Result<ExtrinsicSolution, SphereError> {
    let all: Vec<&CenterPair> = pairs.iter().collect();
    check_geometry(&all, cfg)?;
    let (init, init_method) = initialise(&all, camera, cfg, rng)
        .ok_or(SphereError::NotEnoughScenes { min: cfg.min_scenes, got: pairs.len() })?;
    let mut used: Vec<usize> = (0..pairs.len()).collect();
    let mut reasons: Vec<Option<String>> = vec![None; pairs.len()];
    let mut rep = run_lm(used.iter().map(|&i| &pairs[i]).collect(), init, cfg)?;
    for _ in 0..cfg.max_outlier_passes {
        if used.len() <= cfg.min_scenes {
            break;
        }
        let errs: Vec<f64> = used
            .iter()
            .map(|&i| pixel_residual(camera, &rep.params, &pairs[i]).map_or(f64::INFINITY, |e| e.norm()))
            .collect();
        let scale = calib_core::stats::median(&errs).unwrap_or(0.0) * calib_core::stats::MAD_TO_SIGMA;
        let thr = cfg.outlier_min_px.max(cfg.outlier_k * scale);
        let (wi, we) = errs
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |(bi, be), (i, &e)| if e > be { (i, e) } else { (bi, be) });
        if we <= thr {
            break;
        }
        let idx = used.remove(wi);
        reasons[idx] = Some(format!(
            "reprojection error {we:.1} px > {thr:.1} px (max of {} px and {} x robust scale)",
            cfg.outlier_min_px, cfg.outlier_k
        ));
        let sub: Vec<&CenterPair> = used.iter().map(|&i| &pairs[i]).collect();
        check_geometry(&sub, cfg)?;
        rep = run_lm(sub, rep.params, cfg)?;
    }
    let t = rep.params;
    let sub: Vec<&CenterPair> = used.iter().map(|&i| &pairs[i]).collect();
    let prob = Problem::new(sub.clone(), &t);
    let dof = (2 * sub.len()).saturating_sub(6).max(1) as f64;
    let chi2 = prob.residuals(&t).norm_squared() / dof;
    let cov_u = rep
        .covariance_unscaled
        .as_ref()
        .map(|c| Matrix6::from_iterator(c.iter().copied()))
        .unwrap_or_else(|| Matrix6::identity() * f64::INFINITY);
    let covariance = cov_u * chi2.max(1.0);
    let mut scenes = Vec::with_capacity(pairs.len());
    let mut sq = 0.0;
    for (i, p) in pairs.iter().enumerate() {
        let e = pixel_residual(camera, &t, p).unwrap_or(Vector2::new(f64::NAN, f64::NAN));
        let w = Problem::new(vec![p], &t).whiteners[0];
        let q = (t * nalgebra::Point3::from(p.lidar_m)).coords;
        let m2 = (w * (project_n(&q) - p.image_normalised)).norm_squared();
        if reasons[i].is_none() {
            sq += e.norm_squared();
        }
        scenes.push(SceneResidual { index: i, residual_px: e, mahalanobis2: m2, rejected: reasons[i].clone() });
    }
    let rms = (sq / used.len() as f64).sqrt();
    let leave_one_out = if cfg.leave_one_out && used.len() > cfg.min_scenes {
        let mut rots = Vec::new();
        let mut trans = Vec::new();
        for k in 0..used.len() {
            let sub: Vec<&CenterPair> =
                used.iter().enumerate().filter(|(j, _)| *j != k).map(|(_, &i)| &pairs[i]).collect();
            if let Ok(r) = run_lm(sub, t, cfg) {
                rots.push(so3::angle_between(
                    &r.params.rotation.to_rotation_matrix(),
                    &t.rotation.to_rotation_matrix(),
                ));
                trans.push((r.params.translation.vector - t.translation.vector).norm());
            }
        }
        let rmsv = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
        Some(LeaveOneOut {
            max_rotation_rad: rots.iter().copied().fold(0.0, f64::max),
            rms_rotation_rad: rmsv(&rots),
            max_translation_m: trans.iter().copied().fold(0.0, f64::max),
            rms_translation_m: rmsv(&trans),
        })
    } else {
        None
    };
    let d = covariance.diagonal();
    Ok(ExtrinsicSolution {
        camera_from_lidar: t,
        initial: init,
        init_method,
        covariance,
        std_translation_m: Vector3::new(d[0], d[1], d[2]).map(|v| v.max(0.0).sqrt()),
        std_rotation_rad: Vector3::new(d[3], d[4], d[5]).map(|v| v.max(0.0).sqrt()),
        reprojection_rms_px: rms,
        chi2_reduced: chi2,
        scenes,
        used: used.len(),
        rejected: pairs.len() - used.len(),
        leave_one_out,
        termination: rep.termination,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use calib_core::camera::Pinhole;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn truth() -> Isometry3<f64> {
        let r0 =
            nalgebra::Rotation3::from_matrix_unchecked(Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0));
        let d = nalgebra::Rotation3::from_euler_angles(2f64.to_radians(), -1.5f64.to_radians(), 3f64.to_radians());
        Isometry3::from_parts(Translation3::new(0.05, -0.12, 0.08), UnitQuaternion::from_rotation_matrix(&(d * r0)))
    }

    fn pairs(n: usize, rng: &mut ChaCha8Rng, sig_px: f64, sig_l: f64) -> Vec<CenterPair> {
        let cam = Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap();
        let t = truth();
        (0..n)
            .map(|_| {
                let d: f64 = rng.random_range(1.2..3.0);
                let th = rng.random_range(0.0f64..28.0).to_radians();
                let ph = rng.random_range(0.0..std::f64::consts::TAU);
                let c = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin() * 0.6, th.cos()) * d;
                let xl = (t.inverse() * nalgebra::Point3::from(c)).coords;
                let n = |rng: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(rng) };
                let m = Vector2::new(c.x / c.z, c.y / c.z) + Vector2::new(n(rng), n(rng)) * (sig_px / 900.0);
                CenterPair {
                    lidar_m: xl + Vector3::new(n(rng), n(rng), n(rng)) * sig_l,
                    lidar_cov: Matrix3::identity() * sig_l * sig_l,
                    image_normalised: m,
                    image_normalised_cov: Matrix2::identity() * (sig_px / 900.0).powi(2),
                    image_px: cam.to_pixel(&m),
                    camera_m: c * (1.0 + 0.01 * n(rng)),
                }
            })
            .collect()
    }

    #[test]
    fn recovers_truth_and_rejects_outlier() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let cam = Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap();
        let mut p = pairs(12, &mut rng, 0.3, 0.001);
        p[3].image_normalised += Vector2::new(0.05, 0.0);
        p[3].image_px.x += 45.0;
        let sol = solve_extrinsic(&p, &cam, &ExtrinsicConfig::default(), &mut rng).unwrap();
        let t = truth();
        let dr =
            so3::angle_between(&sol.camera_from_lidar.rotation.to_rotation_matrix(), &t.rotation.to_rotation_matrix());
        let dt = (sol.camera_from_lidar.translation.vector - t.translation.vector).norm();
        // 0.3 px and 1 mm noise over 11 scenes at ~2 m: errors well below 0.1 deg / 5 mm.
        assert!(dr.to_degrees() < 0.1, "{}", dr.to_degrees());
        assert!(dt < 0.005, "{dt}");
        assert_eq!(sol.rejected, 1);
        assert!(sol.scenes[3].rejected.is_some());
        assert!(sol.reprojection_rms_px < 1.0);
        assert!(sol.leave_one_out.is_some());
    }

    #[test]
    fn epnp_exact_and_noisy() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let t = truth();
        for &(n, planar) in &[(4usize, false), (6, false), (10, false), (8, true)] {
            let p = pairs(n, &mut rng, 0.0, 0.0);
            let mut w: Vec<Vector3<f64>> = p.iter().map(|q| q.lidar_m).collect();
            if planar {
                // All centres at one LiDAR height (a ball on a stool, a level LiDAR).
                for x in w.iter_mut() {
                    x.z = 0.1;
                }
            }
            let m: Vec<Vector2<f64>> = w.iter().map(|x| project_n(&(t * nalgebra::Point3::from(*x)).coords)).collect();
            let e = epnp(&w, &m).unwrap();
            let dr = so3::angle_between(&e.rotation.to_rotation_matrix(), &t.rotation.to_rotation_matrix());
            let dt = (e.translation.vector - t.translation.vector).norm();
            // Exact correspondences: EPnP + Gauss-Newton is exact up to round-off.
            assert!(dr < 1e-6 && dt < 1e-6, "n {n} planar {planar}: {dr} rad {dt} m");
        }
        // 0.5 px noise at f = 900 on 10 scenes: the linear start is within a degree.
        let p = pairs(10, &mut rng, 0.5, 0.0);
        let w: Vec<Vector3<f64>> = p.iter().map(|q| q.lidar_m).collect();
        let m: Vec<Vector2<f64>> = p.iter().map(|q| q.image_normalised).collect();
        let e = epnp(&w, &m).unwrap();
        let dr = so3::angle_between(&e.rotation.to_rotation_matrix(), &t.rotation.to_rotation_matrix());
        assert!(dr.to_degrees() < 1.0, "{}", dr.to_degrees());
    }

    #[test]
    fn refusals() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let cam = Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap();
        let cfg = ExtrinsicConfig::default();
        let p = pairs(3, &mut rng, 0.3, 0.001);
        assert!(matches!(
            solve_extrinsic(&p, &cam, &cfg, &mut rng),
            Err(SphereError::NotEnoughScenes { min: 4, got: 3 })
        ));
        let mut p = pairs(6, &mut rng, 0.3, 0.001);
        let base = p[0].clone();
        for q in p.iter_mut() {
            *q = base.clone();
        }
        assert!(matches!(solve_extrinsic(&p, &cam, &cfg, &mut rng), Err(SphereError::BallNeverMoves { .. })));
        let mut p = pairs(6, &mut rng, 0.3, 0.001);
        for (i, q) in p.iter_mut().enumerate() {
            q.lidar_m = Vector3::new(1.0 + 0.3 * i as f64, 0.0, 0.0);
        }
        assert!(matches!(solve_extrinsic(&p, &cam, &cfg, &mut rng), Err(SphereError::CollinearScenes { .. })));
    }
}
