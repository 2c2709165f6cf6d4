//! Recovery from synthetic ground truth (spec C.9 / C.10 scenarios).
mod common;

use calib_imu::{Calibrator, Config, Refusal, SetRejection, TrustedAccel};
use calib_synth::imu::{ImuScenario, generate_recording, generate_sets};
use common::{c7_rms, feed, median, solve_sets};

/// Benign scenario, M = 24 sets of n = 100: the spec's target (C.10) is <= 0.1 sigma for both
/// sensors (its prototype: 0.070 / 0.064 median), covariance within 5 % and dip error 0.004 deg.
#[test]
fn benign_m24_n100_meets_spec_targets() {
    let sc = ImuScenario::benign(24, 100);
    let (mut acc, mut mag, mut dip) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 0..5 {
        let data = generate_sets(&sc, 100, seed);
        let rep = solve_sets(&data, Config::default());
        assert!(rep.refusals.is_empty(), "{:?}", rep.refusals);
        let est = rep.estimate.as_ref().unwrap();
        let t = &data.truth;
        let (a, m) = c7_rms(est, t);
        acc.push(a);
        mag.push(m);
        dip.push((est.dip_rad - t.dip_rad).abs().to_degrees());
        // noise covariance from 2400 samples: trace has ~1.7 % relative std, so 5 % is 3 sigma
        let ra = est.accel_noise_cov.trace() / t.accel_cov.trace();
        let rm = est.mag_noise_cov.trace() / t.mag_cov.trace();
        assert!((ra - 1.0).abs() < 0.05 && (rm - 1.0).abs() < 0.05, "seed {seed}: {ra} {rm}");
        // relative Frobenius error of the full matrices, ~sqrt(2/2400 * 3) ~ 5 %: allow 10 %
        let fa = (est.accel_noise_cov - t.accel_cov).norm() / t.accel_cov.norm();
        let fm = (est.mag_noise_cov - t.mag_cov).norm() / t.mag_cov.norm();
        assert!(fa < 0.1 && fm < 0.1, "seed {seed}: {fa} {fm}");
        // the log-likelihood never decreases between blocks (round-off allowance 1e-9 relative)
        for w in rep.loglik_per_block.windows(2) {
            assert!(w[1] >= w[0] - 1e-9 * w[0].abs(), "seed {seed}: {} -> {}", w[0], w[1]);
        }
        assert!(rep.std.is_some() && rep.covariance.as_ref().unwrap().nrows() == 22);
        assert_eq!(rep.sets_used, 24);
        // in-sample consistency: whitened RMS ~ sqrt((3M - 22) / 6M) = 0.34
        assert!((rep.whitened_rms / rep.expected_whitened_rms - 1.0).abs() < 0.4, "{}", rep.whitened_rms);
        eprintln!(
            "seed {seed}: acc {a:.3} mag {m:.3} sigma, dip err {:.4} deg, trace ratios {ra:.3} {rm:.3}, sweeps {}",
            dip[dip.len() - 1],
            rep.sweeps
        );
    }
    let (a, m, d) = (median(&mut acc), median(&mut mag), median(&mut dip));
    assert!(a <= 0.1 && m <= 0.1, "median acc {a} mag {m}");
    assert!(d < 0.01, "median dip error {d} deg");
}

/// Reported standard deviations match the actual errors (parameter covariance is meaningful):
/// z-scores of the dip and of b_a over seeds have RMS near 1.
#[test]
fn standard_deviations_are_calibrated() {
    let sc = ImuScenario::benign(24, 100);
    let mut z = Vec::new();
    for seed in 10..22 {
        let data = generate_sets(&sc, 100, seed);
        let rep = solve_sets(&data, Config::default());
        let (est, sd) = (rep.estimate.unwrap(), rep.std.unwrap());
        z.push((est.dip_rad - data.truth.dip_rad) / sd.dip_rad);
        for k in 0..3 {
            z.push((est.accel_bias[k] - data.truth.accel_bias[k]) / sd.accel_bias[k]);
            z.push((est.mag_bias[k] - data.truth.mag_bias[k]) / sd.mag_bias[k]);
        }
    }
    let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    // 84 z-scores: RMS of a unit normal sample is 1 +- 0.08; allow model (gauge) effects
    assert!(rms > 0.6 && rms < 1.5, "z rms {rms}");
}

/// M = 12 still converges (spec: 0.155 / 0.124 sigma median, p90 0.31).
#[test]
fn m12_converges() {
    let sc = ImuScenario::benign(12, 100);
    let mut acc = Vec::new();
    for seed in 0..3 {
        let data = generate_sets(&sc, 100, seed);
        let rep = solve_sets(&data, Config::default());
        assert!(rep.refusals.is_empty() && rep.warnings.is_empty(), "{:?}", rep.refusals);
        let (a, m) = c7_rms(rep.estimate.as_ref().unwrap(), &data.truth);
        acc.push(a.max(m));
        assert!(rep.lm_termination.unwrap().is_converged(), "{:?}", rep.lm_termination);
    }
    let worst = median(&mut acc);
    assert!(worst < 0.4, "median of max(acc, mag) {worst}");
}

/// Fewer than 9 sets are refused with the count in the reason, never a result.
#[test]
fn fewer_than_nine_sets_refused() {
    let sc = ImuScenario::benign(8, 100);
    let rep = solve_sets(&generate_sets(&sc, 100, 2), Config::default());
    assert!(rep.estimate.is_none());
    assert_eq!(rep.refusals[0], Refusal::TooFewSets { found: 8, required: 9 });
    assert!(rep.refusals[0].to_string().starts_with("only 8 static sets"));
    // M = 9 is accepted but flagged as not ready
    let rep = solve_sets(&generate_sets(&ImuScenario::benign(9, 100), 100, 2), Config::default());
    assert!(rep.refusals.is_empty() && rep.estimate.is_some());
    assert!(matches!(rep.warnings[0], Refusal::FewerSetsThanReady { found: 9, wanted: 12 }));
}

/// Spec C.10 hard case (anisotropic noise 0.1/1/3, n = 10, tilt <= 70 deg, M = 24): raw
/// initialisation ~3.4 / 1.1 sigma, ML ~1.9 / 0.54 sigma. ML must improve on the raw init.
#[test]
fn hard_case_ml_improves_on_initialisation() {
    let sc = ImuScenario::hard(24, 10);
    let (mut ia, mut im, mut ma, mut mm) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for seed in 0..10 {
        let data = generate_sets(&sc, 10, 100 + seed);
        let raw = solve_sets(&data, Config { refine: false, max_outliers: 0, ..Config::default() });
        let ml = solve_sets(&data, Config { max_outliers: 0, ..Config::default() });
        let (a0, m0) = c7_rms(raw.estimate.as_ref().unwrap(), &data.truth);
        let (a1, m1) = c7_rms(ml.estimate.as_ref().unwrap(), &data.truth);
        ia.push(a0);
        im.push(m0);
        ma.push(a1);
        mm.push(m1);
    }
    let (ia, im, ma, mm) = (median(&mut ia), median(&mut im), median(&mut ma), median(&mut mm));
    eprintln!("hard case medians: init {ia:.2} / {im:.2} sigma, ML {ma:.2} / {mm:.2} sigma");
    assert!(ma < ia && mm < im, "init {ia} {im} ML {ma} {mm}");
    // the spec's ML figures with margin for 10 seeds
    assert!(ma < 3.0 && mm < 1.0, "ML {ma} {mm}");
}

/// The same benign data through the streaming path: samples at 100 Hz / 75 Hz with gyro.
#[test]
fn streaming_recording_recovers_truth() {
    let mut sc = ImuScenario::benign(24, 250);
    sc.mag_rate_hz = 75.0;
    let rec = generate_recording(&sc, 7);
    let mut c = Calibrator::new(Config::default()).unwrap();
    feed(&mut c, &rec);
    let p = c.progress();
    assert_eq!(p.sets, 24);
    assert!(p.ready, "{:?}", p.reasons);
    assert!(p.gravity_coverage > 0.3 && p.field_coverage > 0.3);
    let rep = c.solve().unwrap();
    let est = rep.estimate.as_ref().unwrap();
    let (a, m) = c7_rms(est, &rec.truth);
    // ~150 accel / ~110 mag samples per set: the benign bound 0.1 sigma scaled by sqrt(100/110)
    assert!(a < 0.15 && m < 0.15, "{a} {m}");
    assert!((est.dip_rad - rec.truth.dip_rad).abs().to_degrees() < 0.02);
    // orientations per set match the truth (gauge-aligned by construction)
    for (q, t) in est.body_from_earth.iter().zip(&rec.truth.body_from_earth) {
        assert!(q.angle_to(t).to_degrees() < 0.2);
    }
    // corrections: a raw reading at a known pose gives g0 * R e_z and the unit field
    let q = rec.truth.body_from_earth[3];
    let raw = rec.truth.accel_gain * (q * nalgebra::Vector3::z()) + rec.truth.accel_bias;
    let f = est.correct_accel(&raw).unwrap();
    assert!((f - q * nalgebra::Vector3::z() * 9.80665).norm() < 0.01);
    let mt = nalgebra::Vector3::new(rec.truth.dip_rad.cos(), 0.0, rec.truth.dip_rad.sin());
    let rawm = rec.truth.mag_gain * (q * mt) + rec.truth.mag_bias;
    assert!((est.correct_mag(&rawm).unwrap() - q * mt).norm() < 2e-3);
    let (u, r) = est.mag_gain_rq().unwrap();
    assert!((u * r - est.mag_gain).norm() < 1e-12 * est.mag_gain.norm());
    assert!((r * r.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-9);
}

/// One disturbed set out of 24 (+5 % field) is found and rejected as an outlier.
#[test]
fn disturbed_set_is_rejected() {
    let mut sc = ImuScenario::benign(24, 100);
    sc.disturbed_sets = vec![5];
    let data = generate_sets(&sc, 100, 3);
    let rep = solve_sets(&data, Config::default());
    assert_eq!(rep.sets_used, 23);
    assert!(matches!(rep.sets[5].status, Err(SetRejection::Outlier { .. })), "{:?}", rep.sets[5]);
    let (a, m) = c7_rms(rep.estimate.as_ref().unwrap(), &data.truth);
    assert!(a < 0.2 && m < 0.2, "{a} {m}");
}

/// Variants: known dip and a trusted accelerometer drop their parameters and stay accurate.
#[test]
fn fixed_dip_and_trusted_accel_variants() {
    let sc = ImuScenario::benign(24, 100);
    let data = generate_sets(&sc, 100, 4);
    let t = &data.truth;
    let cfg = Config {
        fixed_dip_rad: Some(t.dip_rad),
        trusted_accel: Some(TrustedAccel { gain: t.accel_gain, bias: t.accel_bias }),
        ..Config::default()
    };
    let rep = solve_sets(&data, cfg);
    let est = rep.estimate.as_ref().unwrap();
    assert_eq!(est.dip_rad, t.dip_rad);
    assert_eq!(est.accel_gain, t.accel_gain);
    assert_eq!(rep.covariance.as_ref().unwrap().nrows(), 12);
    let (a, m) = c7_rms(est, t);
    assert!(a < 1e-9 && m < 0.1, "{a} {m}");
    let rep = solve_sets(&data, Config { fixed_dip_rad: Some(t.dip_rad), ..Config::default() });
    assert_eq!(rep.covariance.as_ref().unwrap().nrows(), 21);
    let (a, m) = c7_rms(rep.estimate.as_ref().unwrap(), t);
    assert!(a < 0.1 && m < 0.1, "{a} {m}");
}

/// Observability refusals: tilt within 30 deg of level; a magnetometer that never moves.
#[test]
fn unobservable_geometry_is_refused() {
    let mut sc = ImuScenario::benign(24, 100);
    sc.tilt_limit_deg = Some(30.0);
    let rep = solve_sets(&generate_sets(&sc, 100, 1), Config::default());
    assert!(rep.estimate.is_none());
    assert!(matches!(rep.refusals[0], Refusal::TiltLimited { .. }), "{:?}", rep.refusals);
    assert!(rep.refusals[0].to_string().contains("not observable"), "{}", rep.refusals[0]);

    let mut data = generate_sets(&ImuScenario::benign(24, 100), 100, 1);
    let stuck = data.sets[0].1.clone();
    for s in &mut data.sets {
        s.1 = stuck.clone();
    }
    let rep = solve_sets(&data, Config::default());
    assert!(rep.estimate.is_none());
    assert!(rep.refusals.iter().any(|r| matches!(r, Refusal::FieldNotMoving { .. })), "{:?}", rep.refusals);
}
