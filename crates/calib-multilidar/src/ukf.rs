//! Vehicle-pose filter: a scaled-unscented Kalman filter (van der Merwe sigma points) over a
//! constant-turn-rate-and-velocity state, followed by an unscented Rauch-Tung-Striebel smoother.
//!
//! State `x = [p_x, p_y, psi, v, omega, p_z, phi, theta]` (m, m, rad, m/s, rad/s, m, rad, rad):
//! planar position, heading (yaw), forward speed, yaw rate, height, roll, pitch, all of the
//! vehicle frame (REP-103, x forward) in a local metric world frame (x east, y north, z up).
//! The vehicle attitude is `R = Rz(psi) Ry(theta) Rx(phi)`.
//!
//! Process (step `dt`): `p_x += v/omega (sin(psi + omega dt) - sin psi)`,
//! `p_y += v/omega (cos psi - cos(psi + omega dt))` (the `v cos psi dt` limit for small omega),
//! `psi += omega dt`; `v`, `omega` are driven by white longitudinal and yaw acceleration, `p_z`,
//! `phi`, `theta` are random walks. Every measurement is a direct, possibly partial, view of the
//! state and goes through the unscented transform as well, with a chi-square innovation gate.

use crate::Error;
use crate::mathx::{rot_rpy, wrap_angle};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, SMatrix, SVector, Translation3, Vector3};

/// State dimension.
pub const STATE_DIM: usize = 8;
/// Index of `p_x` in the state.
pub const PX: usize = 0;
/// Index of `p_y`.
pub const PY: usize = 1;
/// Index of the heading `psi`.
pub const PSI: usize = 2;
/// Index of the forward speed `v`.
pub const V: usize = 3;
/// Index of the yaw rate `omega`.
pub const W: usize = 4;
/// Index of the height `p_z`.
pub const PZ: usize = 5;
/// Index of the roll `phi`.
pub const PHI: usize = 6;
/// Index of the pitch `theta`.
pub const THETA: usize = 7;
const ANGLES: [usize; 3] = [PSI, PHI, THETA];
/// Yaw rates below this use the straight-line limit of the CTRV model (rad/s).
const SMALL_YAW_RATE_RAD_S: f64 = 1e-4;
/// Added to every predicted covariance diagonal so the CTRV noise (singular laterally) keeps it
/// positive definite.
const COV_JITTER: f64 = 1e-12;

/// Filter state vector.
pub type State = SVector<f64, STATE_DIM>;
/// Filter covariance.
pub type StateCov = SMatrix<f64, STATE_DIM, STATE_DIM>;

/// Noise and sigma-point settings of the filter.
#[derive(Debug, Clone, PartialEq)]
pub struct UkfConfig {
    /// Sigma-point spread alpha (van der Merwe; 1e-3 in the spec).
    pub alpha: f64,
    /// Prior-distribution parameter beta (2 for Gaussian).
    pub beta: f64,
    /// Secondary scaling kappa.
    pub kappa: f64,
    /// Longitudinal acceleration noise density (m/s^2/sqrt(Hz)).
    pub accel_noise_m_s2: f64,
    /// Yaw acceleration noise density (rad/s^2/sqrt(Hz)).
    pub yaw_accel_noise_rad_s2: f64,
    /// Height random walk (m/sqrt(s)).
    pub height_rw_m: f64,
    /// Roll / pitch random walk (rad/sqrt(s)).
    pub attitude_rw_rad: f64,
    /// Longest single prediction sub-step (s).
    pub max_step_s: f64,
    /// Innovation gate as a tail probability (e.g. 1e-4 rejects a 3.9-sigma scalar innovation).
    pub gate_probability: f64,
}

impl Default for UkfConfig {
    fn default() -> Self {
        Self {
            alpha: 1e-3,
            beta: 2.0,
            kappa: 0.0,
            accel_noise_m_s2: 1.0,
            yaw_accel_noise_rad_s2: 0.5,
            height_rw_m: 0.01,
            attitude_rw_rad: 0.1_f64.to_radians(),
            max_step_s: 0.02,
            gate_probability: 1e-4,
        }
    }
}

/// One step of the CTRV process without noise.
pub fn propagate(x: &State, dt: f64) -> State {
    let mut y = *x;
    let (psi, v, w) = (x[PSI], x[V], x[W]);
    if w.abs() < SMALL_YAW_RATE_RAD_S {
        y[PX] += v * psi.cos() * dt;
        y[PY] += v * psi.sin() * dt;
    } else {
        y[PX] += v / w * ((psi + w * dt).sin() - psi.sin());
        y[PY] += v / w * (psi.cos() - (psi + w * dt).cos());
    }
    y[PSI] = wrap_angle(psi + w * dt);
    y
}

/// Discrete process-noise covariance of one step of length `dt` at state `x`: white
/// acceleration along the heading and about z (integrated into position/speed and
/// heading/yaw rate), plus the random walks of height and attitude.
pub fn process_noise(x: &State, dt: f64, cfg: &UkfConfig) -> StateCov {
    let mut q = StateCov::zeros();
    let qa = cfg.accel_noise_m_s2.powi(2);
    let qw = cfg.yaw_accel_noise_rad_s2.powi(2);
    let (c, s) = (x[PSI].cos(), x[PSI].sin());
    let d3 = dt.powi(3) / 3.0;
    let d2 = dt.powi(2) / 2.0;
    let g = [c, s];
    let pi = [PX, PY];
    for a in 0..2 {
        for b in 0..2 {
            q[(pi[a], pi[b])] = g[a] * g[b] * qa * d3;
        }
        q[(pi[a], V)] = g[a] * qa * d2;
        q[(V, pi[a])] = g[a] * qa * d2;
    }
    q[(V, V)] = qa * dt;
    q[(PSI, PSI)] = qw * d3;
    q[(PSI, W)] = qw * d2;
    q[(W, PSI)] = qw * d2;
    q[(W, W)] = qw * dt;
    q[(PZ, PZ)] = cfg.height_rw_m.powi(2) * dt;
    q[(PHI, PHI)] = cfg.attitude_rw_rad.powi(2) * dt;
    q[(THETA, THETA)] = cfg.attitude_rw_rad.powi(2) * dt;
    q
}

/// Difference `a - b` with the angle components wrapped.
fn state_diff(a: &State, b: &State) -> State {
    let mut d = a - b;
    for &i in &ANGLES {
        d[i] = wrap_angle(d[i]);
    }
    d
}

/// A direct measurement of some state components (angle components are wrapped in residuals).
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Time (s).
    pub time_s: f64,
    /// State indices measured directly (one per row of `z`).
    pub rows: Vec<usize>,
    /// Measured values.
    pub z: DVector<f64>,
    /// Measurement covariance.
    pub r: DMatrix<f64>,
    /// Index of the source stream (for per-source gate statistics).
    pub source: usize,
}

/// Scaled unscented transform weights.
struct Weights {
    wm: Vec<f64>,
    wc: Vec<f64>,
    c: f64,
}

fn weights(cfg: &UkfConfig) -> Weights {
    let n = STATE_DIM as f64;
    let lambda = cfg.alpha * cfg.alpha * (n + cfg.kappa) - n;
    let c = n + lambda;
    let mut wm = vec![1.0 / (2.0 * c); 2 * STATE_DIM + 1];
    let mut wc = wm.clone();
    wm[0] = lambda / c;
    wc[0] = lambda / c + 1.0 - cfg.alpha * cfg.alpha + cfg.beta;
    Weights { wm, wc, c }
}

fn sigma_points(m: &State, p: &StateCov, w: &Weights, time_s: f64) -> Result<Vec<State>, Error> {
    let sym = (p + p.transpose()) * 0.5 * w.c;
    let l = sym.cholesky().ok_or(Error::NotPositiveDefinite { time_s })?.l();
    let mut pts = Vec::with_capacity(2 * STATE_DIM + 1);
    pts.push(*m);
    for sign in [1.0, -1.0] {
        for i in 0..STATE_DIM {
            let mut x = m + sign * l.column(i);
            for &a in &ANGLES {
                x[a] = wrap_angle(x[a]);
            }
            pts.push(x);
        }
    }
    Ok(pts)
}

/// Weighted mean of sigma points, computed as deviations from the central point so the large
/// negative central weight of small alpha cannot cancel catastrophically.
fn sp_mean(pts: &[State], w: &Weights) -> State {
    let mut d = State::zeros();
    for (i, p) in pts.iter().enumerate().skip(1) {
        d += w.wm[i] * state_diff(p, &pts[0]);
    }
    let mut m = pts[0] + d;
    for &a in &ANGLES {
        m[a] = wrap_angle(m[a]);
    }
    m
}

/// One node of the filter: the state at a measurement time.
#[derive(Debug, Clone)]
struct Node {
    time_s: f64,
    m_pred: State,
    p_pred: StateCov,
    /// Cross covariance between the previous node's filtered state and this node's prediction.
    cross: StateCov,
    m: State,
    p: StateCov,
}

/// The smoothed trajectory: state mean and covariance at every measurement time.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Node times (s), increasing.
    pub times_s: Vec<f64>,
    /// Smoothed means.
    pub means: Vec<State>,
    /// Smoothed covariances.
    pub covs: Vec<StateCov>,
    /// Filtered (forward-only) means, for consistency checks.
    pub filtered_means: Vec<State>,
    /// Filtered covariances.
    pub filtered_covs: Vec<StateCov>,
    /// Number of measurements rejected by the innovation gate, per source index.
    pub gated_per_source: Vec<usize>,
    /// Number of measurements used, per source index.
    pub used_per_source: Vec<usize>,
    /// Longest interval between consecutive measurements (s).
    pub longest_gap_s: f64,
}

/// Vehicle pose with the covariance of `[x, y, z, roll, pitch, yaw]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCov {
    /// `world_from_vehicle`.
    pub world_from_vehicle: Isometry3<f64>,
    /// Covariance (m^2, rad^2) of x, y, z, roll, pitch, yaw.
    pub covariance: Matrix6<f64>,
}

/// Pose of a state vector.
pub fn pose_of_state(x: &State) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x[PX], x[PY], x[PZ]), rot_rpy(x[PHI], x[THETA], x[PSI]))
}

fn pose_cov_of(p: &StateCov) -> Matrix6<f64> {
    let idx = [PX, PY, PZ, PHI, THETA, PSI];
    Matrix6::from_fn(|i, j| p[(idx[i], idx[j])])
}

impl Trajectory {
    /// Pose at time `t` (SLERP between the bracketing smoothed nodes; covariance linearly
    /// interpolated). `None` outside the covered span or inside a gap longer than `max_gap_s`.
    pub fn pose_at(&self, t: f64, max_gap_s: f64) -> Option<PoseWithCov> {
        let n = self.times_s.len();
        if n == 0 || !t.is_finite() || t < self.times_s[0] || t > self.times_s[n - 1] {
            return None;
        }
        let k = self.times_s.partition_point(|&x| x <= t);
        if k == 0 {
            return None;
        }
        if k >= n {
            return Some(PoseWithCov {
                world_from_vehicle: pose_of_state(&self.means[n - 1]),
                covariance: pose_cov_of(&self.covs[n - 1]),
            });
        }
        let (t0, t1) = (self.times_s[k - 1], self.times_s[k]);
        if t1 - t0 > max_gap_s {
            return None;
        }
        let s = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        let a = pose_of_state(&self.means[k - 1]);
        let b = pose_of_state(&self.means[k]);
        let pose = a.lerp_slerp(&b, s);
        let cov = pose_cov_of(&self.covs[k - 1]) * (1.0 - s) + pose_cov_of(&self.covs[k]) * s;
        Some(PoseWithCov { world_from_vehicle: pose, covariance: cov })
    }
}

/// Chi-square quantile for `dof` degrees of freedom and upper tail probability `p`
/// (exact for 1 and 2 up to the normal quantile, Wilson-Hilferty above: within ~4 % here).
fn chi2_quantile(dof: usize, p: f64) -> f64 {
    let k = dof.max(1) as f64;
    // Normal upper quantile by the Acklam-free rational approximation of Abramowitz-Stegun 26.2.23.
    let pp = p.clamp(1e-300, 0.5);
    let upper_normal = |q: f64| {
        let tt = (-2.0 * q.ln()).sqrt();
        tt - (2.515517 + 0.802853 * tt + 0.010328 * tt * tt)
            / (1.0 + 1.432788 * tt + 0.189269 * tt * tt + 0.001308 * tt.powi(3))
    };
    let z = upper_normal(pp);
    match dof {
        // Exact: chi2(1) is a squared normal, chi2(2) an exponential.
        0 | 1 => upper_normal(pp / 2.0).powi(2),
        2 => -2.0 * pp.ln(),
        _ => {
            let a = 2.0 / (9.0 * k);
            k * (1.0 - a + z * a.sqrt()).powi(3)
        }
    }
}

/// Initial state guess: the caller's (from the first pose-like measurements).
#[derive(Debug, Clone)]
pub struct InitialState {
    /// Mean.
    pub mean: State,
    /// Covariance.
    pub cov: StateCov,
    /// Time (s).
    pub time_s: f64,
}

/// Runs the filter over time-sorted measurements and smooths the result.
pub fn filter_and_smooth(
    init: &InitialState,
    meas: &[Measurement],
    n_sources: usize,
    cfg: &UkfConfig,
) -> Result<Trajectory, Error> {
    let w = weights(cfg);
    let gate: Vec<f64> = (0..=6).map(|d| chi2_quantile(d, cfg.gate_probability)).collect();
    let mut nodes: Vec<Node> = vec![Node {
        time_s: init.time_s,
        m_pred: init.mean,
        p_pred: init.cov,
        cross: StateCov::zeros(),
        m: init.mean,
        p: init.cov,
    }];
    let mut gated = vec![0usize; n_sources];
    let mut used = vec![0usize; n_sources];
    let mut longest_gap: f64 = 0.0;
    for z in meas {
        let last = nodes.len() - 1;
        let dt = z.time_s - nodes[last].time_s;
        if dt < 0.0 {
            // Sorted input is required; an older measurement would need a re-run.
            if let Some(g) = gated.get_mut(z.source) {
                *g += 1;
            }
            continue;
        }
        if dt > 0.0 {
            longest_gap = longest_gap.max(dt);
            let (m0, p0) = (nodes[last].m, nodes[last].p);
            let sp = sigma_points(&m0, &p0, &w, z.time_s)?;
            let nsteps = (dt / cfg.max_step_s).ceil().max(1.0) as usize;
            let h = dt / nsteps as f64;
            let fsp: Vec<State> = sp
                .iter()
                .map(|x| {
                    let mut y = *x;
                    for _ in 0..nsteps {
                        y = propagate(&y, h);
                    }
                    y
                })
                .collect();
            let mp = sp_mean(&fsp, &w);
            let mut pp = StateCov::zeros();
            let mut cross = StateCov::zeros();
            for i in 0..fsp.len() {
                let dy = state_diff(&fsp[i], &mp);
                let dx = state_diff(&sp[i], &m0);
                pp += w.wc[i] * dy * dy.transpose();
                cross += w.wc[i] * dx * dy.transpose();
            }
            // Noise accumulated along the mean path.
            let mut xm = m0;
            for _ in 0..nsteps {
                pp += process_noise(&xm, h, cfg);
                xm = propagate(&xm, h);
            }
            for i in 0..STATE_DIM {
                pp[(i, i)] += COV_JITTER;
            }
            pp = (pp + pp.transpose()) * 0.5;
            nodes.push(Node { time_s: z.time_s, m_pred: mp, p_pred: pp, cross, m: mp, p: pp });
        }
        let k = nodes.len() - 1;
        let (m, p) = (nodes[k].m, nodes[k].p);
        let sp = sigma_points(&m, &p, &w, z.time_s)?;
        let dim = z.rows.len();
        let is_angle: Vec<bool> = z.rows.iter().map(|r| ANGLES.contains(r)).collect();
        let hz: Vec<DVector<f64>> =
            sp.iter().map(|x| DVector::from_iterator(dim, z.rows.iter().map(|&r| x[r]))).collect();
        let dz = |a: &DVector<f64>, b: &DVector<f64>| {
            let mut d = a - b;
            for (i, &ang) in is_angle.iter().enumerate() {
                if ang {
                    d[i] = wrap_angle(d[i]);
                }
            }
            d
        };
        let mut zm = hz[0].clone();
        for (i, y) in hz.iter().enumerate().skip(1) {
            zm += w.wm[i] * dz(y, &hz[0]);
        }
        let mut s = z.r.clone();
        let mut pxz = DMatrix::<f64>::zeros(STATE_DIM, dim);
        for i in 0..hz.len() {
            let d = dz(&hz[i], &zm);
            let dx = state_diff(&sp[i], &m);
            s += w.wc[i] * &d * d.transpose();
            pxz += w.wc[i] * DVector::from_column_slice(dx.as_slice()) * d.transpose();
        }
        let Some(s_inv) = s.clone().try_inverse() else {
            if let Some(g) = gated.get_mut(z.source) {
                *g += 1;
            }
            continue;
        };
        let nu = dz(&z.z, &zm);
        let d2 = (nu.transpose() * &s_inv * &nu)[(0, 0)];
        if !d2.is_finite() || d2 > gate[dim.min(6)] {
            if let Some(g) = gated.get_mut(z.source) {
                *g += 1;
            }
            continue;
        }
        let kg = &pxz * &s_inv;
        let dxm = &kg * &nu;
        let mut m2 = m;
        for i in 0..STATE_DIM {
            m2[i] += dxm[i];
        }
        for &a in &ANGLES {
            m2[a] = wrap_angle(m2[a]);
        }
        let dp = &kg * &s * kg.transpose();
        let mut p2 = p;
        for i in 0..STATE_DIM {
            for j in 0..STATE_DIM {
                p2[(i, j)] -= dp[(i, j)];
            }
        }
        p2 = (p2 + p2.transpose()) * 0.5;
        nodes[k].m = m2;
        nodes[k].p = p2;
        if let Some(u) = used.get_mut(z.source) {
            *u += 1;
        }
    }
    // Unscented RTS smoother (backward pass).
    let n = nodes.len();
    let mut ms = vec![State::zeros(); n];
    let mut ps = vec![StateCov::zeros(); n];
    ms[n - 1] = nodes[n - 1].m;
    ps[n - 1] = nodes[n - 1].p;
    for k in (0..n - 1).rev() {
        let next = &nodes[k + 1];
        let Some(pinv) = next.p_pred.try_inverse() else {
            return Err(Error::NotPositiveDefinite { time_s: next.time_s });
        };
        let g = next.cross * pinv;
        let mut m = nodes[k].m + g * state_diff(&ms[k + 1], &next.m_pred);
        for &a in &ANGLES {
            m[a] = wrap_angle(m[a]);
        }
        let p = nodes[k].p + g * (ps[k + 1] - next.p_pred) * g.transpose();
        ms[k] = m;
        ps[k] = (p + p.transpose()) * 0.5;
    }
    Ok(Trajectory {
        times_s: nodes.iter().map(|n| n.time_s).collect(),
        means: ms,
        covs: ps,
        filtered_means: nodes.iter().map(|n| n.m).collect(),
        filtered_covs: nodes.iter().map(|n| n.p).collect(),
        gated_per_source: gated,
        used_per_source: used,
        longest_gap_s: longest_gap,
    })
}

/// WGS-84 geodetic to a local east-north-up frame anchored at `origin` (lat deg, lon deg, alt m).
pub fn geodetic_to_enu(lat_deg: f64, lon_deg: f64, alt_m: f64, origin: (f64, f64, f64)) -> Vector3<f64> {
    const A: f64 = 6_378_137.0;
    const F: f64 = 1.0 / 298.257_223_563;
    let e2 = F * (2.0 - F);
    let ecef = |lat: f64, lon: f64, h: f64| {
        let (sl, cl) = (lat.to_radians().sin(), lat.to_radians().cos());
        let (so, co) = (lon.to_radians().sin(), lon.to_radians().cos());
        let n = A / (1.0 - e2 * sl * sl).sqrt();
        Vector3::new((n + h) * cl * co, (n + h) * cl * so, (n * (1.0 - e2) + h) * sl)
    };
    let p = ecef(lat_deg, lon_deg, alt_m);
    let o = ecef(origin.0, origin.1, origin.2);
    let d = p - o;
    let (sl, cl) = (origin.0.to_radians().sin(), origin.0.to_radians().cos());
    let (so, co) = (origin.1.to_radians().sin(), origin.1.to_radians().cos());
    Vector3::new(
        -so * d.x + co * d.y,
        -sl * co * d.x - sl * so * d.y + cl * d.z,
        cl * co * d.x + cl * so * d.y + sl * d.z,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_quantiles_close_to_tables() {
        // Tables: chi2(0.9999; 1) = 15.14, (0.9999; 3) = 21.11, (0.99; 2) = 9.21.
        // The normal quantile approximation is good to ~5e-4 in z.
        assert!((chi2_quantile(1, 1e-4) - 15.14).abs() < 0.05);
        assert!((chi2_quantile(2, 1e-2) - 9.21).abs() < 0.01);
        assert!((chi2_quantile(3, 1e-4) - 21.11).abs() < 0.9);
        assert!((chi2_quantile(6, 1e-4) - 27.86).abs() < 0.9);
    }

    #[test]
    fn enu_of_small_offsets() {
        let o = (48.0, 11.0, 500.0);
        let p = geodetic_to_enu(48.0 + 1e-4, 11.0, 500.0, o);
        // 1e-4 deg of latitude is ~11.1 m north.
        assert!((p.y - 11.12).abs() < 0.05 && p.x.abs() < 1e-3 && p.z.abs() < 0.05);
        let q = geodetic_to_enu(48.0, 11.0 + 1e-4, 510.0, o);
        assert!((q.x - 7.45).abs() < 0.05 && (q.z - 10.0).abs() < 0.01);
    }

    #[test]
    fn ctrv_circle() {
        let mut x = State::zeros();
        x[V] = 2.0;
        x[W] = 0.5;
        let mut y = x;
        for _ in 0..100 {
            y = propagate(&y, 0.01);
        }
        // Radius v/omega = 4 m, after 0.5 rad of turn.
        let r = 4.0;
        assert!((y[PX] - r * 0.5f64.sin()).abs() < 1e-9);
        assert!((y[PY] - r * (1.0 - 0.5f64.cos())).abs() < 1e-9);
    }
}
