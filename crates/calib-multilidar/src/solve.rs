//! Two-stage solve for the extrinsic errors from registered sweeps (spec B.5/B.6), with the
//! observability analysis of the actual trajectory.
//!
//! For view `j` of sensor `s(j)` with vehicle pose `T_e,j` (world_from_vehicle) and registration
//! `T_R,j` (model_from_world), and a candidate extrinsic error `E_s` (vehicle frame,
//! `E_s = T_s^0 (T_s)^-1`), the "global" transform is `T_g,j = T_R,j T_e,j E_s(j) T_e,j^-1`. At the
//! true errors every `T_g,j` equals one common gauge. The residual of a pair `(i, j)` is the
//! discrepancy of the 8 corners `c` of the target's oriented bounding box:
//! `r_ij = [T_g,i^-1 c - T_g,j^-1 c]_c` (24 values, m), with a Huber loss on `|r_ij|` whose scale
//! follows the median pair discrepancy. All `M(M-1)/2` pairs are used; the normal equations are
//! assembled through the graph Laplacian of the pair weights, so the cost is `O(M^2)` matrix
//! work, not a loop over pairs.
//!
//! Parameters: the common error `D` (6, `E_ref = D`) and per other sensor a relative error
//! `C_s` with `E_s = C_s^-1 D`. Rotations are scaled by the lever `L` (median vehicle-target
//! distance) so all parameters are in metres at the target. Stage 1 solves `D` and all `C_s`;
//! stage 2 re-solves `D` with `C_s` held. Both are Levenberg-Marquardt with bounds, restricted
//! to the observable subspace: the eigen-directions of the Gauss-Newton Hessian at the start
//! whose predicted standard deviation `sigma_v sqrt(M / lambda)` exceeds
//! `max_observable_std_m` are held at their prior (zero correction) and reported.

use crate::Error;
use crate::mathx::{iso_from_vec, vec_from_iso};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, SymmetricEigen, Vector3, Vector6};

/// Axis names of the 6 components of a vehicle-frame error, in parameter order.
pub const AXIS_NAMES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
const CORNERS: usize = 8;
const RES_PER_VIEW: usize = CORNERS * 3;
/// Central-difference step (m, scaled units).
const DIFF_STEP: f64 = 1e-6;

/// One registered view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewInput {
    /// Sensor index.
    pub sensor: usize,
    /// Vehicle pose used to build the view's world cloud.
    pub world_from_vehicle: Isometry3<f64>,
    /// Registration of the view (maps its world cloud into the model frame).
    pub model_from_world: Isometry3<f64>,
}

/// Settings of the two-stage solve.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveConfig {
    /// Bound on every rotation component of a correction (rad).
    pub max_rotation_rad: f64,
    /// Bound on every translation component of a correction (m).
    pub max_translation_m: f64,
    /// Huber scale = this factor times the median pair discrepancy.
    pub huber_factor: f64,
    /// Levenberg-Marquardt iterations per stage.
    pub max_iterations: usize,
    /// Expected per-view corner noise after registration (m), for the observability test.
    pub registration_noise_m: f64,
    /// A direction whose predicted standard deviation (m at the target) exceeds this is
    /// unobservable and held at its prior.
    pub max_observable_std_m: f64,
    /// Run stage 1 (relative errors and the common error together). Off: the relative errors
    /// are held at zero correction and only stage 2 runs.
    pub solve_relative: bool,
}

impl Default for SolveConfig {
    fn default() -> Self {
        Self {
            max_rotation_rad: 10f64.to_radians(),
            max_translation_m: 0.5,
            huber_factor: 2.0,
            max_iterations: 60,
            registration_noise_m: 0.01,
            max_observable_std_m: 0.05,
            solve_relative: true,
        }
    }
}

/// Result of the solve.
#[derive(Debug, Clone)]
pub struct SolveOutput {
    /// Corrected `vehicle_from_lidar` per sensor (inactive sensors keep their initial value).
    pub vehicle_from_lidar: Vec<Isometry3<f64>>,
    /// Covariance of each sensor's extrinsic, left perturbation `[t (m), rotation vector (rad)]`
    /// in the vehicle frame; unobservable axes carry the prior variance.
    pub covariance: Vec<Matrix6<f64>>,
    /// Covariance of `ref_from_lidar_s` (sensor-to-sensor), same chart; zero for the reference.
    pub relative_covariance: Vec<Matrix6<f64>>,
    /// Which sensors had views.
    pub active: Vec<bool>,
    /// Reference sensor (the first active one).
    pub reference: usize,
    /// Common (sensor-to-vehicle) axes the data determine: x, y, z, roll, pitch, yaw.
    pub common_observable: [bool; 6],
    /// Per sensor, relative (sensor-to-sensor) axes the data determine.
    pub relative_observable: Vec<[bool; 6]>,
    /// RMS corner discrepancy over all pairs before (m).
    pub rms_initial_m: f64,
    /// RMS corner discrepancy over all pairs after (m).
    pub rms_final_m: f64,
    /// Iterations of stage 1 and stage 2.
    pub iterations: [usize; 2],
    /// Whether both stages stopped on a small step or cost change (not the iteration cap).
    pub converged: bool,
    /// Lever used to scale rotations (m).
    pub lever_m: f64,
    /// Factor applied to the covariance for correlated consecutive views
    /// ([`correlation_inflation`]).
    pub covariance_inflation: f64,
}

struct Problem<'a> {
    views: &'a [ViewInput],
    corners: [Vector3<f64>; CORNERS],
    lever: f64,
    /// Parameter block of each sensor's relative error (None: reference or inactive).
    rel_block: Vec<Option<usize>>,
    n: usize,
}

impl Problem<'_> {
    fn errors(&self, x: &DVector<f64>) -> Vec<Isometry3<f64>> {
        let block = |o: usize| {
            let v = Vector6::new(
                x[o],
                x[o + 1],
                x[o + 2],
                x[o + 3] / self.lever,
                x[o + 4] / self.lever,
                x[o + 5] / self.lever,
            );
            iso_from_vec(&v)
        };
        let d = block(0);
        self.rel_block
            .iter()
            .map(|b| match b {
                Some(o) => block(*o).inverse() * d,
                None => d,
            })
            .collect()
    }

    fn view_res(&self, v: &ViewInput, e: &Isometry3<f64>) -> [f64; RES_PER_VIEW] {
        let g = v.model_from_world * v.world_from_vehicle * e * v.world_from_vehicle.inverse();
        let a = g.inverse();
        let mut out = [0.0; RES_PER_VIEW];
        for (c, p) in self.corners.iter().enumerate() {
            let q = a.transform_point(&(*p).into());
            out[3 * c] = q.x;
            out[3 * c + 1] = q.y;
            out[3 * c + 2] = q.z;
        }
        out
    }

    /// Per-view residual blocks (M x 24).
    fn y(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let e = self.errors(x);
        let mut y = DMatrix::zeros(self.views.len(), RES_PER_VIEW);
        for (j, v) in self.views.iter().enumerate() {
            let r = self.view_res(v, &e[v.sensor]);
            for c in 0..RES_PER_VIEW {
                y[(j, c)] = r[c];
            }
        }
        y
    }

    /// Per-view Jacobians, stacked as M x (24 n): row j, column c*n + p.
    fn jac(&self, x: &DVector<f64>, active: &[usize]) -> DMatrix<f64> {
        let m = self.views.len();
        let mut j = DMatrix::zeros(m, RES_PER_VIEW * self.n);
        for &p in active {
            let mut xp = x.clone();
            xp[p] += DIFF_STEP;
            let mut xm = x.clone();
            xm[p] -= DIFF_STEP;
            let (ep, em) = (self.errors(&xp), self.errors(&xm));
            for (vi, v) in self.views.iter().enumerate() {
                let affected = p < 6 || self.rel_block[v.sensor].is_some_and(|o| p >= o && p < o + 6);
                if !affected {
                    continue;
                }
                let rp = self.view_res(v, &ep[v.sensor]);
                let rm = self.view_res(v, &em[v.sensor]);
                for c in 0..RES_PER_VIEW {
                    j[(vi, c * self.n + p)] = (rp[c] - rm[c]) / (2.0 * DIFF_STEP);
                }
            }
        }
        j
    }
}

/// Pair discrepancies |y_i - y_j| (M x M, symmetric).
fn pair_norms(y: &DMatrix<f64>) -> DMatrix<f64> {
    let m = y.nrows();
    let mut s = DMatrix::zeros(m, m);
    for i in 0..m {
        for j in (i + 1)..m {
            let mut acc = 0.0;
            for c in 0..y.ncols() {
                let d = y[(i, c)] - y[(j, c)];
                acc += d * d;
            }
            let v = acc.sqrt();
            s[(i, j)] = v;
            s[(j, i)] = v;
        }
    }
    s
}

fn upper_median(s: &DMatrix<f64>) -> f64 {
    let m = s.nrows();
    let mut v = Vec::with_capacity(m * (m.saturating_sub(1)) / 2);
    for i in 0..m {
        for j in (i + 1)..m {
            v.push(s[(i, j)]);
        }
    }
    crate::mathx::median(&v)
}

/// Huber cost and IRLS weights of the pair norms with scale `delta`.
fn huber(s: &DMatrix<f64>, delta: f64) -> (f64, DMatrix<f64>) {
    let m = s.nrows();
    let mut w = DMatrix::zeros(m, m);
    let mut f = 0.0;
    for i in 0..m {
        for j in (i + 1)..m {
            let v = s[(i, j)];
            let (c, wi) = if v <= delta { (0.5 * v * v, 1.0) } else { (delta * v - 0.5 * delta * delta, delta / v) };
            f += c;
            w[(i, j)] = wi;
            w[(j, i)] = wi;
        }
    }
    (f, w)
}

/// Gauss-Newton normal equations `H`, gradient `g` of `1/2 sum_{i<j} w_ij |y_i - y_j|^2`.
fn normal_equations(y: &DMatrix<f64>, jac: &DMatrix<f64>, w: &DMatrix<f64>, n: usize) -> (DMatrix<f64>, DVector<f64>) {
    let m = y.nrows();
    let d = DVector::from_iterator(m, (0..m).map(|i| w.row(i).sum()));
    let mut lap = -w.clone();
    for i in 0..m {
        lap[(i, i)] += d[i];
    }
    let ly = &lap * y; // M x 24
    let lj = &lap * jac; // M x 24n
    let mut h = DMatrix::zeros(n, n);
    let mut g = DVector::zeros(n);
    for i in 0..m {
        for c in 0..RES_PER_VIEW {
            let ji = jac.view((i, c * n), (1, n));
            let li = lj.view((i, c * n), (1, n));
            h += ji.transpose() * li;
            g += ji.transpose() * ly[(i, c)];
        }
    }
    ((&h + h.transpose()) * 0.5, g)
}

/// Observable subspace: eigenvectors of `h` (n x n) with predicted std <= limit.
fn observable_basis(h: &DMatrix<f64>, m: usize, cfg: &SolveConfig) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = h.nrows();
    let e = SymmetricEigen::new(h.clone());
    let lmax = e.eigenvalues.iter().copied().fold(0.0, f64::max);
    let mut keep = Vec::new();
    let mut drop = Vec::new();
    for i in 0..n {
        let l = e.eigenvalues[i];
        let std =
            if l > 1e-12 * lmax && l > 0.0 { cfg.registration_noise_m * (m as f64 / l).sqrt() } else { f64::INFINITY };
        if std <= cfg.max_observable_std_m {
            keep.push(e.eigenvectors.column(i).into_owned());
        } else {
            drop.push(e.eigenvectors.column(i).into_owned());
        }
    }
    let mk = |v: &[DVector<f64>]| {
        if v.is_empty() { DMatrix::zeros(n, 0) } else { DMatrix::from_columns(v) }
    };
    (mk(&keep), mk(&drop))
}

fn axis_flags(null: &DMatrix<f64>, offset: usize) -> [bool; 6] {
    let mut f = [true; 6];
    for (a, flag) in f.iter_mut().enumerate() {
        let row = null.row(offset + a);
        *flag = row.norm_squared() <= 0.5;
    }
    f
}

struct StageResult {
    x: DVector<f64>,
    iterations: usize,
    converged: bool,
}

fn clamp_params(x: &mut DVector<f64>, lever: f64, cfg: &SolveConfig) {
    for i in 0..x.len() {
        let b = if i % 6 < 3 { cfg.max_translation_m } else { cfg.max_rotation_rad * lever };
        x[i] = x[i].clamp(-b, b);
    }
}

/// Levenberg-Marquardt over `x0 + B z` for the parameters in `free`.
fn lm_stage(
    pb: &Problem<'_>,
    x0: &DVector<f64>,
    basis: &DMatrix<f64>,
    free: &[usize],
    cfg: &SolveConfig,
) -> StageResult {
    let mut x = x0.clone();
    if basis.ncols() == 0 {
        return StageResult { x, iterations: 0, converged: true };
    }
    let mut mu = 1e-3;
    let mut converged = false;
    let mut it = 0;
    while it < cfg.max_iterations {
        it += 1;
        let y = pb.y(&x);
        let s = pair_norms(&y);
        let delta = (cfg.huber_factor * upper_median(&s)).max(1e-6);
        let (f, w) = huber(&s, delta);
        let j = pb.jac(&x, free);
        let (h, g) = normal_equations(&y, &j, &w, pb.n);
        let hr = basis.transpose() * &h * basis;
        let gr = basis.transpose() * &g;
        let mut accepted = false;
        for _ in 0..12 {
            let mut a = hr.clone();
            for i in 0..a.nrows() {
                a[(i, i)] += mu * hr[(i, i)].max(1e-12);
            }
            let Some(dz) = a.cholesky().map(|c| c.solve(&(-&gr))) else {
                mu *= 10.0;
                continue;
            };
            let mut xn = &x + basis * &dz;
            clamp_params(&mut xn, pb.lever, cfg);
            let (fnew, _) = huber(&pair_norms(&pb.y(&xn)), delta);
            if fnew < f {
                let step = (&xn - &x).norm();
                x = xn;
                mu = (mu * 0.3).max(1e-9);
                accepted = true;
                if step < 1e-7 || (f - fnew) < 1e-10 * f {
                    converged = true;
                }
                break;
            }
            mu *= 5.0;
        }
        if !accepted || converged {
            converged = true;
            break;
        }
    }
    StageResult { x, iterations: it, converged }
}

/// Oriented-bounding-box corners of a point set (principal axes).
pub fn obb_corners(pts: &[Vector3<f64>]) -> [Vector3<f64>; CORNERS] {
    let n = pts.len().max(1) as f64;
    let c = pts.iter().sum::<Vector3<f64>>() / n;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in pts {
        let d = p - c;
        cov += d * d.transpose();
    }
    let (_, vecs) = crate::mathx::sym_eigen_sorted(&(cov / n));
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in pts {
        let q = vecs.transpose() * (p - c);
        lo = lo.inf(&q);
        hi = hi.sup(&q);
    }
    if pts.is_empty() {
        lo = Vector3::repeat(-0.5);
        hi = Vector3::repeat(0.5);
    }
    let mut out = [Vector3::zeros(); CORNERS];
    let mut k = 0;
    for &a in &[lo.x, hi.x] {
        for &b in &[lo.y, hi.y] {
            for &d in &[lo.z, hi.z] {
                out[k] = c + vecs * Vector3::new(a, b, d);
                k += 1;
            }
        }
    }
    out
}

/// Solves for the corrected extrinsics. `initial` are the `vehicle_from_lidar` used to build the
/// world clouds; `corners` the target's box corners in the model frame; `prior_std` the prior
/// standard deviations (translation m, rotation rad) reported for unobservable axes.
pub fn solve_two_stage(
    views: &[ViewInput],
    initial: &[Isometry3<f64>],
    corners: &[Vector3<f64>; CORNERS],
    prior_std: (f64, f64),
    cfg: &SolveConfig,
) -> Result<SolveOutput, Error> {
    let ns = initial.len();
    let mut count = vec![0usize; ns];
    for v in views {
        if v.sensor >= ns {
            return Err(Error::LengthMismatch { what: "sensor index of a view", got: v.sensor, expected: ns });
        }
        count[v.sensor] += 1;
    }
    let active: Vec<bool> = count.iter().map(|&c| c > 0).collect();
    let n_active = active.iter().filter(|&&a| a).count();
    if n_active < 2 {
        return Err(Error::TooFewTargetSweeps { min: 1, got: n_active });
    }
    let reference = active.iter().position(|&a| a).unwrap_or(0);
    let mut rel_block = vec![None; ns];
    let mut n = 6;
    for s in 0..ns {
        if active[s] && s != reference {
            rel_block[s] = Some(n);
            n += 6;
        }
    }
    let centre = corners.iter().sum::<Vector3<f64>>() / CORNERS as f64;
    let dists: Vec<f64> = views.iter().map(|v| (v.world_from_vehicle.translation.vector - centre).norm()).collect();
    let lever = crate::mathx::median(&dists).max(1.0);
    let pb = Problem { views, corners: *corners, lever, rel_block: rel_block.clone(), n };
    let m = views.len();
    let all: Vec<usize> = (0..n).collect();
    let x0 = DVector::zeros(n);
    let y0 = pb.y(&x0);
    let s0 = pair_norms(&y0);
    let npairs = (m * (m - 1) / 2).max(1) as f64;
    let rms = |s: &DMatrix<f64>| (s.norm_squared() / 2.0 / npairs / CORNERS as f64).sqrt();
    let rms_initial_m = rms(&s0);
    // Observability from the trajectory: plain least-squares Hessian at the start.
    let ones = {
        let mut w = DMatrix::from_element(m, m, 1.0);
        w.fill_diagonal(0.0);
        w
    };
    let j0 = pb.jac(&x0, &all);
    let (h0, _) = normal_equations(&y0, &j0, &ones, n);
    let (basis, null) = observable_basis(&h0, m, cfg);
    let common_observable = axis_flags(&null, 0);
    let mut relative_observable = vec![[false; 6]; ns];
    for s in 0..ns {
        if let Some(o) = rel_block[s] {
            relative_observable[s] = axis_flags(&null, o);
        } else if s == reference {
            relative_observable[s] = [true; 6];
        }
    }
    let st1 = if cfg.solve_relative {
        lm_stage(&pb, &x0, &basis, &all, cfg)
    } else {
        StageResult { x: x0.clone(), iterations: 0, converged: true }
    };
    // Stage 2: the common error alone, relative errors held.
    let free_d: Vec<usize> = (0..6).collect();
    let y1 = pb.y(&st1.x);
    let j1 = pb.jac(&st1.x, &free_d);
    let (h1, _) = normal_equations(&y1, &j1, &ones, n);
    let hd = h1.view((0, 0), (6, 6)).into_owned();
    let (bd, _) = observable_basis(&hd, m, cfg);
    let mut basis2 = DMatrix::zeros(n, bd.ncols());
    basis2.view_mut((0, 0), (6, bd.ncols())).copy_from(&bd);
    let st2 = lm_stage(&pb, &st1.x, &basis2, &free_d, cfg);
    let xh = st2.x.clone();
    // Covariance on the observable subspace of stage 1 (which contains stage 2's).
    let y = pb.y(&xh);
    let s = pair_norms(&y);
    let delta = (cfg.huber_factor * upper_median(&s)).max(1e-6);
    let (_, w) = huber(&s, delta);
    let jh = pb.jac(&xh, &all);
    let (h, _) = normal_equations(&y, &jh, &w, n);
    let mut wrss = 0.0;
    for i in 0..m {
        for j in (i + 1)..m {
            wrss += w[(i, j)] * s[(i, j)].powi(2);
        }
    }
    let dof = (npairs * RES_PER_VIEW as f64 - basis.ncols() as f64).max(1.0);
    // Pair residuals share views: the naive covariance is too small by M/2 (see crate docs).
    // Consecutive views of a sensor see the same surfaces from nearly the same place and share
    // the smoothed pose error, so their residuals are correlated: with lag-1 correlation rho the
    // M views carry the information of M (1 - rho) / (1 + rho) independent ones (AR(1) effective
    // sample size), and the covariance grows by the inverse of that factor.
    let inflation = correlation_inflation(views, &y);
    let scale = wrss / dof * m as f64 / 2.0 * inflation;
    let hr = basis.transpose() * &h * &basis;
    let cov_x = match hr.clone().try_inverse() {
        Some(inv) => &basis * inv * basis.transpose() * scale,
        None => DMatrix::zeros(n, n),
    };
    let e = pb.errors(&xh);
    let vfl: Vec<Isometry3<f64>> =
        (0..ns).map(|s| if active[s] { e[s].inverse() * initial[s] } else { initial[s] }).collect();
    let prior = Matrix6::from_diagonal(&Vector6::new(
        prior_std.0.powi(2),
        prior_std.0.powi(2),
        prior_std.0.powi(2),
        prior_std.1.powi(2),
        prior_std.1.powi(2),
        prior_std.1.powi(2),
    ));
    let propagate = |f: &dyn Fn(&DVector<f64>) -> Isometry3<f64>| -> Matrix6<f64> {
        let base = f(&xh);
        let mut jm = DMatrix::zeros(6, n);
        for p in 0..n {
            let mut xp = xh.clone();
            xp[p] += DIFF_STEP;
            let mut xm = xh.clone();
            xm[p] -= DIFF_STEP;
            let dp = vec_from_iso(&(f(&xp) * base.inverse()));
            let dm = vec_from_iso(&(f(&xm) * base.inverse()));
            for r in 0..6 {
                jm[(r, p)] = (dp[r] - dm[r]) / (2.0 * DIFF_STEP);
            }
        }
        let c = &jm * &cov_x * jm.transpose();
        Matrix6::from_fn(|i, j| c[(i, j)])
    };
    let mut covariance = Vec::with_capacity(ns);
    let mut relative_covariance = Vec::with_capacity(ns);
    for s in 0..ns {
        if !active[s] {
            covariance.push(prior);
            relative_covariance.push(prior * 2.0);
            continue;
        }
        let t0 = initial[s];
        let mut c = propagate(&|x: &DVector<f64>| pb.errors(x)[s].inverse() * t0);
        for a in 0..6 {
            if !common_observable[a] || !relative_observable[s][a] {
                for k in 0..6 {
                    c[(a, k)] = 0.0;
                    c[(k, a)] = 0.0;
                }
                c[(a, a)] = prior[(a, a)];
            }
        }
        covariance.push(c);
        let tr = initial[reference];
        let mut rc = if s == reference {
            Matrix6::zeros()
        } else {
            propagate(&|x: &DVector<f64>| {
                let ee = pb.errors(x);
                (ee[reference].inverse() * tr).inverse() * (ee[s].inverse() * t0)
            })
        };
        for a in 0..6 {
            if !relative_observable[s][a] {
                rc[(a, a)] = rc[(a, a)].max(prior[(a, a)] * 2.0);
            }
        }
        relative_covariance.push(rc);
    }
    Ok(SolveOutput {
        vehicle_from_lidar: vfl,
        covariance,
        relative_covariance,
        active,
        reference,
        common_observable,
        relative_observable,
        rms_initial_m,
        rms_final_m: rms(&s),
        iterations: [st1.iterations, st2.iterations],
        converged: st1.converged && st2.converged,
        lever_m: lever,
        covariance_inflation: inflation,
    })
}

/// Largest lag-1 correlation used by [`correlation_inflation`] (caps the factor at 19).
const MAX_LAG1_CORRELATION: f64 = 0.9;

/// `(1 + rho) / (1 - rho)` for the pooled lag-1 correlation `rho` (clamped to
/// `[0, MAX_LAG1_CORRELATION]`) of the views' residual blocks about their mean, consecutive
/// views of the same sensor (views are in time order within a sensor).
pub fn correlation_inflation(views: &[ViewInput], y: &DMatrix<f64>) -> f64 {
    let m = y.nrows();
    if m < 3 {
        return 1.0;
    }
    let mean = y.row_mean();
    let (mut num, mut den) = (0.0, 0.0);
    for j in 0..m {
        let ej = y.row(j) - &mean;
        den += ej.norm_squared();
        if j + 1 < m && views[j + 1].sensor == views[j].sensor {
            num += ej.dot(&(y.row(j + 1) - &mean));
        }
    }
    if den <= 0.0 {
        return 1.0;
    }
    let rho = (num / den).clamp(0.0, MAX_LAG1_CORRELATION);
    (1.0 + rho) / (1.0 - rho)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// The covariance inflation recovers the AR(1) factor of correlated view residuals and
    /// stays near 1 for independent ones.
    #[test]
    fn correlation_inflation_matches_ar1() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let v =
            ViewInput { sensor: 0, world_from_vehicle: Isometry3::identity(), model_from_world: Isometry3::identity() };
        // Two sensors, 200 views each, residual blocks AR(1) in time within a sensor.
        let mut views = vec![v; 400];
        for w in &mut views[200..] {
            w.sensor = 1;
        }
        for (rho, want) in [(0.0, 1.0), (0.6, 4.0)] {
            let mut y = DMatrix::zeros(400, RES_PER_VIEW);
            for j in 0..400 {
                for c in 0..RES_PER_VIEW {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    let prev = if j % 200 == 0 { e / (1.0f64 - rho * rho).sqrt() } else { y[(j - 1, c)] };
                    y[(j, c)] = if j % 200 == 0 { prev } else { rho * prev + e };
                }
            }
            let f = correlation_inflation(&views, &y);
            // 400 x 24 samples: the lag-1 estimate has std ~ 1/sqrt(9600) = 0.01, i.e. about
            // 0.05 on the factor at rho = 0.6; 15 % is a loose bound.
            assert!((f - want).abs() < 0.15 * want, "rho {rho}: factor {f}, want {want}");
        }
    }
}
