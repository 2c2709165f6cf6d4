//! Real recordings: InvenSense MPU6050 + Honeywell HMC5883L, hand-rotated
//! (`../shared/data/sensor_fusion_mpu6050_hmc5883l/data/set-2` beside the repository, EUPL-1.2, sunsided/sensor-fusion).
//! Fails (not skips) when the data directory is absent.
//!
//! Data loading and axis conventions: `tests/common/set2.rs`.
use calib_imu::{Calibrator, Config, DetectionConfig, Observation, Refusal};
use nalgebra::Vector3;
use std::path::Path;

#[path = "common/set2.rs"]
mod set2;
use set2::{G0, ROTATIONS, STATIC};

/// `(name, accelerometer samples, magnetometer samples)` of one recording.
type Recording = (String, set2::Series, set2::Series);

fn load(names: &[&str]) -> Vec<Recording> {
    let root = set2::set2(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    names
        .iter()
        .map(|n| {
            let (acc, mag) = set2::recording(&root, n);
            (n.to_string(), acc, mag)
        })
        .collect()
}

/// Recordings one after the other on a common clock (1000 s apart).
fn feed(c: &mut Calibrator, seqs: &[Recording]) {
    for (k, (_, acc, mag)) in seqs.iter().enumerate() {
        let off = 1000.0 * k as f64;
        let mut obs: Vec<Observation> = acc
            .iter()
            .map(|&(t, v)| Observation::accel(t + off, v))
            .chain(mag.iter().map(|&(t, v)| Observation::mag(t + off, v)))
            .collect();
        obs.sort_by(|a, b| a.sample.t_s.total_cmp(&b.sample.t_s));
        for o in obs {
            let _ = c.push(o);
        }
    }
}

/// Coefficient of variation of the norms.
fn cv(v: &[Vector3<f64>]) -> f64 {
    let n: Vec<f64> = v.iter().map(|x| x.norm()).collect();
    let mean = n.iter().sum::<f64>() / n.len() as f64;
    (n.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n.len() as f64).sqrt() / mean
}

/// Hand-held holds are quasi-static: tremor of ~0.2 m/s^2 and slow drift.
fn hand_held() -> Config {
    Config { detection: DetectionConfig::hand_held(), ..Config::default() }
}

#[test]
fn hand_rotated_recordings_calibrate_consistently() {
    let seqs = load(&ROTATIONS);
    let mut c = Calibrator::new(hand_held()).unwrap();
    feed(&mut c, &seqs);
    let rep = c.solve().unwrap();
    eprintln!(
        "found {} used {} rejected {}, refusals {:?}, warnings {:?}, {} free magnetometer samples (variance factor {:.2})",
        rep.sets_found,
        rep.sets_used,
        rep.sets_rejected,
        rep.refusals,
        rep.warnings,
        rep.free_mag_samples,
        rep.free_mag_variance_factor
    );
    let est = rep.estimate.as_ref().expect("real data must calibrate");
    eprintln!("K_a = {}b_a = {}", est.accel_gain, est.accel_bias.transpose());
    eprintln!("K_m = {}b_m = {}", est.mag_gain, est.mag_bias.transpose());
    eprintln!(
        "dip {:.2} deg, noise std acc {:.4} m/s^2 mag {:.3} uT, whitened rms {:.2} (expected {:.2}), sweeps {}",
        est.dip_rad.to_degrees(),
        (est.accel_noise_cov.trace() / 3.0).sqrt(),
        (est.mag_noise_cov.trace() / 3.0).sqrt() * 1e6,
        rep.whitened_rms,
        rep.expected_whitened_rms,
        rep.sweeps
    );
    // every magnetometer sample (between and inside the sets) feeds the ellipsoid
    assert!(rep.free_mag_samples > 15_000, "{}", rep.free_mag_samples);
    // physical plausibility: accelerometer gain ~ g0 on the diagonal within 10 %, bias < 1 m/s^2
    for k in 0..3 {
        assert!((est.accel_gain[(k, k)] / G0 - 1.0).abs() < 0.1, "{}", est.accel_gain);
    }
    assert!(est.accel_bias.norm() < 1.0);
    // field intensity in Germany-ish latitudes ~ 48 uT; HMC5883L gain tolerance is loose: 20-80 uT
    let field = est.mag_gain.determinant().cbrt();
    assert!(field > 20e-6 && field < 80e-6, "{field}");
    // northern hemisphere: the field points below the horizon, inclination 55-75 deg there
    assert!(est.dip_rad.to_degrees() < -40.0 && est.dip_rad.to_degrees() > -80.0, "{}", est.dip_rad.to_degrees());
    // the corrected field magnitude is steady within every rotation recording: below 1.5 %
    // coefficient of variation (raw: 4-14 %; measured 0.35-1.3 %, roll-and-tilt the worst)
    for (name, _, mag) in &seqs {
        let corrected: Vec<Vector3<f64>> = mag.iter().map(|(_, v)| est.correct_mag(v).unwrap()).collect();
        let raw: Vec<Vector3<f64>> = mag.iter().map(|(_, v)| *v).collect();
        let (a, b) = (cv(&corrected), cv(&raw));
        eprintln!("{name}: |m| cv corrected {a:.4} raw {b:.4}");
        assert!(a < 0.015 && a < b, "{name}: {a} vs raw {b}");
    }
    // the angle between calibrated gravity and field is the same in every used set: spread
    // (std) below 2 degrees (hand-held sets; measured ~1 degree)
    let mut angles = Vec::new();
    for (r, q) in rep.set_residuals.iter().zip(&est.body_from_earth) {
        let m = Vector3::new(est.dip_rad.cos(), 0.0, est.dip_rad.sin());
        let ya = est.accel_gain * (q * Vector3::z()) + est.accel_bias + r.accel_residual_m_s2;
        let ym = est.mag_gain * (q * m) + est.mag_bias + r.mag_residual_t;
        let va = est.correct_accel(&ya).unwrap().normalize();
        let vm = est.correct_mag(&ym).unwrap().normalize();
        angles.push(va.dot(&vm).clamp(-1.0, 1.0).acos().to_degrees());
    }
    let mean = angles.iter().sum::<f64>() / angles.len() as f64;
    let sd = (angles.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / angles.len() as f64).sqrt();
    eprintln!("g-m angle over the used sets: {mean:.2} +- {sd:.2} deg (model {:.2})", 90.0 - est.dip_rad.to_degrees());
    assert!(sd < 2.0 && (mean - (90.0 - est.dip_rad.to_degrees())).abs() < 1.0, "{angles:?}");
    // the static recordings (other magnetic conditions): accelerometer only, |a| within 1.5 %
    // of 1 g (measured <= 0.9 %; hand-held sets bias the scale slightly)
    for (name, acc, _) in load(&STATIC) {
        let n: Vec<f64> = acc.iter().map(|(_, v)| est.correct_accel(v).unwrap().norm() / G0).collect();
        let mean = n.iter().sum::<f64>() / n.len() as f64;
        eprintln!("{name}: mean corrected |a| {mean:.4} g");
        assert!((mean - 1.0).abs() < 0.015, "{name}: {mean}");
    }
}

/// A recording that covers too few directions (one single-axis rotation) is refused with a
/// coverage reason, or, if it is solved, never leaves the data less consistent than raw.
#[test]
fn single_axis_rotation_alone_is_refused_or_harmless() {
    for name in &ROTATIONS[1..5] {
        let seqs = load(&[name]);
        let mut c = Calibrator::new(hand_held()).unwrap();
        feed(&mut c, &seqs);
        let rep = c.solve().unwrap();
        let (_, acc, mag) = &seqs[0];
        match &rep.estimate {
            None => {
                let why: Vec<String> = rep.refusals.iter().map(|r| r.to_string()).collect();
                eprintln!("{name}: refused: {}", why.join("; "));
                assert!(
                    rep.refusals.iter().any(|r| matches!(
                        r,
                        Refusal::TiltLimited { .. }
                            | Refusal::GravityCoplanar { .. }
                            | Refusal::FieldNotMoving { .. }
                            | Refusal::TooFewSets { .. }
                    )),
                    "{name}: {:?}",
                    rep.refusals
                );
                assert!(!c.progress().ready);
            }
            Some(est) => {
                let raw: Vec<Vector3<f64>> = mag.iter().map(|(_, v)| *v).collect();
                let cor: Vec<Vector3<f64>> = raw.iter().map(|v| est.correct_mag(v).unwrap()).collect();
                let ra: Vec<Vector3<f64>> = acc.iter().map(|(_, v)| *v).collect();
                let ca: Vec<Vector3<f64>> = ra.iter().map(|v| est.correct_accel(v).unwrap()).collect();
                eprintln!(
                    "{name}: solved: mag cv {} (raw {}), accel cv {} (raw {})",
                    cv(&cor),
                    cv(&raw),
                    cv(&ca),
                    cv(&ra)
                );
                assert!(cv(&cor) <= cv(&raw) && cv(&ca) <= cv(&ra) * 1.05, "{name}");
            }
        }
    }
}
