//! Shared helpers of the integration tests.
#![allow(dead_code, clippy::unwrap_used)]
use calib_imu::{Calibrator, Config, Estimate, Observation, Report, SetStats};
use calib_synth::imu::{ImuRecording, ImuSets, ImuTruth};
use nalgebra::{Matrix3, SymmetricEigen, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn inv_sqrt(c: &Matrix3<f64>) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*c);
    e.eigenvectors * Matrix3::from_diagonal(&e.eigenvalues.map(|v| 1.0 / v.sqrt())) * e.eigenvectors.transpose()
}

/// Mahalanobis-normalised RMS error of spec C.7 over 2000 random orientations:
/// (accelerometer, magnetometer), in units of the true per-sample sigma.
pub fn c7_rms(est: &Estimate, truth: &ImuTruth) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let wa = inv_sqrt(&truth.accel_cov);
    let wm = inv_sqrt(&truth.mag_cov);
    let g = Vector3::z();
    let me = Vector3::new(est.dip_rad.cos(), 0.0, est.dip_rad.sin());
    let mt = Vector3::new(truth.dip_rad.cos(), 0.0, truth.dip_rad.sin());
    let (mut sa, mut sm) = (0.0, 0.0);
    let t = 2000;
    for _ in 0..t {
        // rejection sampling in the 4-ball gives uniformly distributed rotations
        let q = loop {
            let v = nalgebra::Vector4::from_fn(|_, _| rng.random::<f64>() * 2.0 - 1.0);
            if v.norm() <= 1.0 && v.norm() > 0.05 {
                break UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(v));
            }
        };
        let ea = wa * ((est.accel_gain * (q * g) + est.accel_bias) - (truth.accel_gain * (q * g) + truth.accel_bias));
        let em = wm * ((est.mag_gain * (q * me) + est.mag_bias) - (truth.mag_gain * (q * mt) + truth.mag_bias));
        sa += ea.norm_squared();
        sm += em.norm_squared();
    }
    ((sa / (3.0 * t as f64)).sqrt(), (sm / (3.0 * t as f64)).sqrt())
}

/// Sufficient statistics of raw per-set samples.
pub fn to_set_stats(data: &ImuSets) -> Vec<SetStats> {
    data.sets
        .iter()
        .enumerate()
        .map(|(i, (a, m))| {
            let tv = |v: &[Vector3<f64>]| {
                v.iter()
                    .enumerate()
                    .map(|(k, v)| calib_imu::TimedVector { t_s: i as f64 * 10.0 + k as f64 * 0.01, v: *v })
                    .collect::<Vec<_>>()
            };
            SetStats::from_samples(&tv(a), &tv(m), i as f64 * 10.0, i as f64 * 10.0 + 1.0).unwrap()
        })
        .collect()
}

/// Solve from reduced sets.
pub fn solve_sets(data: &ImuSets, cfg: Config) -> Report {
    let mut c = Calibrator::new(cfg).unwrap();
    for s in to_set_stats(data) {
        c.push_set(s).unwrap();
    }
    c.solve().unwrap()
}

/// Feed a recording sample by sample (accel, mag, gyro interleaved by time).
pub fn feed(c: &mut Calibrator, rec: &ImuRecording) {
    let mut obs: Vec<Observation> = rec
        .accel
        .iter()
        .map(|&(t, v)| Observation::accel(t, v))
        .chain(rec.mag.iter().map(|&(t, v)| Observation::mag(t, v)))
        .chain(rec.gyro.iter().map(|&(t, v)| Observation::gyro(t, v)))
        .collect();
    obs.sort_by(|a, b| a.sample.t_s.total_cmp(&b.sample.t_s));
    for o in obs {
        c.push(o).unwrap();
    }
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}
