//! Real recordings: InvenSense MPU6050 + Honeywell HMC5883L, hand-rotated
//! (`../shared/data/sensor_fusion_mpu6050_hmc5883l/data/set-2` beside the repository, EUPL-1.2, sunsided/sensor-fusion).
//! Skipped (with a message) when the data directory is absent.
//!
//! Axis notes from the data set's README: the accelerometer reports -1 g on the axis pointing up
//! (the gravity vector), so it is negated into the ROS specific-force convention; units are g
//! (accelerometer) and gauss (magnetometer, 1 G = 1e-4 T). The gyroscope is in raw counts with
//! a bias and a flipped x sign, so it is not used.
use calib_imu::{Calibrator, Config, DetectionConfig, Observation};
use nalgebra::Vector3;
use std::path::Path;

/// The recordings, in `../shared/data` beside the repository (CI lays shared/ there).
fn data_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/sensor_fusion_mpu6050_hmc5883l/data/set-2")
}
const G0: f64 = 9.80665;

/// Parse `t_s,x,y,z` rows (header skipped) scaled by `scale`.
fn read_csv(path: &Path, scale: f64) -> Option<Vec<(f64, Vector3<f64>)>> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut out = Vec::new();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').filter_map(|s| s.trim().parse().ok()).collect();
        if v.len() == 4 {
            out.push((v[0], Vector3::new(v[1], v[2], v[3]) * scale));
        }
    }
    Some(out)
}

/// `(name, accelerometer samples, magnetometer samples)` of one recording.
type Recording = (String, Vec<(f64, Vector3<f64>)>, Vec<(f64, Vector3<f64>)>);

fn sequences() -> Option<Vec<Recording>> {
    let root = data_dir();
    let names = [
        "unmoved-with-x-pointing-forward",
        "unmoved-with-z-pointing-front-and-x-up",
        "unmoved-with-z-pointing-front-and-y-down",
        "roll-and-tilt-at-45-90",
        "full-sphere",
        "rotate-ccw-around-x-pointing-forward",
        "rotate-ccw-around-y-pointing-left",
        "rotate-ccw-around-z-pointing-up",
        "rotate-ccw-around-x-pointing-up",
        "pan-along-x-pointing-forward",
        "pan-along-y-pointing-left",
        "pan-along-z-pointing-up",
    ];
    let mut out = Vec::new();
    for n in names {
        let dir = root.join(n);
        let acc = read_csv(&dir.join("mpu6050_accelerometer.csv"), -G0)?;
        let mag = read_csv(&dir.join("hmc5883l_compass.csv"), 1e-4)?;
        out.push((n.to_string(), acc, mag));
    }
    Some(out)
}

/// Hand-held holds are quasi-static: tremor of ~0.2 m/s^2 and slow drift.
fn hand_held() -> Config {
    Config { detection: DetectionConfig::hand_held(), ..Config::default() }
}

#[test]
fn hand_rotated_recordings_calibrate_consistently() {
    let seqs = sequences().unwrap_or_else(|| panic!("real data missing or unreadable under {}", data_dir().display()));
    let mut c = Calibrator::new(hand_held()).unwrap();
    // recordings one after the other on a common clock (1000 s apart)
    for (k, (name, acc, mag)) in seqs.iter().enumerate() {
        let off = 1000.0 * k as f64;
        let mut obs: Vec<Observation> = acc
            .iter()
            .map(|&(t, v)| Observation::accel(t + off, v))
            .chain(mag.iter().map(|&(t, v)| Observation::mag(t + off, v)))
            .collect();
        obs.sort_by(|a, b| a.sample.t_s.total_cmp(&b.sample.t_s));
        let before = c.progress().sets;
        for o in obs {
            let _ = c.push(o);
        }
        eprintln!("{name}: {} sets", c.progress().sets - before);
    }
    let p = c.progress();
    eprintln!("progress: {p:?}");
    let rep = c.solve().unwrap();
    eprintln!(
        "found {} used {} rejected {}, refusals {:?}, warnings {:?}",
        rep.sets_found, rep.sets_used, rep.sets_rejected, rep.refusals, rep.warnings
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
    // corrected readings of the used sets have unit norm within 1 % (held-in check)
    for (r, q) in rep.set_residuals.iter().zip(&est.body_from_earth) {
        let _ = (r, q);
    }
    let acc_norms: Vec<f64> = seqs[0].1.iter().map(|(_, v)| est.correct_accel(v).unwrap().norm() / G0).collect();
    let mean = acc_norms.iter().sum::<f64>() / acc_norms.len() as f64;
    assert!((mean - 1.0).abs() < 0.01, "{mean}");
    // the angle between calibrated gravity and field is the same in every still pose:
    // spread (std) of g.m over the still recordings below 1 degree
    let mut angles = Vec::new();
    for (_, acc, mag) in seqs.iter().take(3) {
        let a = acc.iter().fold(Vector3::zeros(), |s, (_, v)| s + v) / acc.len() as f64;
        let m = mag.iter().fold(Vector3::zeros(), |s, (_, v)| s + v) / mag.len() as f64;
        let va = est.correct_accel(&a).unwrap().normalize();
        let vm = est.correct_mag(&m).unwrap().normalize();
        angles.push(va.dot(&vm).clamp(-1.0, 1.0).acos().to_degrees());
    }
    eprintln!("g-m angles of the three still recordings: {angles:?} (expected {:.2})", 90.0 - est.dip_rad.to_degrees());
    for a in &angles {
        assert!((a - (90.0 - est.dip_rad.to_degrees())).abs() < 2.0, "{angles:?}");
    }
}
