//! Robust losses for M-estimation / iteratively reweighted least squares (IRLS).
//!
//! For a scalar residual `r` (already whitened, i.e. in units of its standard deviation),
//! `rho(r)` is the loss with `rho(r) ~= r^2 / 2` near zero, and `weight(r) = rho'(r) / r` is the IRLS
//! weight: minimising `sum_i rho(r_i)` is done by repeatedly solving the weighted least-squares
//! problem `sum_i weight(r_i) r_i^2 / 2`. For a vector residual use its norm as `r`.
//! Non-finite residuals get weight 0 so a NaN cannot poison a solve.

/// Huber tuning constant with 95 % efficiency at the Gaussian.
pub const HUBER_95: f64 = 1.345;
/// Cauchy tuning constant with 95 % efficiency at the Gaussian.
pub const CAUCHY_95: f64 = 2.3849;
/// Tukey biweight tuning constant with 95 % efficiency at the Gaussian.
pub const TUKEY_95: f64 = 4.6851;

/// A robust loss with its scale parameter (same unit as the residual).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum RobustLoss {
    /// Plain least squares: `rho = r^2/2`, `weight = 1`.
    #[default]
    Trivial,
    /// Quadratic up to `k`, linear beyond.
    Huber {
        /// transition point
        k: f64,
    },
    /// `c^2/2 ln(1 + (r/c)^2)`: redescending influence, never zero weight.
    Cauchy {
        /// scale
        c: f64,
    },
    /// Tukey biweight: zero weight beyond `c`.
    Tukey {
        /// rejection point
        c: f64,
    },
}

impl RobustLoss {
    /// The loss `rho(r)`.
    pub fn rho(&self, r: f64) -> f64 {
        let a = r.abs();
        match *self {
            RobustLoss::Trivial => 0.5 * r * r,
            RobustLoss::Huber { k } => {
                if a <= k {
                    0.5 * r * r
                } else {
                    k * (a - 0.5 * k)
                }
            }
            RobustLoss::Cauchy { c } => 0.5 * c * c * (r / c).powi(2).ln_1p(),
            RobustLoss::Tukey { c } => {
                let c2 = c * c / 6.0;
                if a <= c {
                    let u = 1.0 - (r / c).powi(2);
                    c2 * (1.0 - u * u * u)
                } else {
                    c2
                }
            }
        }
    }

    /// IRLS weight `rho'(r)/r` in `[0, 1]`; 0 for a non-finite residual.
    pub fn weight(&self, r: f64) -> f64 {
        if !r.is_finite() {
            return 0.0;
        }
        let a = r.abs();
        match *self {
            RobustLoss::Trivial => 1.0,
            RobustLoss::Huber { k } => {
                if a <= k {
                    1.0
                } else {
                    k / a
                }
            }
            RobustLoss::Cauchy { c } => 1.0 / (1.0 + (r / c).powi(2)),
            RobustLoss::Tukey { c } => {
                if a <= c {
                    let u = 1.0 - (r / c).powi(2);
                    u * u
                } else {
                    0.0
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [RobustLoss; 4] = [
        RobustLoss::Trivial,
        RobustLoss::Huber { k: HUBER_95 },
        RobustLoss::Cauchy { c: CAUCHY_95 },
        RobustLoss::Tukey { c: TUKEY_95 },
    ];

    #[test]
    fn weight_is_derivative_over_r() {
        for loss in ALL {
            for &r in &[-7.0, -3.0, -1.0, -0.2, 0.3, 1.2, 2.0, 4.0, 6.0] {
                let h = 1e-6;
                let d = (loss.rho(r + h) - loss.rho(r - h)) / (2.0 * h);
                assert!((d / r - loss.weight(r)).abs() < 1e-6, "{loss:?} at {r}");
            }
        }
    }

    #[test]
    fn quadratic_near_zero_and_shapes() {
        for loss in ALL {
            assert!((loss.rho(1e-3) - 0.5e-6).abs() < 1e-12);
            assert!((loss.weight(0.0) - 1.0).abs() < 1e-12);
            assert_eq!(loss.weight(f64::NAN), 0.0);
        }
        assert_eq!(RobustLoss::Tukey { c: 2.0 }.weight(3.0), 0.0);
        assert!((RobustLoss::Huber { k: 1.0 }.weight(4.0) - 0.25).abs() < 1e-15);
        assert!((RobustLoss::Cauchy { c: 1.0 }.weight(1.0) - 0.5).abs() < 1e-15);
        // Tukey rho is flat beyond c
        let t = RobustLoss::Tukey { c: 2.0 };
        assert_eq!(t.rho(5.0), t.rho(50.0));
    }
}
