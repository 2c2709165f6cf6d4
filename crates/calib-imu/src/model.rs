//! The estimator proper, on reduced static sets (spec C.1-C.5).
//!
//! Everything here works in *normalised* units: each sensor's readings are divided by a scale
//! (the median norm of its set means) so that the algebra is well conditioned whatever the
//! physical unit (tesla readings are ~5e-5). [`crate::Calibrator`] converts back.
use calib_core::lm::{self, LeastSquaresProblem};
use calib_core::so3;
use nalgebra::{
    DMatrix, DVector, Matrix2, Matrix3, Matrix4, Rotation3, SMatrix, SVector, SymmetricEigen, Vector2, Vector3, Vector4,
};

/// Reference gravity direction in the Earth frame (gauge, spec C.2).
pub(crate) const G_EARTH: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);

/// Upper-triangular entries of `K_a` in parameter order.
pub(crate) const UPPER: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

/// Earth field direction for a dip (elevation above the horizon, rad).
pub(crate) fn field_dir(dip: f64) -> Vector3<f64> {
    Vector3::new(dip.cos(), 0.0, dip.sin())
}

fn field_dir_derivative(dip: f64) -> Vector3<f64> {
    Vector3::new(-dip.sin(), 0.0, dip.cos())
}

/// Sufficient statistics of one set in working units.
#[derive(Clone, Debug)]
pub(crate) struct WorkSet {
    pub na: f64,
    pub ya: Vector3<f64>,
    pub sa: Matrix3<f64>,
    pub nm: f64,
    /// weight of the magnetometer mean residual: `nm` for exactly static sets, `1 / (1/nm +
    /// tau)` when the set means carry a model error `tau Sigma_m` (set by the noise block)
    pub nme: f64,
    pub ym: Vector3<f64>,
    pub sm: Matrix3<f64>,
}

/// One magnetometer sample whose direction is its own unknown ("free"; spec C.3 extended to
/// moving data): `y = K_m u + b_m + e`, `|u| = 1`, `e ~ N(0, Sigma_f / w)`. It constrains the
/// magnetometer ellipsoid (gains, soft and hard iron) but not the alignment or the dip, which
/// only the static sets (paired with gravity) see. Samples between the sets count fully;
/// samples inside a set give back the shape information its mean loses to the set's model
/// error: weight `1 - nme / nm` of that set (0 for a truly static set, whose mean carries it).
#[derive(Clone, Debug)]
pub(crate) struct FreeMag {
    /// reading (working units)
    pub y: Vector3<f64>,
    /// samples it stands for (1, or the stride when subsampled)
    pub count: f64,
    /// the set it lies in, if any
    pub set: Option<usize>,
    /// weight (set by the noise block)
    pub w: f64,
}

/// Smallest weight of a free sample (keeps its 2x2 normal block invertible).
const FREE_MIN_WEIGHT: f64 = 1e-9;

/// Structure imposed on the noise covariances (spec C.6 proposal).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum NoiseModel {
    /// Full 3x3 covariance (correlated axes).
    #[default]
    Full,
    /// Diagonal covariance.
    Diagonal,
    /// `sigma^2 I`.
    Isotropic,
}

/// Options of the refinement (working units).
#[derive(Clone, Debug)]
pub(crate) struct Options {
    pub fixed_dip: Option<f64>,
    /// Trusted accelerometer `(K_a, b_a)` in working units: never updated.
    pub trusted_accel: Option<(Matrix3<f64>, Vector3<f64>)>,
    pub noise_model: NoiseModel,
    pub max_sweeps: usize,
    pub sweep_rel_tol: f64,
    pub joint_lm: bool,
    /// false: stop after the initialisation (diagnostics)
    pub refine: bool,
}

/// All unknowns (working units).
#[derive(Clone, Debug)]
pub(crate) struct Params {
    pub ka: Matrix3<f64>,
    pub ba: Vector3<f64>,
    pub km: Matrix3<f64>,
    pub bm: Vector3<f64>,
    pub dip: f64,
    /// body_from_earth per set.
    pub rs: Vec<Rotation3<f64>>,
    /// calibrated unit field direction of each free magnetometer sample
    pub us: Vec<Vector3<f64>>,
}

/// Result of [`refine`].
#[derive(Clone, Debug)]
pub(crate) struct Fit {
    pub params: Params,
    pub cov_a: Matrix3<f64>,
    pub cov_m: Matrix3<f64>,
    /// log-likelihood (working units) after each block of each sweep.
    pub loglik_blocks: Vec<f64>,
    /// log-likelihood after each sweep (and a last entry after the joint LM, if run).
    pub loglik_sweeps: Vec<f64>,
    pub sweeps: usize,
    pub sweeps_converged: bool,
    pub lm_termination: Option<lm::Termination>,
    /// Covariance of the tangent parameters (layout of [`Layout`]); `None` if singular.
    pub param_cov: Option<ParamCov>,
    pub layout: Layout,
    /// Variance factor of the free magnetometer samples relative to `Sigma_m`,
    /// `tr(Sigma_m^-1 Sigma_f) / 3` (1 without any).
    pub free_kappa: f64,
}

/// Column layout of the tangent parameter vector.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    /// offset of the 6 `K_a` upper entries then 3 `b_a` (None if trusted)
    pub accel: Option<usize>,
    /// offset of 9 `K_m` entries (row-major) then 3 `b_m`
    pub mag: usize,
    /// offset of the dip (None if fixed)
    pub dip: Option<usize>,
    /// offset of the first set rotation
    pub rot: usize,
    /// offset of the first free-sample direction (2 tangent columns each)
    pub free: usize,
    pub n: usize,
}

impl Layout {
    pub fn new(opts: &Options, m: usize, n_free: usize) -> Self {
        let mut o = 0;
        let accel = if opts.trusted_accel.is_none() {
            o += 9;
            Some(0)
        } else {
            None
        };
        let mag = o;
        o += 12;
        let dip = if opts.fixed_dip.is_none() {
            o += 1;
            Some(o - 1)
        } else {
            None
        };
        let rot = o;
        let free = rot + 3 * m;
        Self { accel, mag, dip, rot, free, n: free + 2 * n_free }
    }
    /// Number of global (non-orientation) parameters.
    pub fn globals(&self) -> usize {
        self.rot
    }
}

// ----------------------------------------------------------------------------- linear algebra

/// Eigenvector of the smallest eigenvalue of `D^T D` (the null vector of `D` in the
/// least-squares sense; works for fewer rows than columns too).
fn null_vector(rows: &[DVector<f64>]) -> Option<DVector<f64>> {
    let k = rows.first()?.len();
    let mut dtd = DMatrix::<f64>::zeros(k, k);
    for r in rows {
        dtd += r * r.transpose();
    }
    let e = SymmetricEigen::new(dtd);
    let (imin, _) = e.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(e.eigenvectors.column(imin).into_owned())
}

/// Sphere fit `|y - b| = r` -> `(r I, b)`.
fn sphere_fit(y: &[Vector3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    calib_core::geometry::algebraic_sphere(y).map(|(b, r)| (Matrix3::identity() * r, b))
}

/// Centre of the best-fit sphere.
pub(crate) fn sphere_centre(y: &[Vector3<f64>]) -> Option<Vector3<f64>> {
    sphere_fit(y).map(|(_, b)| b)
}

/// Upper-triangular `K` with positive diagonal and `K K^T = c` ("reversed Cholesky").
pub(crate) fn upper_cholesky(c: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let j = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let l = (j * c * j).cholesky()?.l();
    Some(j * l * j)
}

/// Algebraic ellipsoid fit (spec C.4.1) -> `(K upper-triangular, b)` with `|K^-1 (y - b)| ~ 1`.
/// Falls back to a sphere fit for fewer than 10 points or a non-ellipsoidal quadric.
pub(crate) fn ellipsoid_fit(y: &[Vector3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    if y.len() < 10 {
        return sphere_fit(y);
    }
    let rows: Vec<DVector<f64>> = y
        .iter()
        .map(|p| {
            DVector::from_vec(vec![
                p.x * p.x,
                p.y * p.y,
                p.z * p.z,
                2.0 * p.x * p.y,
                2.0 * p.x * p.z,
                2.0 * p.y * p.z,
                p.x,
                p.y,
                p.z,
                1.0,
            ])
        })
        .collect();
    let ellipsoid = || -> Option<(Matrix3<f64>, Vector3<f64>)> {
        let v = null_vector(&rows)?;
        let mut a = Matrix3::new(v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2]);
        let mut beta = Vector3::new(v[6], v[7], v[8]);
        let mut c = v[9];
        let ev = SymmetricEigen::new(a).eigenvalues;
        if ev.min() < 0.0 {
            a = -a;
            beta = -beta;
            c = -c;
        }
        if SymmetricEigen::new(a).eigenvalues.min() <= 0.0 {
            return None;
        }
        let b = -0.5 * a.cholesky()?.solve(&beta);
        let scale = (b.transpose() * a * b)[0] - c;
        if scale.is_nan() || scale <= 0.0 {
            return None;
        }
        let a = a / scale;
        let k = upper_cholesky(&a.try_inverse()?)?;
        Some((k, b))
    };
    ellipsoid().or_else(|| sphere_fit(y))
}

/// Rotation `R` maximising `sum w o^T R r` (Wahba's problem; the SVD solution, equal to
/// Davenport's q-method of spec C.4.3).
pub(crate) fn wahba(obs: &[Vector3<f64>], refs: &[Vector3<f64>], w: &[f64]) -> Rotation3<f64> {
    let mut b = Matrix3::zeros();
    for ((o, r), wi) in obs.iter().zip(refs).zip(w) {
        b += o * r.transpose() * *wi;
    }
    let svd = b.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let d = (u.determinant() * vt.determinant()).signum();
            let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
            Rotation3::from_matrix_unchecked(r)
        }
        _ => Rotation3::identity(),
    }
}

/// Closest rotation (polar factor) and the mean singular value.
fn project_so3(q: &Matrix3<f64>) -> Option<(Matrix3<f64>, f64)> {
    let svd = q.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u.determinant() * vt.determinant()).signum();
    Some((u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt, svd.singular_values.mean()))
}

/// Orthonormal basis (3x2) of the plane tangent to the unit sphere at `u`.
pub(crate) fn tangent_basis(u: &Vector3<f64>) -> SMatrix<f64, 3, 2> {
    let a = if u.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = u.cross(&a).normalize();
    let e2 = u.cross(&e1);
    SMatrix::<f64, 3, 2>::from_columns(&[e1, e2])
}

/// Retraction of a unit direction along a tangent step.
fn retract_dir(u: &Vector3<f64>, d: &Vector2<f64>) -> Vector3<f64> {
    (u + tangent_basis(u) * d).normalize()
}

/// Calibrated direction of a reading, or the previous one if the gain is singular.
fn direction(km_inv: &Option<Matrix3<f64>>, bm: &Vector3<f64>, y: &Vector3<f64>) -> Vector3<f64> {
    let v = km_inv.map(|k| k * (y - bm)).unwrap_or_else(Vector3::x);
    if v.norm() > 0.0 { v.normalize() } else { Vector3::x() }
}

/// At most this many free samples feed the initial ellipsoid fit (its cost is linear).
const INIT_FREE_MAX: usize = 4000;

// ----------------------------------------------------------------------------- initialisation

/// Initial parameters (spec C.4). `None` if the fits fail (degenerate data).
pub(crate) fn initialise(
    sets: &[WorkSet],
    free: &[FreeMag],
    opts: &Options,
) -> Option<(Params, Matrix3<f64>, Matrix3<f64>)> {
    let ya: Vec<Vector3<f64>> = sets.iter().map(|s| s.ya).collect();
    let ym: Vec<Vector3<f64>> = sets.iter().map(|s| s.ym).collect();
    let (ka, ba) = match &opts.trusted_accel {
        Some((k, b)) => (*k, *b),
        None => ellipsoid_fit(&ya)?,
    };
    // the magnetometer ellipsoid from the set means and (a subsample of) the free samples
    let stride = free.len().div_ceil(INIT_FREE_MAX).max(1);
    let mut ye = ym.clone();
    ye.extend(free.iter().step_by(stride).map(|f| f.y));
    let (km0, bm) = ellipsoid_fit(&ye)?;
    let ka_inv = ka.try_inverse()?;
    let km0_inv = km0.try_inverse()?;
    let ua: Vec<Vector3<f64>> = ya.iter().map(|y| (ka_inv * (y - ba)).normalize()).collect();
    let um: Vec<Vector3<f64>> = ym.iter().map(|y| (km0_inv * (y - bm)).normalize()).collect();
    // ua^T Q um = sin(dip) for every set: homogeneous system in [vec(Q) row-major; d]
    let rows: Vec<DVector<f64>> = ua
        .iter()
        .zip(&um)
        .map(|(a, b)| {
            let mut r = DVector::zeros(10);
            for j in 0..3 {
                for k in 0..3 {
                    r[3 * j + k] = a[j] * b[k];
                }
            }
            r[9] = -1.0;
            r
        })
        .collect();
    let mut x = null_vector(&rows)?;
    let q_raw = Matrix3::from_row_slice(&x.as_slice()[..9]);
    if q_raw.determinant() < 0.0 {
        x = -x;
    }
    let q_raw = Matrix3::from_row_slice(&x.as_slice()[..9]);
    let (q, sv) = project_so3(&q_raw)?;
    let d = x[9] / sv;
    let dip = match opts.fixed_dip {
        Some(d) => d,
        None => d.clamp(-1.0, 1.0).asin(),
    };
    let m = field_dir(dip);
    let km = km0 * q.transpose();
    let rs = ua.iter().zip(&um).map(|(a, b)| wahba(&[*a, q * b], &[G_EARTH, m], &[1.0, 1.0])).collect();
    let n = sets.len() as f64;
    let cov_a = sets.iter().fold(Matrix3::zeros(), |acc, s| acc + s.sa) / n;
    let cov_m = sets.iter().fold(Matrix3::zeros(), |acc, s| acc + s.sm) / n;
    let km_inv = km.try_inverse();
    let us = free.iter().map(|f| direction(&km_inv, &bm, &f.y)).collect();
    let p = Params { ka, ba, km, bm, dip, rs, us };
    Some((p, cov_a, cov_m))
}

// ----------------------------------------------------------------------------- likelihood

fn log_det_and_inv(c: &Matrix3<f64>) -> Option<(f64, Matrix3<f64>)> {
    let ch = c.cholesky()?;
    let ld = 2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    Some((ld, ch.inverse()))
}

/// Full Gaussian log-likelihood of the reduced data (spec C.3), including the constant.
/// `-inf` if a covariance is not positive definite.
pub(crate) fn loglik(
    sets: &[WorkSet],
    free: &[FreeMag],
    p: &Params,
    cov_a: &Matrix3<f64>,
    cov_m: &Matrix3<f64>,
    cov_f: &Matrix3<f64>,
) -> f64 {
    let (Some((lda, wa)), Some((ldm, wm))) = (log_det_and_inv(cov_a), log_det_and_inv(cov_m)) else {
        return f64::NEG_INFINITY;
    };
    let m = field_dir(p.dip);
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    let mut l = 0.0;
    for (s, r) in sets.iter().zip(&p.rs) {
        let ra = s.ya - (p.ka * (r * G_EARTH) + p.ba);
        let rm = s.ym - (p.km * (r * m) + p.bm);
        l -= 0.5 * s.na * (lda + (wa * s.sa).trace() + (ra.transpose() * wa * ra)[0] + 3.0 * ln2pi);
        l -= 0.5 * (s.nm * (ldm + (wm * s.sm).trace() + 3.0 * ln2pi) + s.nme * (rm.transpose() * wm * rm)[0]);
    }
    if !free.is_empty() {
        let Some((ldf, wf)) = log_det_and_inv(cov_f) else {
            return f64::NEG_INFINITY;
        };
        for (f, u) in free.iter().zip(&p.us) {
            let r = f.y - (p.km * u + p.bm);
            l -= 0.5 * f.w * (ldf + (r.transpose() * wf * r)[0] + 3.0 * ln2pi);
        }
    }
    l
}

fn set_cost(
    s: &WorkSet,
    p: &Params,
    r: &Rotation3<f64>,
    wa: &Matrix3<f64>,
    wm: &Matrix3<f64>,
    m: &Vector3<f64>,
) -> f64 {
    let ra = s.ya - (p.ka * (r * G_EARTH) + p.ba);
    let rm = s.ym - (p.km * (r * m) + p.bm);
    s.na * (ra.transpose() * wa * ra)[0] + s.nme * (rm.transpose() * wm * rm)[0]
}

// ----------------------------------------------------------------------------- blocks

fn block_orientations(sets: &[WorkSet], p: &mut Params, wa: &Matrix3<f64>, wm: &Matrix3<f64>) {
    let m = field_dir(p.dip);
    let gx = so3::hat(&G_EARTH);
    let mx = so3::hat(&m);
    for (i, s) in sets.iter().enumerate() {
        let mut r = p.rs[i];
        let mut cost = set_cost(s, p, &r, wa, wm, &m);
        for _ in 0..3 {
            let ra = s.ya - (p.ka * (r * G_EARTH) + p.ba);
            let rm = s.ym - (p.km * (r * m) + p.bm);
            // r(w) = y - K R Exp(w) v ~ r0 + K R [v]x w
            let ja = p.ka * r.matrix() * gx;
            let jm = p.km * r.matrix() * mx;
            let h = ja.transpose() * wa * ja * s.na + jm.transpose() * wm * jm * s.nme;
            let g = ja.transpose() * wa * ra * s.na + jm.transpose() * wm * rm * s.nme;
            let Some(ch) = h.cholesky() else { break };
            let mut w = -ch.solve(&g);
            // step halving keeps every block monotone in the likelihood
            let mut accepted = false;
            for _ in 0..8 {
                let cand = so3::plus(&r, &w);
                let c = set_cost(s, p, &cand, wa, wm, &m);
                if c <= cost {
                    r = cand;
                    cost = c;
                    accepted = true;
                    break;
                }
                w *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        p.rs[i] = r;
    }
}

/// Each free sample's direction: Gauss-Newton on the sphere with step halving (monotone).
fn block_free(free: &[FreeMag], p: &mut Params, wm: &Matrix3<f64>) {
    let cost = |u: &Vector3<f64>, y: &Vector3<f64>| {
        let r = y - (p.km * u + p.bm);
        (r.transpose() * wm * r)[0]
    };
    for (f, u) in free.iter().zip(p.us.iter_mut()) {
        let mut c = cost(u, &f.y);
        for _ in 0..2 {
            let r = f.y - (p.km * *u + p.bm);
            let j = p.km * tangent_basis(u);
            let h: Matrix2<f64> = j.transpose() * wm * j;
            let g: Vector2<f64> = j.transpose() * wm * r;
            let Some(ch) = h.cholesky() else { break };
            let mut d = ch.solve(&g);
            let mut accepted = false;
            for _ in 0..6 {
                let cand = retract_dir(u, &d);
                let cc = cost(&cand, &f.y);
                if cc <= c {
                    *u = cand;
                    c = cc;
                    accepted = true;
                    break;
                }
                d *= 0.5;
            }
            if !accepted {
                break;
            }
        }
    }
}

fn block_accel(sets: &[WorkSet], p: &mut Params, wa: &Matrix3<f64>) {
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    let mut atb = SVector::<f64, 9>::zeros();
    for (s, r) in sets.iter().zip(&p.rs) {
        let z = r * G_EARTH;
        let mut a = SMatrix::<f64, 3, 9>::zeros();
        for (k, &(row, col)) in UPPER.iter().enumerate() {
            a[(row, k)] = z[col];
        }
        a.fixed_view_mut::<3, 3>(0, 6).copy_from(&Matrix3::identity());
        let aw = a.transpose() * wa * s.na;
        ata += aw * a;
        atb += aw * s.ya;
    }
    if let Some(ch) = ata.cholesky() {
        let x = ch.solve(&atb);
        let mut ka = Matrix3::zeros();
        for (k, &(row, col)) in UPPER.iter().enumerate() {
            ka[(row, col)] = x[k];
        }
        p.ka = ka;
        p.ba = Vector3::new(x[6], x[7], x[8]);
    }
}

fn block_mag(sets: &[WorkSet], free: &[FreeMag], p: &mut Params, wm: &Matrix3<f64>, wf: &Matrix3<f64>) {
    if !free.is_empty() {
        return block_mag_gls(sets, free, p, wm, wf);
    }
    // identical Sigma_m and regressors for all three rows: GLS = OLS (spec C.5.3)
    let m = field_dir(p.dip);
    let mut xtx = Matrix4::<f64>::zeros();
    let mut xty = SMatrix::<f64, 4, 3>::zeros();
    for (s, r) in sets.iter().zip(&p.rs) {
        let z = r * m;
        let x = Vector4::new(z.x, z.y, z.z, 1.0);
        xtx += x * x.transpose() * s.nme;
        xty += x * s.ym.transpose() * s.nme;
    }
    if let Some(ch) = xtx.cholesky() {
        let b = ch.solve(&xty);
        p.km = b.fixed_view::<3, 3>(0, 0).transpose();
        p.bm = b.row(3).transpose();
    }
}

/// The magnetometer block with two noise covariances (set means `Sigma_m / nme`, free samples
/// `Sigma_f`): GLS on the 12 parameters `vec(K_m)` row-major, `b_m`.
fn block_mag_gls(sets: &[WorkSet], free: &[FreeMag], p: &mut Params, wm: &Matrix3<f64>, wf: &Matrix3<f64>) {
    let m = field_dir(p.dip);
    let mut h = SMatrix::<f64, 12, 12>::zeros();
    let mut g = SVector::<f64, 12>::zeros();
    let mut add = |x: &Vector3<f64>, y: &Vector3<f64>, w: Matrix3<f64>| {
        let mut a = SMatrix::<f64, 3, 12>::zeros();
        for row in 0..3 {
            for col in 0..3 {
                a[(row, 3 * row + col)] = x[col];
            }
            a[(row, 9 + row)] = 1.0;
        }
        let aw = a.transpose() * w;
        h += aw * a;
        g += aw * y;
    };
    for (s, r) in sets.iter().zip(&p.rs) {
        add(&(r * m), &s.ym, wm * s.nme);
    }
    for (f, u) in free.iter().zip(&p.us) {
        add(u, &f.y, wf * f.w);
    }
    if let Some(ch) = h.cholesky() {
        let x = ch.solve(&g);
        p.km = Matrix3::from_row_slice(&x.as_slice()[..9]);
        p.bm = Vector3::new(x[9], x[10], x[11]);
    }
}

fn mag_cost(sets: &[WorkSet], p: &Params, dip: f64, wm: &Matrix3<f64>) -> f64 {
    let m = field_dir(dip);
    sets.iter()
        .zip(&p.rs)
        .map(|(s, r)| {
            let rm = s.ym - (p.km * (r * m) + p.bm);
            s.nme * (rm.transpose() * wm * rm)[0]
        })
        .sum()
}

fn block_dip(sets: &[WorkSet], p: &mut Params, wm: &Matrix3<f64>) {
    let mut cost = mag_cost(sets, p, p.dip, wm);
    for _ in 0..3 {
        let m = field_dir(p.dip);
        let dm = field_dir_derivative(p.dip);
        let (mut num, mut den) = (0.0, 0.0);
        for (s, r) in sets.iter().zip(&p.rs) {
            let res = s.ym - (p.km * (r * m) + p.bm);
            let j = p.km * (r * dm);
            num += s.nme * (j.transpose() * wm * res)[0];
            den += s.nme * (j.transpose() * wm * j)[0];
        }
        if den.is_nan() || den <= 0.0 {
            return;
        }
        let mut step = num / den;
        let mut accepted = false;
        for _ in 0..8 {
            let c = mag_cost(sets, p, p.dip + step, wm);
            if c <= cost {
                p.dip += step;
                cost = c;
                accepted = true;
                break;
            }
            step *= 0.5;
        }
        if !accepted {
            return;
        }
    }
}

fn project_noise(c: Matrix3<f64>, model: NoiseModel) -> Matrix3<f64> {
    match model {
        NoiseModel::Full => (c + c.transpose()) * 0.5,
        NoiseModel::Diagonal => Matrix3::from_diagonal(&c.diagonal()),
        NoiseModel::Isotropic => Matrix3::identity() * (c.trace() / 3.0),
    }
}

/// Closed-form ML covariances given the means (spec C.5.5).
pub(crate) fn noise_ml(sets: &[WorkSet], p: &Params, model: NoiseModel) -> (Matrix3<f64>, Matrix3<f64>) {
    let m = field_dir(p.dip);
    let (mut ca, mut cm, mut na, mut nm) = (Matrix3::zeros(), Matrix3::zeros(), 0.0, 0.0);
    for (s, r) in sets.iter().zip(&p.rs) {
        let ra = s.ya - (p.ka * (r * G_EARTH) + p.ba);
        let rm = s.ym - (p.km * (r * m) + p.bm);
        ca += (s.sa + ra * ra.transpose()) * s.na;
        cm += (s.sm + rm * rm.transpose()) * s.nm;
        na += s.na;
        nm += s.nm;
    }
    (project_noise(ca / na, model), project_noise(cm / nm, model))
}

/// Covariance of the free samples' residuals, isotropic: `Sigma_f = mean |r|^2 I` (each
/// residual lies along the ellipsoid normal, one degree of freedom, so `mean |r|^2` is the
/// variance along the normal). It carries the model error of moving readings (an imperfect
/// ellipsoid, time skew, a hand that shakes), which has no known axis structure: the free
/// samples make an orthogonal-distance ellipsoid fit. (Shaping it like `3 mean(r r^T)`
/// lets one badly fitting axis down-weight itself and makes the corrected magnitude on real
/// data less steady; see the real-data test.) `Sigma_m` if degenerate.
fn free_cov(free: &[FreeMag], p: &Params, cov_m: &Matrix3<f64>) -> Matrix3<f64> {
    let (mut c, mut n) = (0.0, 0.0);
    for (f, u) in free.iter().zip(&p.us) {
        c += (f.y - (p.km * u + p.bm)).norm_squared() * f.w;
        n += f.w;
    }
    let v = c / n.max(f64::MIN_POSITIVE);
    if v.is_finite() && v > 0.0 { Matrix3::identity() * v } else { *cov_m }
}

// ----------------------------------------------------------------------------- joint problem

/// Whitened mean residuals at fixed noise: `sqrt(n) L^-1 (mu - y)` per set and sensor, and
/// `sqrt(w) L_m^-1 (K_m u + b_m - y)` per free magnetometer sample.
pub(crate) struct Joint<'a> {
    pub sets: &'a [WorkSet],
    pub free: &'a [FreeMag],
    pub la_inv: Matrix3<f64>,
    pub lm_inv: Matrix3<f64>,
    /// whitening of the free samples (`Sigma_f`)
    pub lf_inv: Matrix3<f64>,
    pub layout: Layout,
}

/// Residual and Jacobian blocks of one free sample: the 12 magnetometer columns (`K_m`
/// row-major, `b_m`) and its own 2 tangent columns.
pub(crate) struct FreeBlocks {
    pub res: Vector3<f64>,
    pub jm: SMatrix<f64, 3, 12>,
    pub ju: SMatrix<f64, 3, 2>,
}

impl<'a> Joint<'a> {
    pub fn new(
        sets: &'a [WorkSet],
        free: &'a [FreeMag],
        cov_a: &Matrix3<f64>,
        cov_m: &Matrix3<f64>,
        cov_f: &Matrix3<f64>,
        layout: Layout,
    ) -> Option<Self> {
        let la_inv = cov_a.cholesky()?.l().try_inverse()?;
        let lm_inv = cov_m.cholesky()?.l().try_inverse()?;
        let lf_inv = cov_f.cholesky()?.l().try_inverse()?;
        Some(Self { sets, free, la_inv, lm_inv, lf_inv, layout })
    }

    /// Whitened residual of set `i` and its Jacobian blocks: globals (6 x globals) and the
    /// set's own rotation (6 x 3). Every other column of the full Jacobian is zero.
    pub fn set_blocks(&self, p: &Params, i: usize) -> SetBlocks {
        let ly = self.layout;
        let s = &self.sets[i];
        let r = &p.rs[i];
        let m = field_dir(p.dip);
        let (wa, wm) = (self.la_inv * s.na.sqrt(), self.lm_inv * s.nme.sqrt());
        let z = r * G_EARTH;
        let x = r * m;
        let mut res = SVector::<f64, 6>::zeros();
        res.fixed_rows_mut::<3>(0).copy_from(&(wa * (p.ka * z + p.ba - s.ya)));
        res.fixed_rows_mut::<3>(3).copy_from(&(wm * (p.km * x + p.bm - s.ym)));
        let mut jg = DMatrix::zeros(6, ly.globals());
        if let Some(o) = ly.accel {
            for (k, &(row, col)) in UPPER.iter().enumerate() {
                // d mu / d K_a(row, col) = z_col e_row
                jg.fixed_view_mut::<3, 1>(0, o + k).copy_from(&(wa.column(row) * z[col]));
            }
            jg.fixed_view_mut::<3, 3>(0, o + 6).copy_from(&wa);
        }
        for row in 0..3 {
            for col in 0..3 {
                jg.fixed_view_mut::<3, 1>(3, ly.mag + 3 * row + col).copy_from(&(wm.column(row) * x[col]));
            }
        }
        jg.fixed_view_mut::<3, 3>(3, ly.mag + 9).copy_from(&wm);
        if let Some(o) = ly.dip {
            jg.fixed_view_mut::<3, 1>(3, o).copy_from(&(wm * p.km * (r * field_dir_derivative(p.dip))));
        }
        // d(K R Exp(w) v)/dw = -K R [v]x
        let mut jr = SMatrix::<f64, 6, 3>::zeros();
        jr.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-wa * p.ka * r.matrix() * so3::hat(&G_EARTH)));
        jr.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-wm * p.km * r.matrix() * so3::hat(&m)));
        SetBlocks { res, jg, jr }
    }

    /// Whitened residual of free sample `k` and its Jacobian blocks.
    pub fn free_blocks(&self, p: &Params, k: usize) -> FreeBlocks {
        let f = &self.free[k];
        let u = &p.us[k];
        let wm = self.lf_inv * f.w.sqrt();
        let res = wm * (p.km * u + p.bm - f.y);
        let mut jm = SMatrix::<f64, 3, 12>::zeros();
        for row in 0..3 {
            for col in 0..3 {
                jm.fixed_view_mut::<3, 1>(0, 3 * row + col).copy_from(&(wm.column(row) * u[col]));
            }
        }
        jm.fixed_view_mut::<3, 3>(0, 9).copy_from(&wm);
        let ju = wm * p.km * tangent_basis(u);
        FreeBlocks { res, jm, ju }
    }

    fn cost(&self, p: &Params) -> f64 {
        let sets = (0..self.sets.len()).map(|i| self.set_blocks(p, i).res.norm_squared()).sum::<f64>();
        let free = (0..self.free.len())
            .map(|k| {
                let f = &self.free[k];
                (self.lf_inv * (p.km * p.us[k] + p.bm - f.y)).norm_squared() * f.w
            })
            .sum::<f64>();
        0.5 * (sets + free)
    }

    /// Normal equations in arrow form: `H_gg`, `g_g`, and per set / free sample the coupling,
    /// local Hessian and local gradient.
    fn normal(&self, p: &Params) -> Arrow {
        let ng = self.layout.globals();
        let mut a = Arrow {
            hgg: DMatrix::zeros(ng, ng),
            gg: DVector::zeros(ng),
            hgr: Vec::with_capacity(self.sets.len()),
            hrr: Vec::with_capacity(self.sets.len()),
            gr: Vec::with_capacity(self.sets.len()),
            mag: self.layout.mag,
            hgf: Vec::with_capacity(self.free.len()),
            hff: Vec::with_capacity(self.free.len()),
            gf: Vec::with_capacity(self.free.len()),
        };
        for i in 0..self.sets.len() {
            let b = self.set_blocks(p, i);
            a.hgg += b.jg.transpose() * &b.jg;
            a.gg += b.jg.transpose() * b.res;
            a.hgr.push(b.jg.transpose() * b.jr);
            a.hrr.push(b.jr.transpose() * b.jr);
            a.gr.push(b.jr.transpose() * b.res);
        }
        let mut hmm = SMatrix::<f64, 12, 12>::zeros();
        let mut gm = SVector::<f64, 12>::zeros();
        for k in 0..self.free.len() {
            let b = self.free_blocks(p, k);
            hmm += b.jm.transpose() * b.jm;
            gm += b.jm.transpose() * b.res;
            a.hgf.push(b.jm.transpose() * b.ju);
            a.hff.push(b.ju.transpose() * b.ju);
            a.gf.push(b.ju.transpose() * b.res);
        }
        let o = self.layout.mag;
        let mut v = a.hgg.view_mut((o, o), (12, 12));
        v += hmm;
        let mut g = a.gg.rows_mut(o, 12);
        g += gm;
        a
    }

    /// Levenberg-Marquardt on the whitened residuals, solving each damped step by the Schur
    /// complement on the per-set rotations and free directions (O(M + F) per iteration).
    pub fn solve_lm(&self, init: Params, max_iterations: usize) -> (Params, lm::Termination) {
        let mut x = init;
        let mut cost = self.cost(&x);
        if !cost.is_finite() {
            return (x, lm::Termination::NoProgress);
        }
        let mut lambda = 1e-4;
        for _ in 0..max_iterations {
            let a = self.normal(&x);
            let gmax =
                a.gg.amax()
                    .max(a.gr.iter().map(|g| g.amax()).fold(0.0, f64::max))
                    .max(a.gf.iter().map(|g| g.amax()).fold(0.0, f64::max));
            if gmax <= LM_GRADIENT_TOL * (1.0 + cost) {
                return (x, lm::Termination::GradientConverged);
            }
            // the Gauss-Newton model predicts less decrease than round-off: at the minimum
            if let Some(st) = a.step(0.0) {
                let pred = -0.5
                    * (a.gg.dot(&st.dg)
                        + a.gr.iter().zip(&st.dr).map(|(g, d)| g.dot(d)).sum::<f64>()
                        + a.gf.iter().zip(&st.df).map(|(g, d)| g.dot(d)).sum::<f64>());
                if pred <= LM_PREDICTED_TOL * cost {
                    return (x, lm::Termination::CostConverged);
                }
            }
            loop {
                let Some(st) = a.step(lambda) else {
                    lambda *= 10.0;
                    if lambda > LM_MAX_LAMBDA {
                        return (x, lm::Termination::NoProgress);
                    }
                    continue;
                };
                let cand = self.apply(&x, &st);
                let c = self.cost(&cand);
                if c.is_finite() && c < cost {
                    let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                    x = cand;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-12);
                    if rel < LM_COST_TOL {
                        return (x, lm::Termination::CostConverged);
                    }
                    break;
                }
                lambda *= 4.0;
                if lambda > LM_MAX_LAMBDA {
                    return (x, lm::Termination::NoProgress);
                }
            }
        }
        (x, lm::Termination::MaxIterations)
    }

    fn apply(&self, x: &Params, st: &Step) -> Params {
        let mut d = DVector::zeros(self.layout.n);
        d.rows_mut(0, st.dg.len()).copy_from(&st.dg);
        for (i, v) in st.dr.iter().enumerate() {
            d.fixed_rows_mut::<3>(self.layout.rot + 3 * i).copy_from(v);
        }
        for (k, v) in st.df.iter().enumerate() {
            d.fixed_rows_mut::<2>(self.layout.free + 2 * k).copy_from(v);
        }
        self.retract(x, &d)
    }

    /// Covariance of the parameters `(J^T J)^-1`: the global block in full and the diagonal of
    /// each rotation block, from the Schur complement. `None` if singular.
    pub fn covariance(&self, p: &Params) -> Option<ParamCov> {
        let a = self.normal(p);
        let dinv: Vec<Matrix3<f64>> = a.hrr.iter().map(|d| d.cholesky().map(|c| c.inverse())).collect::<Option<_>>()?;
        let mut s = a.hgg.clone();
        for (b, di) in a.hgr.iter().zip(&dinv) {
            s -= b * di * b.transpose();
        }
        let o = a.mag;
        let mut smm = SMatrix::<f64, 12, 12>::zeros();
        for (b, d) in a.hgf.iter().zip(&a.hff) {
            let di = d.cholesky()?.inverse();
            smm += b * di * b.transpose();
        }
        let mut v = s.view_mut((o, o), (12, 12));
        v -= smm;
        let s_inv = s.cholesky()?.inverse();
        let rot_diag = a
            .hgr
            .iter()
            .zip(&dinv)
            .map(|(b, di)| {
                let e = b.transpose() * &s_inv * b;
                let c = di + di * e * di;
                c.diagonal()
            })
            .collect();
        Some(ParamCov { globals: s_inv, rot_diag })
    }
}

/// LM stops when the gradient max-norm is below this times (1 + cost).
const LM_GRADIENT_TOL: f64 = 1e-10;
/// LM stops when an accepted step lowers the cost by less than this, relative.
const LM_COST_TOL: f64 = 1e-14;
/// LM stops when the undamped step predicts a relative cost decrease below this.
const LM_PREDICTED_TOL: f64 = 1e-12;
/// LM gives up when the damping exceeds this.
const LM_MAX_LAMBDA: f64 = 1e12;

/// Per-set residual and Jacobian blocks (see [`Joint::set_blocks`]).
pub(crate) struct SetBlocks {
    pub res: SVector<f64, 6>,
    pub jg: DMatrix<f64>,
    pub jr: SMatrix<f64, 6, 3>,
}

/// A (globals x 3) block.
type MatX3 = nalgebra::OMatrix<f64, nalgebra::Dyn, nalgebra::U3>;

/// Arrow-shaped normal equations.
struct Arrow {
    hgg: DMatrix<f64>,
    gg: DVector<f64>,
    hgr: Vec<MatX3>,
    hrr: Vec<Matrix3<f64>>,
    gr: Vec<Vector3<f64>>,
    /// offset of the 12 magnetometer globals (the only ones free samples touch)
    mag: usize,
    hgf: Vec<SMatrix<f64, 12, 2>>,
    hff: Vec<Matrix2<f64>>,
    gf: Vec<Vector2<f64>>,
}

/// A damped step: globals, per-set rotations, per-free-sample tangent steps.
struct Step {
    dg: DVector<f64>,
    dr: Vec<Vector3<f64>>,
    df: Vec<Vector2<f64>>,
}

impl Arrow {
    /// Damped step (Marquardt scaling `H + lambda diag(H)`), or `None` if singular.
    fn step(&self, lambda: f64) -> Option<Step> {
        let damp = |h: &mut DMatrix<f64>| {
            for k in 0..h.nrows() {
                h[(k, k)] += lambda * h[(k, k)].max(1e-12);
            }
        };
        let mut s = self.hgg.clone();
        damp(&mut s);
        let mut rhs = -&self.gg;
        let mut dinv = Vec::with_capacity(self.hrr.len());
        for ((b, d), g) in self.hgr.iter().zip(&self.hrr).zip(&self.gr) {
            let mut dd = *d;
            for k in 0..3 {
                dd[(k, k)] += lambda * dd[(k, k)].max(1e-12);
            }
            let di = dd.cholesky()?.inverse();
            let bdi = b * di;
            s -= &bdi * b.transpose();
            rhs += &bdi * g;
            dinv.push(di);
        }
        let o = self.mag;
        let mut smm = SMatrix::<f64, 12, 12>::zeros();
        let mut rm = SVector::<f64, 12>::zeros();
        let mut finv = Vec::with_capacity(self.hff.len());
        for ((b, d), g) in self.hgf.iter().zip(&self.hff).zip(&self.gf) {
            let mut dd = *d;
            for k in 0..2 {
                dd[(k, k)] += lambda * dd[(k, k)].max(1e-12);
            }
            let di = dd.cholesky()?.inverse();
            let bdi = b * di;
            smm += bdi * b.transpose();
            rm += bdi * g;
            finv.push(di);
        }
        let mut v = s.view_mut((o, o), (12, 12));
        v -= smm;
        let mut r = rhs.rows_mut(o, 12);
        r += rm;
        let dg = s.cholesky()?.solve(&rhs);
        let dr = self.hgr.iter().zip(&dinv).zip(&self.gr).map(|((b, di), g)| di * (-g - b.transpose() * &dg)).collect();
        let dgm: SVector<f64, 12> = dg.fixed_rows::<12>(o).into_owned();
        let df = self.hgf.iter().zip(&finv).zip(&self.gf).map(|((b, di), g)| di * (-g - b.transpose() * dgm)).collect();
        Some(Step { dg, dr, df })
    }
}

/// Parameter covariance in the tangent layout of [`Layout`].
#[derive(Clone, Debug)]
pub(crate) struct ParamCov {
    /// Covariance of the global parameters (`Layout::globals()` square).
    pub globals: DMatrix<f64>,
    /// Variances of each set's rotation (rad^2).
    pub rot_diag: Vec<Vector3<f64>>,
}

impl LeastSquaresProblem for Joint<'_> {
    type Params = Params;
    fn num_params(&self) -> usize {
        self.layout.n
    }
    fn residuals(&self, p: &Params) -> DVector<f64> {
        let m = field_dir(p.dip);
        let ns = self.sets.len();
        let mut out = DVector::zeros(6 * ns + 3 * self.free.len());
        for (i, (s, r)) in self.sets.iter().zip(&p.rs).enumerate() {
            let ra = self.la_inv * (p.ka * (r * G_EARTH) + p.ba - s.ya) * s.na.sqrt();
            let rm = self.lm_inv * (p.km * (r * m) + p.bm - s.ym) * s.nme.sqrt();
            out.fixed_rows_mut::<3>(6 * i).copy_from(&ra);
            out.fixed_rows_mut::<3>(6 * i + 3).copy_from(&rm);
        }
        for (k, (f, u)) in self.free.iter().zip(&p.us).enumerate() {
            let r = self.lf_inv * (p.km * u + p.bm - f.y) * f.w.sqrt();
            out.fixed_rows_mut::<3>(6 * ns + 3 * k).copy_from(&r);
        }
        out
    }
    fn jacobian(&self, p: &Params) -> Option<DMatrix<f64>> {
        let ly = self.layout;
        let g = ly.globals();
        let ns = self.sets.len();
        let mut j = DMatrix::zeros(6 * ns + 3 * self.free.len(), ly.n);
        for i in 0..ns {
            let b = self.set_blocks(p, i);
            j.view_mut((6 * i, 0), (6, g)).copy_from(&b.jg);
            j.fixed_view_mut::<6, 3>(6 * i, ly.rot + 3 * i).copy_from(&b.jr);
        }
        for k in 0..self.free.len() {
            let b = self.free_blocks(p, k);
            j.fixed_view_mut::<3, 12>(6 * ns + 3 * k, ly.mag).copy_from(&b.jm);
            j.fixed_view_mut::<3, 2>(6 * ns + 3 * k, ly.free + 2 * k).copy_from(&b.ju);
        }
        Some(j)
    }
    fn retract(&self, p: &Params, d: &DVector<f64>) -> Params {
        let ly = self.layout;
        let mut q = p.clone();
        if let Some(o) = ly.accel {
            for (k, &(row, col)) in UPPER.iter().enumerate() {
                q.ka[(row, col)] += d[o + k];
            }
            for k in 0..3 {
                q.ba[k] += d[o + 6 + k];
            }
        }
        for row in 0..3 {
            for col in 0..3 {
                q.km[(row, col)] += d[ly.mag + 3 * row + col];
            }
        }
        for k in 0..3 {
            q.bm[k] += d[ly.mag + 9 + k];
        }
        if let Some(o) = ly.dip {
            q.dip += d[o];
        }
        for (i, r) in q.rs.iter_mut().enumerate() {
            let c = ly.rot + 3 * i;
            *r = so3::plus(r, &Vector3::new(d[c], d[c + 1], d[c + 2]));
        }
        for (k, u) in q.us.iter_mut().enumerate() {
            let c = ly.free + 2 * k;
            *u = retract_dir(u, &Vector2::new(d[c], d[c + 1]));
        }
        q
    }
}

// ----------------------------------------------------------------------------- driver

/// Block sweeps at most before the joint LM when free samples are present.
const FREE_MAX_SWEEPS: usize = 20;
/// Rounds of (joint LM at fixed noise, noise update) after the block sweeps.
const JOINT_ROUNDS: usize = 5;
/// The block sweeps hand over to the joint LM once the log-likelihood changes by less than
/// this (relative): LM converges quadratically from there, the sweeps only linearly.
const HANDOVER_REL_TOL: f64 = 1e-9;

/// Degrees of freedom of a set's magnetometer mean residual once the ellipsoid is pinned by
/// the free samples: 3 minus about half of the set's rotation (shared with the accelerometer).
const SET_MAG_DOF: f64 = 1.5;

/// Noise covariances of the three kinds of terms.
#[derive(Clone, Copy, Debug)]
struct Noise {
    a: Matrix3<f64>,
    m: Matrix3<f64>,
    /// free magnetometer samples (equal to `m` without any)
    f: Matrix3<f64>,
}

/// Noise block. Without free samples: the closed-form ML covariances (spec C.5.5), exact.
/// With free samples, in addition:
/// - the free samples' covariance `Sigma_f` ([`free_cov`]);
/// - an extra variance `tau Sigma_m` of the set means (a hand-held set is not perfectly
///   still), by moments of their whitened residuals, giving the mean weights
///   `nme = 1 / (1/nm + tau)` (`tau` ~ 0 for truly static sets), and the free samples inside
///   the sets the weight `1 - nme / nm` that the means lose.
///
/// These are moment estimates, so with free samples the log-likelihood is not guaranteed to
/// increase across this block (every other block is monotone).
fn noise_block(sets: &mut [WorkSet], free: &mut [FreeMag], p: &Params, model: NoiseModel) -> Noise {
    let (a, m) = noise_ml(sets, p, model);
    if free.is_empty() {
        return Noise { a, m, f: m };
    }
    update_set_weights(sets, p, &m);
    // No robust trimming of free samples: on the real recordings the large residuals are the
    // ellipsoid's own misfit, and trimming them at 5 robust sigma made the corrected magnitude
    // 12 % less steady on one recording. Disturbed static sets are removed as outliers, and
    // their samples with them.
    for f in free.iter_mut() {
        let share = f.set.and_then(|i| sets.get(i)).map_or(1.0, |s| 1.0 - s.nme / s.nm);
        f.w = f.count * share.max(FREE_MIN_WEIGHT);
    }
    let f = free_cov(free, p, &m);
    Noise { a, m, f }
}

/// `tr(Sigma_m^-1 Sigma_f) / 3`.
fn variance_factor(n: &Noise) -> f64 {
    n.m.cholesky().map_or(1.0, |c| (c.inverse() * n.f).trace() / 3.0)
}

/// `nme` of every set from the moment estimate of `tau` (see [`noise_block`]).
fn update_set_weights(sets: &mut [WorkSet], p: &Params, cov_m: &Matrix3<f64>) {
    let Some((_, wm)) = log_det_and_inv(cov_m) else { return };
    let m = field_dir(p.dip);
    // per set c_i / d - 1 / n_i estimates tau: their mean, without the sets beyond ten times
    // the median (disturbed sets, outliers not yet removed, would inflate it; the median alone
    // under-estimates a skewed chi2 mean)
    let per_set: Vec<f64> = sets
        .iter()
        .zip(&p.rs)
        .map(|(s, r)| {
            let res = s.ym - (p.km * (r * m) + p.bm);
            (res.transpose() * wm * res)[0] / SET_MAG_DOF - 1.0 / s.nm
        })
        .collect();
    let med = calib_core::stats::median(&per_set).unwrap_or(0.0);
    let tau = if med > 0.0 && med.is_finite() {
        let kept: Vec<f64> = per_set.iter().copied().filter(|t| *t <= 10.0 * med).collect();
        kept.iter().sum::<f64>() / kept.len().max(1) as f64
    } else {
        0.0
    };
    for s in sets.iter_mut() {
        s.nme = 1.0 / (1.0 / s.nm + tau);
    }
}

/// Block-coordinate ML refinement (spec C.5) followed by a joint LM at fixed noise and a final
/// noise update; then the parameter covariance `(J^T J)^-1` of the whitened residuals.
pub(crate) fn refine(
    sets_in: &[WorkSet],
    free_in: &[FreeMag],
    init: Params,
    cov_a0: Matrix3<f64>,
    cov_m0: Matrix3<f64>,
    opts: &Options,
) -> Fit {
    let mut free_copy = free_in.to_vec();
    let free = &mut free_copy[..];
    let mut set_copy = sets_in.to_vec();
    let sets = &mut set_copy[..];
    let mut p = init;
    let mut nz = {
        let (a, m) = (project_noise(cov_a0, opts.noise_model), project_noise(cov_m0, opts.noise_model));
        Noise { a, m, f: m }
    };
    // guard against an initial covariance that is singular (e.g. quantised readings): the
    // first ML update adds the residual scatter
    if nz.a.cholesky().is_none() || nz.m.cholesky().is_none() {
        let (a, m) = noise_ml(sets, &p, opts.noise_model);
        nz = Noise { a, m, f: m };
    }
    if !free.is_empty() {
        nz = noise_block(sets, free, &p, opts.noise_model);
    }
    let ll = |sets: &[WorkSet], free: &[FreeMag], p: &Params, nz: &Noise| loglik(sets, free, p, &nz.a, &nz.m, &nz.f);
    let mut blocks = vec![ll(sets, free, &p, &nz)];
    let mut sweeps_ll = Vec::new();
    let mut prev = blocks[0];
    let mut sweeps = 0;
    let mut converged = false;
    // with free samples the noise block is a moment estimate and the sweeps crawl (one
    // direction per sample, linear convergence): hand over to the joint LM early
    let max_sweeps = match (opts.refine, free.is_empty() || !opts.joint_lm) {
        (false, _) => 0,
        (true, true) => opts.max_sweeps,
        (true, false) => opts.max_sweeps.min(FREE_MAX_SWEEPS),
    };
    let tol = if opts.joint_lm { opts.sweep_rel_tol.max(HANDOVER_REL_TOL) } else { opts.sweep_rel_tol };
    for _ in 0..max_sweeps {
        sweeps += 1;
        let (Some((_, wa)), Some((_, wm)), Some((_, wf))) =
            (log_det_and_inv(&nz.a), log_det_and_inv(&nz.m), log_det_and_inv(&nz.f))
        else {
            break;
        };
        block_orientations(sets, &mut p, &wa, &wm);
        if !free.is_empty() {
            block_free(free, &mut p, &wf);
        }
        blocks.push(ll(sets, free, &p, &nz));
        if opts.trusted_accel.is_none() {
            block_accel(sets, &mut p, &wa);
            blocks.push(ll(sets, free, &p, &nz));
        }
        block_mag(sets, free, &mut p, &wm, &wf);
        blocks.push(ll(sets, free, &p, &nz));
        if opts.fixed_dip.is_none() {
            block_dip(sets, &mut p, &wm);
            blocks.push(ll(sets, free, &p, &nz));
        }
        nz = noise_block(sets, free, &p, opts.noise_model);
        let l = ll(sets, free, &p, &nz);
        blocks.push(l);
        sweeps_ll.push(l);
        if (l - prev).abs() <= tol * l.abs().max(1.0) {
            converged = true;
            break;
        }
        prev = l;
    }
    let layout = Layout::new(opts, sets.len(), free.len());
    let mut lm_termination = None;
    if opts.joint_lm && opts.refine {
        // joint LM at fixed noise, then the noise update; repeat until the likelihood stops
        // moving (each LM step can only increase it)
        let mut prev = ll(sets, free, &p, &nz);
        for _ in 0..JOINT_ROUNDS {
            let Some(problem) = Joint::new(sets, free, &nz.a, &nz.m, &nz.f, layout) else { break };
            let (cand, term) = problem.solve_lm(p.clone(), 30);
            lm_termination = Some(term);
            if ll(sets, free, &cand, &nz) >= ll(sets, free, &p, &nz) {
                p = cand;
            }
            blocks.push(ll(sets, free, &p, &nz));
            nz = noise_block(sets, free, &p, opts.noise_model);
            let l = ll(sets, free, &p, &nz);
            blocks.push(l);
            sweeps_ll.push(l);
            let done = (l - prev).abs() <= 1e-12 * l.abs().max(1.0);
            prev = l;
            if done {
                break;
            }
        }
    }
    let param_cov = Joint::new(sets, free, &nz.a, &nz.m, &nz.f, layout).and_then(|pr| pr.covariance(&p));
    let kappa = if free.is_empty() { 1.0 } else { variance_factor(&nz) };
    let (cov_a, cov_m) = (nz.a, nz.m);
    Fit {
        params: p,
        cov_a,
        cov_m,
        loglik_blocks: blocks,
        loglik_sweeps: sweeps_ll,
        sweeps,
        sweeps_converged: converged,
        lm_termination,
        param_cov,
        layout,
        free_kappa: kappa,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use calib_core::testing::{DEFAULT_STEP, check_problem_jacobian};
    use calib_synth::imu::{ImuScenario, generate_sets};

    fn work_sets(n_sets: usize, seed: u64) -> (Vec<WorkSet>, calib_synth::imu::ImuTruth, f64, f64) {
        let sc = ImuScenario::benign(n_sets, 50);
        let data = generate_sets(&sc, 50, seed);
        let sa = 9.80665;
        let sm = 50e-6;
        let sets = data
            .sets
            .iter()
            .map(|(a, m)| {
                let stat = |v: &[Vector3<f64>], s: f64| {
                    let n = v.len() as f64;
                    let mean = v.iter().sum::<Vector3<f64>>() / n / s;
                    let sc =
                        v.iter().fold(Matrix3::zeros(), |acc, x| acc + (x / s - mean) * (x / s - mean).transpose()) / n;
                    (n, mean, sc)
                };
                let (na, ya, sa_) = stat(a, sa);
                let (nm, ym, sm_) = stat(m, sm);
                WorkSet { na, ya, sa: sa_, nm, nme: nm, ym, sm: sm_ }
            })
            .collect();
        (sets, data.truth, sa, sm)
    }

    fn opts() -> Options {
        Options {
            fixed_dip: None,
            trusted_accel: None,
            noise_model: NoiseModel::Full,
            max_sweeps: 200,
            sweep_rel_tol: 1e-12,
            joint_lm: true,
            refine: true,
        }
    }

    #[test]
    fn free_samples_jacobian_matches_numeric_and_fit_improves_the_ellipsoid() {
        let (sets, _, _, _) = work_sets(12, 5);
        let o = opts();
        let (p, ca, cm) = initialise(&sets, &[], &o).unwrap();
        // free samples on the same ellipsoid as the sets (noise 0.4 % like the sets)
        let fit0 = refine(&sets, &[], p, ca, cm, &o);
        let (km, bm) = (fit0.params.km, fit0.params.bm);
        let free: Vec<FreeMag> = (0..40)
            .map(|i| {
                let t = i as f64 * 2.399_963;
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / 40.0;
                let r = (1.0 - z * z).sqrt();
                let u = Vector3::new(r * t.cos(), r * t.sin(), z);
                let e = Vector3::new((t * 7.1).sin(), (t * 3.3).cos(), (t * 5.7).sin()) * 4e-3;
                FreeMag { y: km * u + bm + e, count: 1.0, w: 1.0, set: None }
            })
            .collect();
        let (p1, ca1, cm1) = initialise(&sets, &free, &o).unwrap();
        assert_eq!(p1.us.len(), 40);
        let layout = Layout::new(&o, sets.len(), free.len());
        assert_eq!(layout.n, 22 + 3 * 12 + 2 * 40);
        let cf = Matrix3::identity() * 1.6e-5;
        let pr = Joint::new(&sets, &free, &ca1, &cm1, &cf, layout).unwrap();
        let chk = check_problem_jacobian(&pr, &p1, DEFAULT_STEP, 1e-3).unwrap();
        assert!(chk.passes(1e-4, 1e-6), "{chk:?}");
        // the joint fit keeps every free sample on the ellipsoid: residual rms ~ the noise
        // (4e-3 per axis, one normal component survives: below 1e-2)
        let fit = refine(&sets, &free, p1, ca1, cm1, &o);
        let rms = (free
            .iter()
            .zip(&fit.params.us)
            .map(|(f, u)| (f.y - (fit.params.km * u + fit.params.bm)).norm_squared())
            .sum::<f64>()
            / free.len() as f64)
            .sqrt();
        assert!(rms < 1e-2, "{rms}");
        assert!(fit.param_cov.is_some());
    }

    #[test]
    fn upper_cholesky_and_wahba_conventions() {
        let c = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let k = upper_cholesky(&c).unwrap();
        assert!((k * k.transpose() - c).norm() < 1e-12);
        assert!(k[(1, 0)] == 0.0 && k[(2, 0)] == 0.0 && k[(2, 1)] == 0.0 && k.diagonal().min() > 0.0);
        // o = R r must give back R
        let r = so3::exp(&Vector3::new(0.3, -1.2, 2.0));
        let refs = [Vector3::z(), Vector3::new(0.6, 0.0, 0.8)];
        let obs = [r * refs[0], r * refs[1]];
        assert!(so3::angle_between(&wahba(&obs, &refs, &[1.0, 1.0]), &r) < 1e-12);
    }

    #[test]
    fn ellipsoid_fit_recovers_exact_ellipsoid() {
        let k = Matrix3::new(1.2, 0.1, -0.05, 0.0, 0.9, 0.03, 0.0, 0.0, 1.1);
        let b = Vector3::new(0.3, -0.2, 0.1);
        let pts: Vec<Vector3<f64>> = (0..30)
            .map(|i| {
                let t = i as f64 * 2.399_963;
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / 30.0;
                let r = (1.0 - z * z).sqrt();
                k * Vector3::new(r * t.cos(), r * t.sin(), z) + b
            })
            .collect();
        let (kf, bf) = ellipsoid_fit(&pts).unwrap();
        assert!((kf - k).norm() < 1e-8 && (bf - b).norm() < 1e-8, "{kf} {bf}");
        // fewer than 10 points: sphere fallback still finds the centre of a sphere
        let sph: Vec<Vector3<f64>> =
            pts.iter().take(8).map(|p| (k.try_inverse().unwrap() * (p - b)) * 2.0 + b).collect();
        let (ks, bs) = ellipsoid_fit(&sph).unwrap();
        assert!((bs - b).norm() < 1e-9 && (ks[(0, 0)] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn joint_jacobian_matches_numeric_and_respects_gauge() {
        let (sets, truth, sa, sm) = work_sets(12, 4);
        let o = opts();
        let (p, ca, cm) = initialise(&sets, &[], &o).unwrap();
        let layout = Layout::new(&o, sets.len(), 0);
        assert_eq!(layout.globals(), 22);
        let pr = Joint::new(&sets, &[], &ca, &cm, &cm, layout).unwrap();
        let chk = check_problem_jacobian(&pr, &p, DEFAULT_STEP, 1e-3).unwrap();
        // residuals are O(sqrt(n) * offset / sigma) ~ 1e3: central differences give ~1e-6 abs
        assert!(chk.passes(1e-4, 1e-6), "{chk:?}");
        // gauge: estimate keeps K_a upper-triangular and the field in the x-z plane
        let fit = refine(&sets, &[], p, ca, cm, &o);
        let ka = fit.params.ka;
        assert!(ka[(1, 0)] == 0.0 && ka[(2, 0)] == 0.0 && ka[(2, 1)] == 0.0 && ka.diagonal().min() > 0.0);
        assert!(fit.param_cov.is_some(), "gauge fixed: J^T J must be invertible");
        assert!((fit.params.dip - truth.dip_rad).abs() < 0.01);
        let _ = (sa, sm);
        // the trusted-accelerometer / fixed-dip variants drop their columns
        let o2 = Options { fixed_dip: Some(0.5), trusted_accel: Some((ka, fit.params.ba)), ..opts() };
        let l2 = Layout::new(&o2, sets.len(), 0);
        assert_eq!(l2.globals(), 12);
        let pr2 = Joint::new(&sets, &[], &ca, &cm, &cm, l2).unwrap();
        let chk2 = check_problem_jacobian(&pr2, &fit.params, DEFAULT_STEP, 1e-3).unwrap();
        assert!(chk2.passes(1e-4, 1e-6), "{chk2:?}");
    }
}
