//! A dense Levenberg-Marquardt solver for small problems (up to a few hundred parameters),
//! on manifolds and with an optional robust loss.
//!
//! The problem supplies residuals `r(x)` (whitened: in units of their standard deviation when
//! the covariance is to be meaningful), optionally an analytic Jacobian `J = dr/d delta` taken
//! with respect to the tangent update `delta` of [`LeastSquaresProblem::retract`], and the
//! retraction itself (`x + delta` for vectors, `R * exp(delta)` for rotations, ...).
//! Without an analytic Jacobian (or with [`LmConfig::numeric_jacobian`]) central differences
//! through `retract` are used.
//!
//! Cost: `sum_i rho(r_i)` with the loss of [`LmConfig::loss`] (`r^2/2` for the trivial loss).
//! Each iteration solves `(J^T W J + lambda D) delta = -J^T W r` with IRLS weights `W` and
//! Marquardt scaling `D = diag(J^T W J)` (clamped from below), accepts the step if the cost
//! decreases (then `lambda /= lambda_down`), otherwise raises `lambda` and retries.
//!
//! Covariance: `sigma^2 (J^T W J)^-1` at the solution with
//! `sigma^2 = sum_i w_i r_i^2 / (m - n)` (m residuals, n tangent parameters, `dof = m - n`).
//! For residuals already whitened by a known noise, [`LmReport::covariance_unscaled`] is the
//! covariance and `sigma^2 ~= 1` is a consistency check.
use crate::Error;
use crate::robust::RobustLoss;
use nalgebra::{DMatrix, DVector};

/// A least-squares problem over parameters of type `Params` with an `n`-dimensional tangent.
pub trait LeastSquaresProblem {
    /// Parameter type (a vector, rotations, a struct of several blocks...).
    type Params: Clone;
    /// Dimension `n` of the tangent update.
    fn num_params(&self) -> usize;
    /// Residual vector at `x` (fixed length `m` for all `x`). Non-finite entries make a step
    /// rejected (or an error at the initial point).
    fn residuals(&self, x: &Self::Params) -> DVector<f64>;
    /// Analytic `m x n` Jacobian with respect to the tangent update at `delta = 0`;
    /// `None` (the default) asks the solver for a numeric one.
    fn jacobian(&self, _x: &Self::Params) -> Option<DMatrix<f64>> {
        None
    }
    /// Apply a tangent update: `x [+] delta`.
    fn retract(&self, x: &Self::Params, delta: &DVector<f64>) -> Self::Params;
}

/// Why the solver stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// Max-abs gradient `|J^T W r|_inf` fell below [`LmConfig::gradient_tol`].
    GradientConverged,
    /// Step norm fell below [`LmConfig::step_tol`].
    StepConverged,
    /// Relative cost decrease of an accepted step fell below [`LmConfig::cost_tol`].
    CostConverged,
    /// [`LmConfig::max_iterations`] reached.
    MaxIterations,
    /// No step decreased the cost before lambda exceeded [`LmConfig::max_lambda`]
    /// (usually at a minimum already reached to round-off, or a degenerate problem).
    NoProgress,
    /// The problem has no residuals or no parameters.
    Trivial,
}

impl Termination {
    /// True for the converged variants (gradient, step, cost, trivial).
    pub fn is_converged(&self) -> bool {
        matches!(
            self,
            Termination::GradientConverged
                | Termination::StepConverged
                | Termination::CostConverged
                | Termination::Trivial
        )
    }
}

/// Solver settings.
#[derive(Clone, Debug)]
pub struct LmConfig {
    /// Maximum number of outer iterations (Jacobian evaluations).
    pub max_iterations: usize,
    /// Stop when `|J^T W r|_inf <= gradient_tol`.
    pub gradient_tol: f64,
    /// Stop when `|delta|_2 <= step_tol` (absolute, in tangent units).
    pub step_tol: f64,
    /// Stop when an accepted step decreases the cost by less than `cost_tol * cost`.
    pub cost_tol: f64,
    /// Initial damping.
    pub initial_lambda: f64,
    /// Factor applied to lambda after a rejected step.
    pub lambda_up: f64,
    /// Divisor applied to lambda after an accepted step.
    pub lambda_down: f64,
    /// Give up (`NoProgress`) when lambda exceeds this.
    pub max_lambda: f64,
    /// Use central differences even if the problem provides a Jacobian.
    pub numeric_jacobian: bool,
    /// Step of the central differences (tangent units).
    pub numeric_step: f64,
    /// Robust loss applied to each residual component (IRLS weights).
    pub loss: RobustLoss,
}

impl Default for LmConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            gradient_tol: 1e-10,
            step_tol: 1e-12,
            cost_tol: 1e-14,
            initial_lambda: 1e-3,
            lambda_up: 10.0,
            lambda_down: 3.0,
            max_lambda: 1e12,
            numeric_jacobian: false,
            numeric_step: 1e-6,
            loss: RobustLoss::Trivial,
        }
    }
}

/// Result of [`solve`].
#[derive(Clone, Debug)]
pub struct LmReport<P> {
    /// Final parameters.
    pub params: P,
    /// Final cost `sum rho(r_i)`.
    pub cost: f64,
    /// Cost at the initial point.
    pub initial_cost: f64,
    /// Cost after each accepted step, starting with the initial cost.
    pub cost_history: Vec<f64>,
    /// Outer iterations done.
    pub iterations: usize,
    /// Why the solver stopped.
    pub termination: Termination,
    /// Final residuals.
    pub residuals: DVector<f64>,
    /// Residual degrees of freedom `m - n` (0 when `m <= n`).
    pub dof: usize,
    /// `sum w_i r_i^2 / dof`; `None` when `dof == 0`.
    pub sigma2: Option<f64>,
    /// `(J^T W J)^-1` at the solution; `None` if singular (unobservable directions).
    pub covariance_unscaled: Option<DMatrix<f64>>,
    /// `sigma2 * (J^T W J)^-1`; `None` if singular or `dof == 0`.
    pub covariance: Option<DMatrix<f64>>,
}

fn cost_of(r: &DVector<f64>, loss: &RobustLoss) -> f64 {
    r.iter().map(|&x| loss.rho(x)).sum()
}

/// Central-difference Jacobian through the problem's retraction.
pub fn numeric_jacobian<P: LeastSquaresProblem>(problem: &P, x: &P::Params, step: f64) -> DMatrix<f64> {
    let n = problem.num_params();
    let r0 = problem.residuals(x);
    let mut j = DMatrix::zeros(r0.len(), n);
    let mut d = DVector::zeros(n);
    for k in 0..n {
        d[k] = step;
        let rp = problem.residuals(&problem.retract(x, &d));
        d[k] = -step;
        let rm = problem.residuals(&problem.retract(x, &d));
        d[k] = 0.0;
        if rp.len() == r0.len() && rm.len() == r0.len() {
            j.set_column(k, &((rp - rm) / (2.0 * step)));
        }
    }
    j
}

fn jacobian_at<P: LeastSquaresProblem>(
    problem: &P,
    x: &P::Params,
    cfg: &LmConfig,
    m: usize,
) -> Result<DMatrix<f64>, Error> {
    let n = problem.num_params();
    let j = if cfg.numeric_jacobian {
        numeric_jacobian(problem, x, cfg.numeric_step)
    } else {
        match problem.jacobian(x) {
            Some(j) => j,
            None => numeric_jacobian(problem, x, cfg.numeric_step),
        }
    };
    if j.nrows() != m || j.ncols() != n {
        return Err(Error::JacobianShape { rows: j.nrows(), cols: j.ncols(), expected_rows: m, expected_cols: n });
    }
    Ok(j)
}

fn normal_equations(j: &DMatrix<f64>, r: &DVector<f64>, loss: &RobustLoss) -> (DMatrix<f64>, DVector<f64>, f64) {
    let w = DVector::from_iterator(r.len(), r.iter().map(|&x| loss.weight(x)));
    let mut jw = j.clone();
    for (i, mut row) in jw.row_iter_mut().enumerate() {
        row *= w[i];
    }
    let h = jw.transpose() * j;
    let g = jw.transpose() * r;
    let wrr = r.iter().zip(w.iter()).map(|(a, b)| a * a * b).sum();
    (h, g, wrr)
}

/// Minimise the problem from `initial`.
///
/// Errors only for unusable input: wrong residual/Jacobian sizes or a non-finite initial cost.
/// Slow or failed convergence is reported in [`LmReport::termination`].
pub fn solve<P: LeastSquaresProblem>(
    problem: &P,
    initial: P::Params,
    cfg: &LmConfig,
) -> Result<LmReport<P::Params>, Error> {
    let n = problem.num_params();
    let mut x = initial;
    let mut r = problem.residuals(&x);
    let m = r.len();
    let mut cost = cost_of(&r, &cfg.loss);
    if !cost.is_finite() {
        return Err(Error::NonFiniteCost { iteration: 0 });
    }
    let initial_cost = cost;
    let mut history = vec![cost];
    let mut lambda = cfg.initial_lambda;
    let mut termination = Termination::MaxIterations;
    let mut iterations = 0;
    if n == 0 || m == 0 {
        termination = Termination::Trivial;
    } else {
        'outer: for it in 0..cfg.max_iterations {
            iterations = it + 1;
            let j = jacobian_at(problem, &x, cfg, m)?;
            let (h, g, _) = normal_equations(&j, &r, &cfg.loss);
            if !g.iter().all(|v| v.is_finite()) {
                return Err(Error::NonFiniteCost { iteration: it });
            }
            if g.amax() <= cfg.gradient_tol {
                termination = Termination::GradientConverged;
                break;
            }
            let diag_floor = 1e-12 * h.diagonal().amax().max(1e-300);
            loop {
                let mut a = h.clone();
                for k in 0..n {
                    a[(k, k)] += lambda * h[(k, k)].max(diag_floor);
                }
                let delta = match a.cholesky() {
                    Some(ch) => -ch.solve(&g),
                    None => {
                        lambda *= cfg.lambda_up;
                        if lambda > cfg.max_lambda {
                            termination = Termination::NoProgress;
                            break 'outer;
                        }
                        continue;
                    }
                };
                if delta.norm() <= cfg.step_tol {
                    termination = Termination::StepConverged;
                    break 'outer;
                }
                let x_new = problem.retract(&x, &delta);
                let r_new = problem.residuals(&x_new);
                let cost_new = if r_new.len() == m { cost_of(&r_new, &cfg.loss) } else { f64::NAN };
                if cost_new.is_finite() && cost_new < cost {
                    let rel = (cost - cost_new) / cost.max(f64::MIN_POSITIVE);
                    x = x_new;
                    r = r_new;
                    cost = cost_new;
                    history.push(cost);
                    lambda = (lambda / cfg.lambda_down).max(1e-15);
                    if rel <= cfg.cost_tol {
                        termination = Termination::CostConverged;
                        break 'outer;
                    }
                    break;
                }
                lambda *= cfg.lambda_up;
                if lambda > cfg.max_lambda {
                    termination = Termination::NoProgress;
                    break 'outer;
                }
            }
        }
    }
    let dof = m.saturating_sub(n);
    let (covariance_unscaled, sigma2) = if n > 0 && m > 0 {
        let j = jacobian_at(problem, &x, cfg, m)?;
        let (h, _, wrr) = normal_equations(&j, &r, &cfg.loss);
        let cov = h.cholesky().map(|c| c.inverse());
        (cov, if dof > 0 { Some(wrr / dof as f64) } else { None })
    } else {
        (None, None)
    };
    let covariance = match (&covariance_unscaled, sigma2) {
        (Some(c), Some(s)) => Some(c * s),
        _ => None,
    };
    Ok(LmReport {
        params: x,
        cost,
        initial_cost,
        cost_history: history,
        iterations,
        termination,
        residuals: r,
        dof,
        sigma2,
        covariance_unscaled,
        covariance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3;
    use nalgebra::{Rotation3, Vector3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Fit y = a exp(b t) (Euclidean parameters).
    struct ExpFit {
        t: Vec<f64>,
        y: Vec<f64>,
        analytic: bool,
    }
    impl LeastSquaresProblem for ExpFit {
        type Params = DVector<f64>;
        fn num_params(&self) -> usize {
            2
        }
        fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
            DVector::from_iterator(self.t.len(), self.t.iter().zip(&self.y).map(|(t, y)| x[0] * (x[1] * t).exp() - y))
        }
        fn jacobian(&self, x: &DVector<f64>) -> Option<DMatrix<f64>> {
            if !self.analytic {
                return None;
            }
            let mut j = DMatrix::zeros(self.t.len(), 2);
            for (i, t) in self.t.iter().enumerate() {
                let e = (x[1] * t).exp();
                j[(i, 0)] = e;
                j[(i, 1)] = x[0] * t * e;
            }
            Some(j)
        }
        fn retract(&self, x: &DVector<f64>, d: &DVector<f64>) -> DVector<f64> {
            x + d
        }
    }

    fn exp_data(noise: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.05).collect();
        let y = t.iter().map(|t| 2.0 * (-1.3 * t).exp() + noise * (rng.random::<f64>() - 0.5) * 12f64.sqrt()).collect();
        (t, y)
    }

    #[test]
    fn exp_fit_converges_analytic_and_numeric() {
        let (t, y) = exp_data(0.0, 1);
        for analytic in [true, false] {
            let p = ExpFit { t: t.clone(), y: y.clone(), analytic };
            let rep = solve(&p, DVector::from_vec(vec![1.0, 0.0]), &LmConfig::default()).unwrap();
            assert!(rep.termination.is_converged(), "{:?}", rep.termination);
            assert!((rep.params[0] - 2.0).abs() < 1e-8 && (rep.params[1] + 1.3).abs() < 1e-8);
            assert!(rep.cost_history.windows(2).all(|w| w[1] <= w[0]));
        }
    }

    #[test]
    fn covariance_matches_monte_carlo_spread() {
        // uniform noise with std 0.01: the sigma^2 estimate must be ~1e-4 and the predicted std of
        // the parameters must match the spread over seeds to within the MC error (~15 % for 40 runs)
        let mut est_b = Vec::new();
        let mut pred = Vec::new();
        for seed in 0..40 {
            let (t, y) = exp_data(0.01, seed);
            let p = ExpFit { t, y, analytic: true };
            let rep = solve(&p, DVector::from_vec(vec![1.5, -1.0]), &LmConfig::default()).unwrap();
            let s2 = rep.sigma2.unwrap();
            assert!(s2 > 0.5e-4 && s2 < 2e-4, "{s2}");
            assert_eq!(rep.dof, 48);
            est_b.push(rep.params[1]);
            pred.push(rep.covariance.unwrap()[(1, 1)].sqrt());
        }
        let mean = est_b.iter().sum::<f64>() / 40.0;
        let sd = (est_b.iter().map(|b| (b - mean).powi(2)).sum::<f64>() / 39.0).sqrt();
        let pred_sd = pred.iter().sum::<f64>() / 40.0;
        assert!((sd / pred_sd - 1.0).abs() < 0.3, "{sd} vs {pred_sd}");
    }

    /// Find the rotation that maps a set of vectors onto another (manifold parameters).
    struct RotFit {
        a: Vec<Vector3<f64>>,
        b: Vec<Vector3<f64>>,
    }
    impl LeastSquaresProblem for RotFit {
        type Params = Rotation3<f64>;
        fn num_params(&self) -> usize {
            3
        }
        fn residuals(&self, r: &Rotation3<f64>) -> DVector<f64> {
            let mut out = DVector::zeros(3 * self.a.len());
            for (i, (a, b)) in self.a.iter().zip(&self.b).enumerate() {
                out.fixed_rows_mut::<3>(3 * i).copy_from(&(r * a - b));
            }
            out
        }
        fn jacobian(&self, r: &Rotation3<f64>) -> Option<DMatrix<f64>> {
            let mut j = DMatrix::zeros(3 * self.a.len(), 3);
            for (i, a) in self.a.iter().enumerate() {
                // d(R exp(w) a)/dw = -R [a]x
                j.fixed_view_mut::<3, 3>(3 * i, 0).copy_from(&(-r.matrix() * so3::hat(a)));
            }
            Some(j)
        }
        fn retract(&self, r: &Rotation3<f64>, d: &DVector<f64>) -> Rotation3<f64> {
            so3::plus(r, &Vector3::new(d[0], d[1], d[2]))
        }
    }

    #[test]
    fn rotation_fit_on_manifold_with_outlier_and_huber() {
        let truth = so3::exp(&Vector3::new(0.5, -1.0, 2.0));
        let a: Vec<Vector3<f64>> =
            (0..10).map(|i| Vector3::new((i as f64).sin(), (i as f64 * 0.7).cos(), 0.3 * i as f64 - 1.0)).collect();
        let mut b: Vec<Vector3<f64>> = a.iter().map(|v| truth * v).collect();
        let p = RotFit { a: a.clone(), b: b.clone() };
        let rep = solve(&p, Rotation3::identity(), &LmConfig::default()).unwrap();
        assert!(so3::angle_between(&rep.params, &truth) < 1e-9);
        // one gross outlier: Huber keeps the error small, plain LS does not
        b[3] += Vector3::new(5.0, 0.0, 0.0);
        let p = RotFit { a, b };
        let plain = solve(&p, Rotation3::identity(), &LmConfig::default()).unwrap();
        let cfg = LmConfig { loss: RobustLoss::Tukey { c: 1.0 }, ..LmConfig::default() };
        let robust = solve(&p, plain.params, &cfg).unwrap();
        let e_plain = so3::angle_between(&plain.params, &truth);
        let e_robust = so3::angle_between(&robust.params, &truth);
        assert!(e_robust < 1e-6 && e_plain > 1e-2, "{e_robust} {e_plain}");
    }

    #[test]
    fn bad_sizes_and_nan_are_errors() {
        struct Bad;
        impl LeastSquaresProblem for Bad {
            type Params = DVector<f64>;
            fn num_params(&self) -> usize {
                2
            }
            fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
                DVector::from_vec(vec![x[0], x[1], f64::NAN])
            }
            fn jacobian(&self, _x: &DVector<f64>) -> Option<DMatrix<f64>> {
                Some(DMatrix::zeros(2, 2))
            }
            fn retract(&self, x: &DVector<f64>, d: &DVector<f64>) -> DVector<f64> {
                x + d
            }
        }
        assert!(matches!(solve(&Bad, DVector::zeros(2), &LmConfig::default()), Err(Error::NonFiniteCost { .. })));
    }
}
