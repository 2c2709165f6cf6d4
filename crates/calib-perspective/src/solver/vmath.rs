//! Branch-free elementary functions that the compiler can vectorise (libm's are calls, one
//! lane at a time). General helpers: candidates to move to calib-core.

/// `ln(1 + t)` for `t >= 0` (finite), within a few ulp of [`f64::ln_1p`], with no branch or
/// call, so that loops over it vectorise (the Cauchy cost of every pixel).
///
/// `u = 1 + t = m·2^e` with `m ∈ [√½, √2)`; `ln m = 2 atanh(z)`, `z = (m − 1)/(m + 1)`,
/// `|z| ≤ 0.1716`, by its series to z²³ (truncation < 1e-19 relative); then Goldberg's
/// correction `ln(u)·t/(u − 1)` recovers the digits that rounding `1 + t` lost.
#[inline(always)]
pub(crate) fn ln_1p(t: f64) -> f64 {
    // ln 2 = LN2_HI + LN2_LO, the high part with 11 trailing zero bits (e·LN2_HI is exact).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const SQRT2: f64 = std::f64::consts::SQRT_2;
    let u = 1.0 + t;
    let bits = u.to_bits();
    // Exponent as a float without an integer conversion: 2^52 + e_biased, minus 2^52.
    let eb = f64::from_bits((bits >> 52) | 0x4330_0000_0000_0000) - 4_503_599_627_370_496.0;
    let m1 = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    // m ∈ [√½, √2): halve the mantissa above √2 (multiplications, no select of values).
    let big = f64::from(u8::from(m1 > SQRT2));
    let m = m1 * (1.0 - 0.5 * big);
    let e = eb - 1023.0 + big;
    // One division for z = (m − 1)/(m + 1) and the correction t/(u − 1) (1 where u = 1).
    let den = u - 1.0;
    let one = f64::from(u8::from(den == 0.0));
    let den_s = den + one;
    let t_s = t * (1.0 - one) + one;
    let rcp = 1.0 / ((m + 1.0) * den_s);
    let z = (m - 1.0) * den_s * rcp;
    let corr = t_s * (m + 1.0) * rcp;
    let z2 = z * z;
    // Σ z^(2k)/(2k + 1), k = 0..11 (Horner).
    let mut p = 1.0 / 23.0;
    for k in (0..11).rev() {
        p = p * z2 + 1.0 / (2 * k + 1) as f64;
    }
    let ln_m = 2.0 * z * p;
    let ln_u = e * LN2_HI + (e * LN2_LO + ln_m);
    // u = 1: ln_u = 0 and the result is t.
    ln_u * corr + one * t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against libm over the range of the Cauchy cost's arguments (0 to the largest scaled
    /// residual, ~(2/σ)²/c² ≈ 5e3): measured ≤ 4.2e-16 relative (about 2 ulp: rounding of the
    /// series and of the correction); 1e-15 allows 4.5 ulp, and any formula or coefficient
    /// error would be ≫ 1e-12.
    #[test]
    fn ln_1p_matches_libm() {
        let mut worst = 0.0f64;
        let mut n = 0;
        let mut t = 1e-300;
        while t < 1e6 {
            for s in [1.0, 1.37, 2.9, 7.3] {
                let x = t * s;
                let (a, b) = (ln_1p(x), x.ln_1p());
                worst = worst.max((a - b).abs() / b.abs());
                n += 1;
            }
            t *= 1.5;
        }
        assert_eq!(ln_1p(0.0), 0.0);
        assert!(n > 1500);
        assert!(worst <= 1e-15, "worst relative error {worst:e}");
    }
}
