//! Joint registration of many point sets to one Gaussian mixture (JRMPC, Evangelidis & Horaud),
//! with the fixes of the spec (section B.10): the initial variance is matched to the expected
//! misregistration instead of the bounding box, the centres come from the data (a voxel grid of
//! all views), an optional translation-only M-step serves as a coarse stage, and a refinement
//! stage replaces the isotropic components by surface-aligned ones: surfels (robust local plane
//! fits of the aligned union, planar voxels only) and a robust point-to-plane M-step per view.
//! The point-to-plane step has no tangential pull, so a registration started at the truth stays
//! there (the isotropic EM alone drifts by ~1 degree on sparse partial views; the test
//! `registration_started_at_truth_does_not_drift` checks both).
//!
//! Each view `j` gets `model_from_world_j` (R_j, t_j) mapping its world-frame cloud into the
//! common frame. The gauge (a transform common to all views) is fixed by holding the mean
//! correction at identity (rotation about the centroid of all points).
//!
//! E-step (isotropic), for point `i` of view `j` and component `k`:
//! `a_ijk = p_k Q_k^(3/2) exp(-Q_k |d|^2 / 2) / (sum_k' (...) + beta)`, `d = R_j v_ij + t_j - x_k`,
//! `beta` the uniform outlier class (`gamma/(1+gamma) (2 pi)^(3/2) / volume`).
//! M-step (isotropic): weighted Procrustes per view (or the weighted mean shift); `x_k`, `Q_k`,
//! `p_k` as in JRMPC.
//! Refinement: each point goes to the surfel `k` minimising
//! `(n_k.d)^2/sigma_n,k^2 + |d_tangential|^2/spacing^2` and, if `|n_k.d| < 3 max(sigma_n,k, huber)`,
//! contributes `huber(n_k . (R_j v_ij + t_j - x_k)) / sigma_n,k^2`; Gauss-Newton per view.

use crate::Error;
use crate::mathx::{Grid, iso_from_vec, vec_from_iso, voxel_downsample};
use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// Minimum points per view for a registration.
pub const MIN_POINTS_PER_VIEW: usize = 10;
/// Responsibilities below this are skipped in the accumulators.
const MIN_RESPONSIBILITY: f64 = 1e-8;
/// Point-to-plane pairs farther than this many plane sigmas (or Huber widths) are ignored.
pub(crate) const PLANE_GATE_SIGMAS: f64 = 3.0;
/// Fewest points for a surfel's plane fit.
const MIN_SURFEL_POINTS: usize = 6;
/// Share of a surfel's neighbourhood that must lie on its plane.
const SURFEL_INLIER_FRACTION: f64 = 0.8;
/// Levenberg damping of the per-view point-to-plane step, relative to the mean Hessian
/// diagonal: a ridge that keeps views seeing fewer than three plane directions from sliding.
const VIEW_STEP_DAMPING: f64 = 1e-3;

/// Settings of the joint registration.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationConfig {
    /// Initial component standard deviation (m): the expected misregistration.
    pub sigma0_m: f64,
    /// Voxel size (m) used to place the initial centres on the data.
    pub centre_spacing_m: f64,
    /// Most mixture components; the spacing grows until the count fits.
    pub max_centres: usize,
    /// Outlier-class weight gamma (JRMPC).
    pub outlier_ratio: f64,
    /// Iterations of the isotropic EM.
    pub iterations_isotropic: usize,
    /// Iterations of the anisotropic / point-to-plane refinement.
    pub iterations_refine: usize,
    /// Smallest component standard deviation (m), e.g. the range noise.
    pub sigma_floor_m: f64,
    /// A component is planar when its smallest / middle eigenvalue is below this.
    pub planarity_ratio: f64,
    /// Huber threshold of the point-to-plane residual (m).
    pub huber_m: f64,
    /// Update the mixing weights (JRMPC `updatePriors`).
    pub update_priors: bool,
    /// The isotropic EM moves views by translation only (a coarse stage: at a distant target an
    /// extrinsic rotation error shows mostly as a shift of the view).
    pub translation_only: bool,
    /// Most points per view used by this registration (evenly strided); coarse rounds need few.
    pub max_points_per_view: usize,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        Self {
            sigma0_m: 0.1,
            centre_spacing_m: 0.1,
            max_centres: 800,
            outlier_ratio: 0.1,
            iterations_isotropic: 30,
            iterations_refine: 20,
            sigma_floor_m: 0.005,
            planarity_ratio: 0.2,
            huber_m: 0.05,
            update_priors: true,
            translation_only: false,
            max_points_per_view: usize::MAX,
        }
    }
}

/// Result of a joint registration.
#[derive(Debug, Clone)]
pub struct Registration {
    /// Per view: maps the view's world-frame cloud into the mixture frame.
    pub model_from_world: Vec<Isometry3<f64>>,
    /// Component means (mixture frame).
    pub centres: Vec<Vector3<f64>>,
    /// Component covariances (mixture frame).
    pub covariances: Vec<Matrix3<f64>>,
    /// Per view RMS point-to-plane residual after registration (m).
    pub view_rms_m: Vec<f64>,
    /// EM iterations run.
    pub iterations: usize,
}

/// Per (view, component) sufficient statistics in the view's own (untransformed) coordinates.
#[derive(Clone, Copy)]
struct Acc {
    lam: f64,
    s1: Vector3<f64>,
    s3: Matrix3<f64>,
}

impl Acc {
    fn zero() -> Self {
        Self { lam: 0.0, s1: Vector3::zeros(), s3: Matrix3::zeros() }
    }
}

struct Mixture {
    x: Vec<Vector3<f64>>,
    cov: Vec<Matrix3<f64>>,
    prec: Vec<Matrix3<f64>>,
    /// p_k |L_k|^(1/2)
    norm: Vec<f64>,
    pk: Vec<f64>,
}

impl Mixture {
    /// Isotropic precisions from the mean eigenvalue of each component's scatter.
    fn refresh(&mut self, cfg: &RegistrationConfig) {
        let k = self.x.len();
        self.prec.resize(k, Matrix3::identity());
        self.norm.resize(k, 0.0);
        let smax2 = cfg.sigma0_m * cfg.sigma0_m;
        for i in 0..k {
            let s2 = (self.cov[i].trace() / 3.0).clamp(cfg.sigma_floor_m.powi(2), smax2);
            self.prec[i] = Matrix3::identity() / s2;
            self.norm[i] = self.pk[i] / s2.powf(1.5);
        }
    }
}

fn transform_pts(t: &Isometry3<f64>, v: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    v.iter().map(|p| t.transform_point(&(*p).into()).coords).collect()
}

/// Responsibilities of one point: (component, a) pairs with a >= MIN_RESPONSIBILITY.
fn responsibilities(
    p: &Vector3<f64>,
    mix: &Mixture,
    grid: &Grid,
    cutoff2: f64,
    beta: f64,
    out: &mut Vec<(usize, f64)>,
) {
    out.clear();
    let mut total = 0.0;
    grid.for_each_near(p, |k| {
        let d = p - mix.x[k];
        let d2 = d.norm_squared();
        if d2 > cutoff2 {
            return;
        }
        let m = (d.transpose() * mix.prec[k] * d)[(0, 0)];
        let a = mix.norm[k] * (-0.5 * m).exp();
        if a > 0.0 {
            total += a;
            out.push((k, a));
        }
    });
    let den = total + beta;
    out.retain_mut(|(_, a)| {
        *a /= den;
        *a >= MIN_RESPONSIBILITY
    });
}

/// Translation-only M-step: the weighted mean offset between the view and the centres.
fn shift_only(acc: &[Acc], mix: &Mixture) -> Option<Isometry3<f64>> {
    let mut sw = 0.0;
    let mut d = Vector3::zeros();
    for (k, a) in acc.iter().enumerate() {
        if a.lam <= 0.0 {
            continue;
        }
        let q = mix.prec[k][(0, 0)];
        sw += a.lam * q;
        d += q * (a.lam * mix.x[k] - a.s1);
    }
    (sw > 0.0).then(|| Isometry3::translation(d.x / sw, d.y / sw, d.z / sw))
}

/// Weighted Procrustes (JRMPC rigid M-step) from per-component statistics of one view.
fn procrustes(acc: &[Acc], mix: &Mixture) -> Option<Isometry3<f64>> {
    let mut sw = 0.0;
    let mut mv = Vector3::zeros();
    let mut mx = Vector3::zeros();
    let mut p = Matrix3::zeros();
    for (k, a) in acc.iter().enumerate() {
        if a.lam <= 0.0 {
            continue;
        }
        let q = mix.prec[k][(0, 0)];
        let w = a.lam * q;
        sw += w;
        let wk = a.s1 * q;
        mv += wk;
        mx += w * mix.x[k];
        p += mix.x[k] * wk.transpose();
    }
    if sw <= 0.0 {
        return None;
    }
    let p = p - mx * mv.transpose() / sw;
    let svd = p.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = (mx - r * mv) / sw;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}

/// A planar surface element of the refinement model.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Surfel {
    pub(crate) x: Vector3<f64>,
    pub(crate) n: Vector3<f64>,
    pub(crate) sigma_n: f64,
}

/// Surface model from the aligned union: voxel centroids at `spacing`, each with a robust
/// plane fit of the points within `spacing` (fit, drop points off the plane, refit). Voxels
/// that are not planar (edges, corners) are left out.
pub(crate) fn build_surfels(union: &[Vector3<f64>], spacing: f64, cfg: &RegistrationConfig) -> Vec<Surfel> {
    let centres = voxel_downsample(union, spacing);
    let grid = Grid::new(union, spacing);
    let r2 = spacing * spacing;
    // Independent per centre: threads over centres, results in centre order.
    let fitted = crate::mathx::par_map(&centres, |_, c| {
        let mut nb = Vec::new();
        grid.for_each_near(c, |j| {
            if (union[j] - c).norm_squared() <= r2 {
                nb.push(union[j]);
            }
        });
        let (mut x, mut n, mut ev) = crate::mathx::local_plane(&nb)?;
        let mut n_inl = nb.len();
        for _ in 0..3 {
            let gate = (2.0 * ev[0].sqrt()).max(2.0 * cfg.sigma_floor_m);
            let inl: Vec<Vector3<f64>> = nb.iter().filter(|p| n.dot(&(*p - x)).abs() <= gate).copied().collect();
            n_inl = inl.len();
            let Some(fit) = crate::mathx::local_plane(&inl) else { break };
            (x, n, ev) = fit;
        }
        // Planar and not a mixture of faces: most of the neighbourhood on the plane.
        let on_plane = n_inl as f64 >= SURFEL_INLIER_FRACTION * nb.len() as f64;
        (n_inl >= MIN_SURFEL_POINTS && on_plane && ev[0] < cfg.planarity_ratio * ev[1]).then(|| Surfel {
            x,
            n,
            sigma_n: ev[0].sqrt().max(cfg.sigma_floor_m),
        })
    });
    fitted.into_iter().flatten().collect()
}

/// Robust point-to-plane Gauss-Newton steps of one view against the surfels. Each point goes
/// to its best surfel by the anisotropic (surface-aligned) Mahalanobis distance, and only if
/// it lies on that surfel's plane: points of an adjacent face near an edge would otherwise pull
/// the view. There is no tangential term, so a view at the truth has zero gradient.
fn point_to_plane(
    v: &[Vector3<f64>],
    surfels: &[Surfel],
    grid: &Grid,
    tangential_sigma_m: f64,
    t0: &Isometry3<f64>,
    huber_m: f64,
) -> (Isometry3<f64>, f64) {
    let mut t = *t0;
    let c = v.iter().sum::<Vector3<f64>>() / v.len().max(1) as f64;
    let mut rms = f64::NAN;
    let st2 = tangential_sigma_m * tangential_sigma_m;
    for _ in 0..3 {
        let cw = t.transform_point(&c.into()).coords;
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let (mut sr2, mut cnt) = (0.0, 0usize);
        for p in v {
            let q = t.transform_point(&(*p).into()).coords;
            let mut best: Option<(f64, usize)> = None;
            grid.for_each_near(&q, |k| {
                let s = &surfels[k];
                let d = q - s.x;
                let dn = s.n.dot(&d);
                let dt2 = d.norm_squared() - dn * dn;
                let m = dn * dn / (s.sigma_n * s.sigma_n) + dt2 / st2;
                if best.is_none_or(|(bm, _)| m < bm) {
                    best = Some((m, k));
                }
            });
            let Some((_, k)) = best else { continue };
            let s = &surfels[k];
            let r = s.n.dot(&(q - s.x));
            if r.abs() > PLANE_GATE_SIGMAS * s.sigma_n.max(huber_m) {
                continue;
            }
            let hub = if r.abs() <= huber_m { 1.0 } else { huber_m / r.abs() };
            let w = hub / (s.sigma_n * s.sigma_n);
            let jr = (q - cw).cross(&s.n);
            let j = Vector6::new(s.n.x, s.n.y, s.n.z, jr.x, jr.y, jr.z);
            h += w * j * j.transpose();
            g += w * r * j;
            sr2 += r * r;
            cnt += 1;
        }
        if cnt > 0 {
            rms = (sr2 / cnt as f64).sqrt();
        }
        if cnt < 6 {
            break;
        }
        // Small Levenberg damping keeps a view that sees fewer than three plane directions
        // from sliding along them.
        let damp = VIEW_STEP_DAMPING * h.trace().max(1e-12) / 6.0;
        let Some(dx) = (h + Matrix6::identity() * damp).cholesky().map(|ch| ch.solve(&(-g))) else {
            break;
        };
        let rot = UnitQuaternion::from_scaled_axis(Vector3::new(dx[3], dx[4], dx[5]));
        let about = Isometry3::from_parts(Translation3::from(cw), UnitQuaternion::identity());
        let step = Isometry3::from_parts(Translation3::new(dx[0], dx[1], dx[2]), UnitQuaternion::identity())
            * about
            * Isometry3::from_parts(Translation3::identity(), rot)
            * about.inverse();
        t = step * t;
        if dx.norm() < 1e-10 {
            break;
        }
    }
    (t, rms)
}

/// Registers all views jointly to one mixture. `views` are world-frame clouds (at least
/// [`MIN_POINTS_PER_VIEW`] points each). `start` are optional initial `model_from_world`.
pub fn register(
    views: &[Vec<Vector3<f64>>],
    start: Option<&[Isometry3<f64>]>,
    cfg: &RegistrationConfig,
) -> Result<Registration, Error> {
    for (j, v) in views.iter().enumerate() {
        if v.len() < MIN_POINTS_PER_VIEW {
            return Err(Error::TooFewPoints { view: j, min: MIN_POINTS_PER_VIEW, got: v.len() });
        }
    }
    let thinned: Vec<Vec<Vector3<f64>>>;
    let views: &[Vec<Vector3<f64>>] = if views.iter().any(|v| v.len() > cfg.max_points_per_view) {
        let cap = cfg.max_points_per_view.max(MIN_POINTS_PER_VIEW);
        thinned = views.iter().map(|v| v.iter().step_by(v.len().div_ceil(cap).max(1)).copied().collect()).collect();
        &thinned
    } else {
        views
    };
    let m = views.len();
    let mut tr: Vec<Isometry3<f64>> = match start {
        Some(s) if s.len() == m => s.to_vec(),
        Some(s) => {
            return Err(Error::LengthMismatch { what: "registration start transforms", got: s.len(), expected: m });
        }
        None => vec![Isometry3::identity(); m],
    };
    let all: Vec<Vector3<f64>> = views.iter().zip(&tr).flat_map(|(v, t)| transform_pts(t, v)).collect();
    let centroid = all.iter().sum::<Vector3<f64>>() / all.len().max(1) as f64;
    // A broad initial mixture does not need fine centres (and would cost K x N exponentials).
    let mut spacing = cfg.centre_spacing_m.max(cfg.sigma0_m / 2.0);
    let mut x = voxel_downsample(&all, spacing);
    while x.len() > cfg.max_centres.max(1) {
        spacing *= 1.2;
        x = voxel_downsample(&all, spacing);
    }
    let k = x.len();
    let (mut lo, mut hi) = (all[0], all[0]);
    for p in &all {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let volume = ((hi - lo).map(|e| e.max(0.1))).product().max(1.0);
    let gamma = cfg.outlier_ratio;
    let beta = gamma / (1.0 + gamma) * (2.0 * std::f64::consts::PI).powf(1.5) / volume;
    let mut mix = Mixture {
        x,
        cov: vec![Matrix3::identity() * cfg.sigma0_m.powi(2); k],
        prec: Vec::new(),
        norm: Vec::new(),
        pk: vec![1.0 / (k as f64 * (1.0 + gamma)); k],
    };
    for _ in 0..cfg.iterations_isotropic {
        mix.refresh(cfg);
        // Beyond 3 of the largest current sigmas a component's weight is below 1 %.
        let smax = mix.prec.iter().map(|q| 1.0 / q[(0, 0)].sqrt()).fold(cfg.sigma_floor_m, f64::max);
        let cutoff = 3.0 * smax.min(cfg.sigma0_m);
        let grid = Grid::new(&mix.x, cutoff);
        let mut glob = vec![Acc::zero(); k];
        // E-step and per-view M-step: independent per view given the mixture (threads over
        // views); the mixture statistics are then summed in view order.
        let per_view: Vec<(Vec<Acc>, Isometry3<f64>)> = crate::mathx::par_map(views, |j, v| {
            let mut resp_buf = Vec::new();
            let tv = transform_pts(&tr[j], v);
            let mut acc = vec![Acc::zero(); k];
            for (p, q) in v.iter().zip(&tv) {
                responsibilities(q, &mix, &grid, cutoff * cutoff, beta, &mut resp_buf);
                for &(kk, a) in &resp_buf {
                    let e = &mut acc[kk];
                    e.lam += a;
                    e.s1 += a * p;
                    e.s3 += a * p * p.transpose();
                }
            }
            let new_t = if cfg.translation_only {
                shift_only(&acc, &mix).unwrap_or(tr[j])
            } else {
                procrustes(&acc, &mix).unwrap_or(tr[j])
            };
            (acc, new_t)
        });
        for (j, (acc, new_t)) in per_view.into_iter().enumerate() {
            tr[j] = new_t;
            let r = new_t.rotation.to_rotation_matrix().into_inner();
            let t = new_t.translation.vector;
            for (g, a) in glob.iter_mut().zip(&acc) {
                if a.lam <= 0.0 {
                    continue;
                }
                // Statistics of the transformed points R v + t.
                let s1 = r * a.s1;
                g.lam += a.lam;
                g.s1 += s1 + a.lam * t;
                g.s3 += r * a.s3 * r.transpose() + s1 * t.transpose() + t * s1.transpose() + a.lam * t * t.transpose();
            }
        }
        let lam_total: f64 = glob.iter().map(|g| g.lam).sum();
        for (kk, g) in glob.iter().enumerate() {
            if g.lam < 1e-6 {
                continue;
            }
            let xk = g.s1 / g.lam;
            let cov = g.s3 / g.lam - xk * xk.transpose();
            mix.x[kk] = xk;
            mix.cov[kk] = (cov + cov.transpose()) * 0.5;
            if cfg.update_priors && lam_total > 0.0 {
                mix.pk[kk] = g.lam / ((1.0 + gamma) * lam_total);
            }
        }
        fix_gauge(&mut tr, &mut mix.x, &centroid);
    }
    // Refinement against a surface model rebuilt from the aligned union every iteration.
    let mut view_rms_m = vec![f64::NAN; m];
    let mut surfels = Vec::new();
    for _ in 0..cfg.iterations_refine {
        let union: Vec<Vector3<f64>> = views.iter().zip(&tr).flat_map(|(v, t)| transform_pts(t, v)).collect();
        surfels = build_surfels(&union, cfg.centre_spacing_m, cfg);
        if surfels.is_empty() {
            break;
        }
        let sx: Vec<Vector3<f64>> = surfels.iter().map(|s| s.x).collect();
        let grid = Grid::new(&sx, cfg.centre_spacing_m);
        let moved = crate::mathx::par_map(views, |j, v| {
            point_to_plane(v, &surfels, &grid, cfg.centre_spacing_m, &tr[j], cfg.huber_m)
        });
        for (j, (t, rms)) in moved.into_iter().enumerate() {
            tr[j] = t;
            view_rms_m[j] = rms;
        }
        let mut xs = sx;
        fix_gauge(&mut tr, &mut xs, &centroid);
    }
    let (centres, covariances) = if surfels.is_empty() {
        (mix.x, mix.cov)
    } else {
        let union: Vec<Vector3<f64>> = views.iter().zip(&tr).flat_map(|(v, t)| transform_pts(t, v)).collect();
        let sf = build_surfels(&union, cfg.centre_spacing_m, cfg);
        let cov = sf
            .iter()
            .map(|s| {
                let nn = s.n * s.n.transpose();
                nn * s.sigma_n.powi(2) + (Matrix3::identity() - nn) * cfg.centre_spacing_m.powi(2)
            })
            .collect();
        (sf.iter().map(|s| s.x).collect(), cov)
    };
    Ok(Registration {
        model_from_world: tr,
        centres,
        covariances,
        view_rms_m,
        iterations: cfg.iterations_isotropic + cfg.iterations_refine,
    })
}

/// Holds the mean correction (rotation about `c`, translation) at identity.
fn fix_gauge(tr: &mut [Isometry3<f64>], xs: &mut [Vector3<f64>], c: &Vector3<f64>) {
    if tr.is_empty() {
        return;
    }
    let about = Isometry3::from_parts(Translation3::from(*c), UnitQuaternion::identity());
    let mut mean = Vector6::zeros();
    for t in tr.iter() {
        mean += vec_from_iso(&(about.inverse() * t * about));
    }
    mean /= tr.len() as f64;
    let g = about * iso_from_vec(&mean) * about.inverse();
    let gi = g.inverse();
    for t in tr.iter_mut() {
        *t = gi * *t;
    }
    for x in xs.iter_mut() {
        *x = gi.transform_point(&(*x).into()).coords;
    }
}
