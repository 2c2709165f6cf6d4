//! Test helpers for downstream crates (feature `testing`): numeric Jacobians by central
//! differences and a checker comparing them with analytic ones.
use crate::lm::LeastSquaresProblem;
use nalgebra::{DMatrix, DVector};

/// Default central-difference step: ~cbrt(machine epsilon) times a unit scale, which balances
/// truncation O(h^2) and round-off O(eps/h) errors for functions of order 1.
pub const DEFAULT_STEP: f64 = 6e-6;

/// Outcome of [`check_jacobian`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JacobianCheck {
    /// Largest `|analytic - numeric|` over the entries.
    pub max_abs_error: f64,
    /// Largest `|analytic - numeric| / max(|analytic|, |numeric|, scale_floor)` over the entries.
    pub max_rel_error: f64,
    /// `(row, col)` of the largest absolute error.
    pub worst_entry: (usize, usize),
}

impl JacobianCheck {
    /// True if either the absolute or the relative error is within its tolerance.
    pub fn passes(&self, abs_tol: f64, rel_tol: f64) -> bool {
        self.max_abs_error <= abs_tol || self.max_rel_error <= rel_tol
    }
}

/// Central-difference Jacobian of `f` at `x` (Euclidean), step `h` per coordinate.
pub fn numeric_jacobian<F>(f: F, x: &DVector<f64>, h: f64) -> DMatrix<f64>
where
    F: Fn(&DVector<f64>) -> DVector<f64>,
{
    let f0 = f(x);
    let mut j = DMatrix::zeros(f0.len(), x.len());
    let mut xp = x.clone();
    for k in 0..x.len() {
        xp[k] = x[k] + h;
        let fp = f(&xp);
        xp[k] = x[k] - h;
        let fm = f(&xp);
        xp[k] = x[k];
        j.set_column(k, &((fp - fm) / (2.0 * h)));
    }
    j
}

/// Compare two Jacobians entry by entry. `scale_floor` keeps the relative error of entries that
/// are ~0 in both from exploding (use the typical magnitude of the Jacobian, e.g. 1e-6).
/// Mismatched shapes give infinite errors.
pub fn check_jacobian(analytic: &DMatrix<f64>, numeric: &DMatrix<f64>, scale_floor: f64) -> JacobianCheck {
    if analytic.shape() != numeric.shape() {
        return JacobianCheck { max_abs_error: f64::INFINITY, max_rel_error: f64::INFINITY, worst_entry: (0, 0) };
    }
    let mut out = JacobianCheck { max_abs_error: 0.0, max_rel_error: 0.0, worst_entry: (0, 0) };
    for c in 0..analytic.ncols() {
        for r in 0..analytic.nrows() {
            let (a, n) = (analytic[(r, c)], numeric[(r, c)]);
            let e = (a - n).abs();
            // NaN on either side counts as an infinite error
            let e = if e.is_nan() { f64::INFINITY } else { e };
            let rel = e / a.abs().max(n.abs()).max(scale_floor);
            if e > out.max_abs_error {
                out.max_abs_error = e;
                out.worst_entry = (r, c);
            }
            out.max_rel_error = out.max_rel_error.max(rel);
        }
    }
    out
}

/// Check a [`LeastSquaresProblem`]'s analytic Jacobian at `x` against central differences
/// through its retraction. `None` if the problem has no analytic Jacobian.
pub fn check_problem_jacobian<P: LeastSquaresProblem>(
    problem: &P,
    x: &P::Params,
    h: f64,
    scale_floor: f64,
) -> Option<JacobianCheck> {
    let analytic = problem.jacobian(x)?;
    let numeric = crate::lm::numeric_jacobian(problem, x, h);
    Some(check_jacobian(&analytic, &numeric, scale_floor))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numeric_matches_known_and_checker_flags_errors() {
        let f = |x: &DVector<f64>| DVector::from_vec(vec![x[0] * x[1], x[0].sin(), x[1].powi(3)]);
        let x: DVector<f64> = DVector::from_vec(vec![0.7, -1.2]);
        let analytic = DMatrix::from_row_slice(3, 2, &[x[1], x[0], x[0].cos(), 0.0, 0.0, 3.0 * x[1] * x[1]]);
        let num = numeric_jacobian(f, &x, DEFAULT_STEP);
        let ok = check_jacobian(&analytic, &num, 1e-6);
        assert!(ok.passes(1e-8, 1e-8), "{ok:?}");
        let mut wrong = analytic.clone();
        wrong[(2, 1)] *= 1.01;
        let bad = check_jacobian(&wrong, &num, 1e-6);
        assert!(!bad.passes(1e-6, 1e-6));
        assert_eq!(bad.worst_entry, (2, 1));
        let shape = check_jacobian(&analytic, &DMatrix::zeros(2, 2), 1e-6);
        assert!(shape.max_abs_error.is_infinite());
    }
}
