//! Synthetic magnetometer + accelerometer (+ gyroscope) recordings with ground truth, for the
//! IMU calibrator (spec `imu.md` C.9).
//!
//! Model (units: accelerometer m/s^2 as ROS specific force, +g up when level; magnetometer
//! tesla; gyroscope rad/s):
//! `y_a = K_a R g + b_a + e_a`, `y_m = K_m R m + b_m + e_m`, with `R` = body_from_earth,
//! `g = (0, 0, 1)` and `m = (cos dip, 0, sin dip)` unit vectors (dip positive when the field
//! points above the horizon), so the gains carry the physical magnitudes.
//! The recording is a sequence of static holds joined by constant-rate rotations.
use calib_core::so3;
use nalgebra::{Matrix3, SymmetricEigen, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard gravity (m/s^2), the unit of the accelerometer parameters of the spec.
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// How the noise covariances are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NoiseShape {
    /// Random principal axes, eigenvalues `sigma^2 * U(0.5, 1.5)` (spec "benign").
    Benign,
    /// Random principal axes, eigenvalues `sigma^2 * {0.1, 1, 3}` (spec "hard case").
    Anisotropic,
}

/// Parameters of a synthetic IMU recording.
#[derive(Clone, Debug)]
pub struct ImuScenario {
    /// Number of static holds.
    pub num_sets: usize,
    /// Duration of each static hold (s).
    pub hold_s: f64,
    /// Duration of the rotation between holds (s).
    pub transition_s: f64,
    /// Accelerometer (and gyroscope) rate (Hz).
    pub accel_rate_hz: f64,
    /// Magnetometer rate (Hz).
    pub mag_rate_hz: f64,
    /// Emit gyroscope samples.
    pub with_gyro: bool,
    /// Field elevation above the horizon (deg; the conventional inclination is its negative).
    pub dip_deg: f64,
    /// Accelerometer per-sample noise scale (m/s^2).
    pub accel_sigma_m_s2: f64,
    /// Magnetometer per-sample noise scale (T).
    pub mag_sigma_t: f64,
    /// Gyroscope noise (rad/s, isotropic).
    pub gyro_sigma_rad_s: f64,
    /// Shape of the noise covariances.
    pub noise: NoiseShape,
    /// Earth field intensity (T).
    pub field_t: f64,
    /// If set, gravity stays within this angle (deg) of the body +z axis in every hold.
    pub tilt_limit_deg: Option<f64>,
    /// Holds (by index) in which the magnetic field is disturbed by +5 % of its magnitude.
    pub disturbed_sets: Vec<usize>,
}

impl ImuScenario {
    /// The spec's benign scenario (C.9): `num_sets` holds of `samples_per_set` samples at 100 Hz
    /// for both sensors, 1.5 mg accelerometer and 0.4 % magnetometer noise, dip 40 deg.
    pub fn benign(num_sets: usize, samples_per_set: usize) -> Self {
        Self {
            num_sets,
            hold_s: samples_per_set as f64 / 100.0,
            transition_s: 1.0,
            accel_rate_hz: 100.0,
            mag_rate_hz: 100.0,
            with_gyro: true,
            dip_deg: 40.0,
            accel_sigma_m_s2: 1.5e-3 * STANDARD_GRAVITY_M_S2,
            mag_sigma_t: 4e-3 * 50e-6,
            gyro_sigma_rad_s: 2e-3,
            noise: NoiseShape::Benign,
            field_t: 50e-6,
            tilt_limit_deg: None,
            disturbed_sets: Vec::new(),
        }
    }

    /// The spec's hard case (C.10): anisotropic noise (3 mg, 0.8 %), tilt <= 70 deg.
    pub fn hard(num_sets: usize, samples_per_set: usize) -> Self {
        Self {
            accel_sigma_m_s2: 3e-3 * STANDARD_GRAVITY_M_S2,
            mag_sigma_t: 8e-3 * 50e-6,
            noise: NoiseShape::Anisotropic,
            tilt_limit_deg: Some(70.0),
            ..Self::benign(num_sets, samples_per_set)
        }
    }
}

/// Ground truth of a recording (physical units).
#[derive(Clone, Debug)]
pub struct ImuTruth {
    /// `K_a` (m/s^2 per unit gravity direction), upper-triangular with positive diagonal.
    pub accel_gain: Matrix3<f64>,
    /// `b_a` (m/s^2).
    pub accel_bias: Vector3<f64>,
    /// `K_m` (T per unit field direction), full.
    pub mag_gain: Matrix3<f64>,
    /// `b_m` hard iron (T).
    pub mag_bias: Vector3<f64>,
    /// Field elevation (rad).
    pub dip_rad: f64,
    /// Accelerometer noise covariance ((m/s^2)^2).
    pub accel_cov: Matrix3<f64>,
    /// Magnetometer noise covariance (T^2).
    pub mag_cov: Matrix3<f64>,
    /// body_from_earth of each hold.
    pub body_from_earth: Vec<UnitQuaternion<f64>>,
    /// `(start, end)` time (s) of each hold.
    pub holds_s: Vec<(f64, f64)>,
}

/// A synthetic recording: time-stamped sample streams, each sorted by time.
#[derive(Clone, Debug)]
pub struct ImuRecording {
    /// `(t_s, specific force m/s^2)`.
    pub accel: Vec<(f64, Vector3<f64>)>,
    /// `(t_s, field T)`.
    pub mag: Vec<(f64, Vector3<f64>)>,
    /// `(t_s, angular rate rad/s)`; empty without gyro.
    pub gyro: Vec<(f64, Vector3<f64>)>,
    /// Ground truth.
    pub truth: ImuTruth,
}

/// `(accelerometer samples, magnetometer samples)` of one static set.
pub type SetSamples = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// Raw samples of each static set without timestamps (for tests of the reduction-level API).
#[derive(Clone, Debug)]
pub struct ImuSets {
    /// `(accelerometer samples, magnetometer samples)` per set.
    pub sets: Vec<SetSamples>,
    /// Ground truth.
    pub truth: ImuTruth,
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(StandardNormal.sample(rng), StandardNormal.sample(rng), StandardNormal.sample(rng))
}

/// Uniformly random rotation (Shoemake).
fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    let u1: f64 = rng.random();
    let u2: f64 = rng.random::<f64>() * std::f64::consts::TAU;
    let u3: f64 = rng.random::<f64>() * std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(b * u3.cos(), a * u2.sin(), a * u2.cos(), b * u3.sin()))
}

fn random_cov(rng: &mut ChaCha8Rng, sigma: f64, shape: NoiseShape) -> Matrix3<f64> {
    let u = random_rotation(rng).to_rotation_matrix().into_inner();
    let ev = match shape {
        NoiseShape::Benign => Vector3::from_fn(|_, _| rng.random_range(0.5..1.5)),
        NoiseShape::Anisotropic => Vector3::new(0.1, 1.0, 3.0),
    };
    u * Matrix3::from_diagonal(&(ev * sigma * sigma)) * u.transpose()
}

/// Symmetric square root (for drawing correlated noise).
fn sqrt_psd(c: &Matrix3<f64>) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*c);
    let d = e.eigenvalues.map(|v| v.max(0.0).sqrt());
    e.eigenvectors * Matrix3::from_diagonal(&d) * e.eigenvectors.transpose()
}

fn draw_truth(sc: &ImuScenario, rng: &mut ChaCha8Rng) -> ImuTruth {
    let g0 = STANDARD_GRAVITY_M_S2;
    let mut ka = Matrix3::identity();
    for r in 0..3 {
        for c in r..3 {
            let n: f64 = StandardNormal.sample(rng);
            ka[(r, c)] += 0.02 * n;
        }
    }
    let accel_gain = ka * g0;
    let accel_bias = normal3(rng) * 0.03 * g0;
    let mut soft = Matrix3::identity();
    for r in 0..3 {
        for c in 0..3 {
            let n: f64 = StandardNormal.sample(rng);
            soft[(r, c)] += 0.08 * n;
        }
    }
    let soft = (soft + soft.transpose()) * 0.5;
    let mis = so3::exp(&(normal3(rng) * 2f64.to_radians())).into_inner();
    let mag_gain = soft * mis * (1.3 * sc.field_t);
    let mag_bias = normal3(rng) * 0.4 * sc.field_t;
    let accel_cov = random_cov(rng, sc.accel_sigma_m_s2, sc.noise);
    let mag_cov = random_cov(rng, sc.mag_sigma_t, sc.noise);
    let mut body_from_earth = Vec::with_capacity(sc.num_sets);
    while body_from_earth.len() < sc.num_sets {
        let q = random_rotation(rng);
        if let Some(lim) = sc.tilt_limit_deg {
            // gravity direction in the body frame must stay within `lim` of +z
            if (q * Vector3::z()).z < lim.to_radians().cos() {
                continue;
            }
        }
        body_from_earth.push(q);
    }
    ImuTruth {
        accel_gain,
        accel_bias,
        mag_gain,
        mag_bias,
        dip_rad: sc.dip_deg.to_radians(),
        accel_cov,
        mag_cov,
        body_from_earth,
        holds_s: Vec::new(),
    }
}

fn field(truth: &ImuTruth) -> Vector3<f64> {
    Vector3::new(truth.dip_rad.cos(), 0.0, truth.dip_rad.sin())
}

/// Raw samples per static set (`samples_per_set` of each sensor), no timestamps.
pub fn generate_sets(sc: &ImuScenario, samples_per_set: usize, seed: u64) -> ImuSets {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let truth = draw_truth(sc, &mut rng);
    let la = sqrt_psd(&truth.accel_cov);
    let lm = sqrt_psd(&truth.mag_cov);
    let m = field(&truth);
    let mut sets = Vec::with_capacity(sc.num_sets);
    for (i, q) in truth.body_from_earth.iter().enumerate() {
        let dist = if sc.disturbed_sets.contains(&i) { 1.05 } else { 1.0 };
        let mu_a = truth.accel_gain * (q * Vector3::z()) + truth.accel_bias;
        let mu_m = truth.mag_gain * (q * m) * dist + truth.mag_bias;
        let a = (0..samples_per_set).map(|_| mu_a + la * normal3(&mut rng)).collect();
        let mm = (0..samples_per_set).map(|_| mu_m + lm * normal3(&mut rng)).collect();
        sets.push((a, mm));
    }
    ImuSets { sets, truth }
}

/// A full time-stamped recording: holds joined by rotations at constant body rate.
/// Starts with a rotation into the first hold, ends with one out of the last.
pub fn generate_recording(sc: &ImuScenario, seed: u64) -> ImuRecording {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut truth = draw_truth(sc, &mut rng);
    let la = sqrt_psd(&truth.accel_cov);
    let lm = sqrt_psd(&truth.mag_cov);
    let m = field(&truth);
    // segments: (t0, t1, q_start, q_end, disturbed)
    let mut segments = Vec::new();
    let mut t = 0.0;
    let mut prev = random_rotation(&mut rng);
    for (i, q) in truth.body_from_earth.iter().enumerate() {
        segments.push((t, t + sc.transition_s, prev, *q, false));
        t += sc.transition_s;
        truth.holds_s.push((t, t + sc.hold_s));
        segments.push((t, t + sc.hold_s, *q, *q, sc.disturbed_sets.contains(&i)));
        t += sc.hold_s;
        prev = *q;
    }
    let last = random_rotation(&mut rng);
    segments.push((t, t + sc.transition_s, prev, last, false));
    let t_end = t + sc.transition_s;
    let pose_at = |t: f64| {
        for &(t0, t1, qa, qb, d) in &segments {
            if t >= t0 && t < t1 {
                let s = (t - t0) / (t1 - t0);
                // body_from_earth(s) = Exp(s phi) qa with phi = log(qb qa^-1)
                let phi = so3::log_quat(&(qb * qa.inverse()));
                let q = so3::exp_quat(&(phi * s)) * qa;
                // body rate of a body_from_earth attitude R(s) = Exp(s phi) R_a is -phi / T
                let w = -phi / (t1 - t0);
                return (q, w, d);
            }
        }
        (last, Vector3::zeros(), false)
    };
    let mut accel = Vec::new();
    let mut gyro = Vec::new();
    let n_a = (t_end * sc.accel_rate_hz) as usize;
    for k in 0..n_a {
        let tk = k as f64 / sc.accel_rate_hz;
        let (q, w, _) = pose_at(tk);
        accel.push((tk, truth.accel_gain * (q * Vector3::z()) + truth.accel_bias + la * normal3(&mut rng)));
        if sc.with_gyro {
            gyro.push((tk, w + normal3(&mut rng) * sc.gyro_sigma_rad_s));
        }
    }
    let mut mag = Vec::new();
    let n_m = (t_end * sc.mag_rate_hz) as usize;
    // a small phase offset so the two sensors are not sampled at identical instants
    let phase = 0.3 / sc.mag_rate_hz;
    for k in 0..n_m {
        let tk = k as f64 / sc.mag_rate_hz + phase;
        let (q, _, d) = pose_at(tk);
        let dist = if d { 1.05 } else { 1.0 };
        mag.push((tk, truth.mag_gain * (q * m) * dist + truth.mag_bias + lm * normal3(&mut rng)));
    }
    ImuRecording { accel, mag, gyro, truth }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_follow_the_model_and_are_seeded() {
        let sc = ImuScenario::benign(6, 50);
        let a = generate_sets(&sc, 50, 3);
        let b = generate_sets(&sc, 50, 3);
        assert_eq!(a.sets[2].0[7], b.sets[2].0[7]);
        let t = &a.truth;
        assert!(t.accel_gain[(1, 0)] == 0.0 && t.accel_gain[(2, 1)] == 0.0);
        for ((acc, mag), q) in a.sets.iter().zip(&t.body_from_earth) {
            let mean_a = acc.iter().sum::<Vector3<f64>>() / acc.len() as f64;
            let mu = t.accel_gain * (q * Vector3::z()) + t.accel_bias;
            // 50 samples of ~0.015 m/s^2 noise: mean within 5 sigma/sqrt(50) ~ 0.02
            assert!((mean_a - mu).amax() < 0.03);
            assert_eq!(mag.len(), 50);
        }
    }

    #[test]
    fn recording_is_sorted_and_static_in_holds() {
        let mut sc = ImuScenario::hard(5, 150);
        sc.mag_rate_hz = 75.0;
        let r = generate_recording(&sc, 9);
        assert!(r.accel.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(r.mag.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(r.truth.holds_s.len(), 5);
        for q in &r.truth.body_from_earth {
            assert!((q * Vector3::z()).z >= 70f64.to_radians().cos() - 1e-12);
        }
        let (t0, t1) = r.truth.holds_s[2];
        let gyro_in_hold = r.gyro.iter().filter(|(t, _)| *t > t0 && *t < t1);
        // static: only noise of 2 mrad/s
        assert!(gyro_in_hold.map(|(_, w)| w.norm()).fold(0.0, f64::max) < 0.02);
    }
}
