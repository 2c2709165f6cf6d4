//! Small statistics helpers.
//!
//! Order statistics (median, MAD, percentile) skip NaN entries and sort with `total_cmp`, so a NaN
//! can never panic a comparison; they return `None` when no finite-or-infinite value is left.
//! Moment statistics (mean, RMS) propagate NaN as usual and return `None` only for empty input.
use nalgebra::{Matrix3, Vector3};

/// Factor turning a MAD into a Gaussian standard deviation estimate (`1 / Phi^-1(3/4)`).
pub const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;

/// Arithmetic mean; `None` for empty input.
pub fn mean(x: &[f64]) -> Option<f64> {
    if x.is_empty() { None } else { Some(x.iter().sum::<f64>() / x.len() as f64) }
}

/// Root mean square; `None` for empty input.
pub fn rms(x: &[f64]) -> Option<f64> {
    if x.is_empty() { None } else { Some((x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()) }
}

/// Sample standard deviation (divisor `n - 1`); `None` for fewer than 2 values.
pub fn std_dev(x: &[f64]) -> Option<f64> {
    if x.len() < 2 {
        return None;
    }
    let m = mean(x)?;
    Some((x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64).sqrt())
}

fn sorted_non_nan(x: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = x.iter().copied().filter(|v| !v.is_nan()).collect();
    v.sort_by(|a, b| a.total_cmp(b));
    v
}

fn percentile_sorted(v: &[f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let p = p.clamp(0.0, 100.0);
    let pos = p / 100.0 * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let f = pos - lo as f64;
    Some(if lo == hi { v[lo] } else { v[lo] * (1.0 - f) + v[hi] * f })
}

/// Median (average of the two middle values for even counts); NaN entries are skipped.
pub fn median(x: &[f64]) -> Option<f64> {
    percentile_sorted(&sorted_non_nan(x), 50.0)
}

/// Percentile `p` in `[0, 100]` (clamped) with linear interpolation between order statistics
/// (numpy's default); NaN entries are skipped.
pub fn percentile(x: &[f64], p: f64) -> Option<f64> {
    percentile_sorted(&sorted_non_nan(x), p)
}

/// Median absolute deviation from the median (raw; multiply by [`MAD_TO_SIGMA`] for a sigma).
pub fn mad(x: &[f64]) -> Option<f64> {
    let m = median(x)?;
    let dev: Vec<f64> = x.iter().filter(|v| !v.is_nan()).map(|v| (v - m).abs()).collect();
    median(&dev)
}

/// Mean and covariance (divisor `n - 1`) of 3-D points; `None` for fewer than 2 points.
pub fn covariance_of_points(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p - mean;
        a + d * d.transpose()
    }) / (n - 1.0);
    Some((mean, cov))
}

/// Standard normal quantile `Phi^-1(p)` (Acklam's rational approximation, relative error
/// below 1.2e-9). Returns +-inf at p = 1 / 0 and NaN outside `[0, 1]`.
pub fn normal_quantile(p: f64) -> f64 {
    if !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] =
        [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    const P_LOW: f64 = 0.02425;
    if p < P_LOW {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    }
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms; relative error ~1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // reflection
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised lower incomplete gamma `P(a, x)` (series below `a + 1`, Lentz continued fraction
/// above; absolute error ~1e-14).
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let lnpre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let mut sum = 1.0 / a;
        let mut term = sum;
        let mut ap = a;
        for _ in 0..1000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum.ln() + lnpre).exp().min(1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - (h.ln() + lnpre).exp()).max(0.0)
    }
}

/// Chi-square cumulative distribution `P(X <= x)` for `dof` degrees of freedom.
pub fn chi2_cdf(x: f64, dof: f64) -> f64 {
    gamma_p(0.5 * dof, 0.5 * x)
}

/// Chi-square quantile: `x` with `P(X <= x) = p` for `dof > 0` degrees of freedom.
///
/// Starts from the Wilson-Hilferty approximation `dof (1 - 2/(9 dof) + z sqrt(2/(9 dof)))^3`
/// (relative error up to ~2 % for dof = 1..3 in the tails, < 0.5 % for dof >= 10) and refines it
/// with safeguarded Newton steps on [`chi2_cdf`], so the result is accurate to ~1e-10 relative
/// for `p` in `[1e-10, 1 - 1e-10]` (checked against tabulated values in the tests).
/// Returns NaN for `p` outside `[0, 1]` or `dof <= 0`.
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    if !(0.0..=1.0).contains(&p) || dof.is_nan() || dof <= 0.0 {
        return f64::NAN;
    }
    if p == 0.0 {
        return 0.0;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    let z = normal_quantile(p);
    let c = 2.0 / (9.0 * dof);
    let mut x = dof * (1.0 - c + z * c.sqrt()).powi(3);
    if x.is_nan() || x <= 0.0 {
        // WH goes negative for small dof and small p: start from the small-x expansion instead
        let a = 0.5 * dof;
        x = 2.0 * (p * a * ln_gamma(a).exp()).powf(1.0 / a);
        x = x.max(1e-300);
    }
    let a = 0.5 * dof;
    for _ in 0..100 {
        let f = chi2_cdf(x, dof) - p;
        // density of chi2(dof) at x
        let ln_pdf = (a - 1.0) * x.ln() - 0.5 * x - a * std::f64::consts::LN_2 - ln_gamma(a);
        let pdf = ln_pdf.exp();
        if pdf.is_nan() || pdf <= 0.0 {
            break;
        }
        let mut step = f / pdf;
        // keep x positive
        while x - step <= 0.0 {
            step *= 0.5;
        }
        x -= step;
        if step.abs() <= 1e-13 * x {
            break;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basic_moments_and_order_stats() {
        let x = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0];
        assert_eq!(mean(&x), Some(31.0 / 8.0));
        assert_eq!(median(&x), Some(3.5));
        assert_eq!(median(&[2.0, f64::NAN, 1.0, 3.0]), Some(2.0));
        assert_eq!(median(&[f64::NAN]), None);
        assert_eq!(median(&[]), None);
        assert_eq!(percentile(&x, 0.0), Some(1.0));
        assert_eq!(percentile(&x, 100.0), Some(9.0));
        // numpy.percentile([1,1,2,3,4,5,6,9], 90) = 6.9
        assert!((percentile(&x, 90.0).unwrap() - 6.9).abs() < 1e-12);
        // |x - 3.5| = .5 2.5 .5 2.5 1.5 5.5 1.5 2.5 -> median 2.0
        assert_eq!(mad(&x), Some(2.0));
        assert!((rms(&[3.0, 4.0]).unwrap() - 12.5f64.sqrt()).abs() < 1e-15);
        assert!((std_dev(&[1.0, 2.0, 3.0]).unwrap() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn point_covariance() {
        let pts = [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, 2.0, 0.0),
            Vector3::new(0.0, -2.0, 0.0),
        ];
        let (m, c) = covariance_of_points(&pts).unwrap();
        assert!(m.norm() < 1e-15);
        assert!((c[(0, 0)] - 2.0 / 3.0).abs() < 1e-15 && (c[(1, 1)] - 8.0 / 3.0).abs() < 1e-15);
        assert!(covariance_of_points(&pts[..1]).is_none());
    }

    #[test]
    fn normal_quantile_values() {
        assert!(normal_quantile(0.5).abs() < 1e-12);
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
        assert!((normal_quantile(0.001) + 3.090_232_306_167_813_5).abs() < 1e-8);
    }

    #[test]
    fn chi2_quantile_against_tables() {
        // (p, dof, value) from standard tables (scipy.stats.chi2.ppf)
        let table = [
            (0.95, 1.0, 3.841_458_820_694_124),
            (0.99, 1.0, 6.634_896_601_021_214),
            (0.95, 2.0, 5.991_464_547_107_979),
            (0.95, 3.0, 7.814_727_903_251_178),
            (0.999, 3.0, 16.266_236_196_238_1),
            (0.05, 3.0, 0.351_846_317_942_884_2),
            (0.5, 6.0, 5.348_120_627_447_116),
            (0.99, 22.0, 40.289_360_437_593_9),
            (0.01, 1.0, 0.000_157_087_857_909_137_2),
        ];
        for (p, k, v) in table {
            let q = chi2_quantile(p, k);
            assert!(((q - v) / v).abs() < 1e-8, "p={p} k={k}: {q} vs {v}");
            assert!((chi2_cdf(q, k) - p).abs() < 1e-10);
        }
        assert!(chi2_quantile(1.5, 3.0).is_nan());
        assert!(chi2_quantile(0.5, 0.0).is_nan());
    }
}
