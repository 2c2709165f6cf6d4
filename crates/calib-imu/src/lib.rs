//! Simultaneous magnetometer + accelerometer calibration from static poses (maximum likelihood),
//! after spec `imu.md` section C (Miranda et al. 2015 outline; our own derivation).
//!
//! # Entry points
//! [`Calibrator::new`] with a [`Config`], [`Calibrator::push`] every sample
//! ([`Observation::accel`], [`Observation::mag`], optional [`Observation::gyro`], each with its
//! own rate and timestamps), [`Calibrator::progress`] for coverage / readiness, and
//! [`Calibrator::solve`] for a [`Report`]. The default [`DetectionConfig`] wants truly still
//! poses (a sensor resting on a surface); [`DetectionConfig::hand_held`] accepts the tremor of
//! poses held by hand (quasi-static sets). Already-reduced sets can be given with
//! [`Calibrator::push_set`]. [`Estimate::correct_accel`] / [`Estimate::correct_mag`] apply a result.
//!
//! # Units and conventions
//! - Accelerometer: m/s^2, ROS specific force (a level, still sensor reads about +9.81 on its
//!   up axis). Magnetometer: tesla. Gyroscope: rad/s (used only to detect stillness).
//! - Model per static set `i` with body_from_earth rotation `R_i`:
//!   `y_a = K_a R_i g + b_a + e_a`, `y_m = K_m R_i m + b_m + e_m`, `e_s ~ N(0, Sigma_s)` (full 3x3,
//!   same for every set), `g = (0, 0, 1)`, `m = (cos dip, 0, sin dip)`.
//! - **The gains map calibrated unit vectors to raw readings** (raw = K v + b). `K_a` is in m/s^2
//!   per unit gravity direction (about 9.81 I), `K_m` in tesla per unit field direction (about
//!   the local intensity times the soft-iron matrix). Corrections invert them:
//!   `v_a = K_a^-1 (y_a - b_a)` (unit; times g0 in [`Estimate::correct_accel`]) and
//!   `v_m = K_m^-1 (y_m - b_m)` (unit field direction in the accelerometer body frame).
//! - Gauge (spec C.2): Earth frame z up, x towards magnetic north (horizontal field), so
//!   `m_y = 0`; body frame fixed by `K_a` upper-triangular with positive diagonal; `|g| = |m| = 1`.
//!   `dip` is the field **elevation above the horizon** (rad): negative in the northern
//!   hemisphere; the conventional inclination is `-dip`.
//!
//! # Residuals (after reduction to set means `ybar` and scatters `S`)
//! `l = -1/2 sum_s sum_i n_si [ log|Sigma_s| + tr(Sigma_s^-1 S_si) + r_si^T Sigma_s^-1 r_si ]`, with
//! `r_ai = ybar_ai - K_a R_i g - b_a`, `r_mi = ybar_mi - K_m R_i m - b_m`. Block-coordinate ascent
//! (orientations, accelerometer GLS, magnetometer OLS, dip, closed-form covariances), then a
//! joint Levenberg-Marquardt on all mean parameters at fixed covariances, then a last covariance
//! update. Parameter covariances are `(J^T J)^-1` of the whitened mean residuals.
//!
//! # Observability
//! 22 global unknowns + 3 per set: at least 9 static sets are required (fewer are refused), 12
//! generic orientations for "ready", 24-48 spread over the sphere recommended. Poses must
//! include large tilts (upside down helps): if every gravity direction lies within
//! [`Config::min_gravity_spread_deg`] of one direction, or in one plane, the accelerometer gain
//! along the missing axis is not observable and the solve is refused. The magnetometer must see
//! the field from directions spanning at least [`Config::min_field_spread_deg`].
#![deny(missing_docs)]

mod detect;
mod error;
mod model;

pub use detect::{Candidate, DetectionConfig, SetRejection, SetStats, TimedVector, detect_sets, reduce};
pub use error::Error;
pub use model::NoiseModel;

use calib_core::geodesic::CoverageMask;
use calib_core::lm::Termination as LmTermination;
use calib_core::stats;
use detect::Scanner;
use model::{Fit, FreeMag, Options, WorkSet, field_dir};
use nalgebra::{DMatrix, Matrix3, SymmetricEigen, UnitQuaternion, Vector3};

/// Standard gravity (m/s^2).
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;
/// Fewest sets the estimator accepts (the algebraic ellipsoid initialisation needs 9).
pub const MIN_SETS_HARD: usize = 9;

/// Which sensor a sample comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sensor {
    /// Accelerometer (m/s^2).
    Accel,
    /// Magnetometer (T).
    Mag,
    /// Gyroscope (rad/s).
    Gyro,
}

/// One sample of one sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The sensor.
    pub sensor: Sensor,
    /// Time and reading.
    pub sample: TimedVector,
}

impl Observation {
    /// Accelerometer sample: time (s), specific force (m/s^2).
    pub fn accel(t_s: f64, v: Vector3<f64>) -> Self {
        Self { sensor: Sensor::Accel, sample: TimedVector { t_s, v } }
    }
    /// Magnetometer sample: time (s), field (T).
    pub fn mag(t_s: f64, v: Vector3<f64>) -> Self {
        Self { sensor: Sensor::Mag, sample: TimedVector { t_s, v } }
    }
    /// Gyroscope sample: time (s), angular rate (rad/s).
    pub fn gyro(t_s: f64, v: Vector3<f64>) -> Self {
        Self { sensor: Sensor::Gyro, sample: TimedVector { t_s, v } }
    }
}

/// Why a sample was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleRejection {
    /// NaN or infinite time or reading.
    NonFinite,
    /// All three axes exactly zero (a sensor dropout).
    Zero,
    /// An axis at or beyond the configured saturation limit.
    Saturated,
    /// Time before the previous sample of the same sensor.
    OutOfOrder,
    /// Same time as the previous sample of the same sensor.
    Duplicate,
}

impl std::fmt::Display for SampleRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SampleRejection::NonFinite => "non-finite time or reading",
            SampleRejection::Zero => "all-zero reading (sensor dropout)",
            SampleRejection::Saturated => "axis at the saturation limit",
            SampleRejection::OutOfOrder => "timestamp before the previous sample",
            SampleRejection::Duplicate => "duplicated timestamp",
        })
    }
}

/// A sample was stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Accepted {
    /// Its sensor.
    pub sensor: Sensor,
}

/// A sample was dropped (counted in [`SampleCounts`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rejected {
    /// Its sensor.
    pub sensor: Sensor,
    /// Why.
    pub reason: SampleRejection,
}

/// Accepted / rejected sample counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleCounts {
    /// Accepted accelerometer samples.
    pub accel: usize,
    /// Accepted magnetometer samples.
    pub mag: usize,
    /// Accepted gyroscope samples.
    pub gyro: usize,
    /// Rejected: non-finite.
    pub non_finite: usize,
    /// Rejected: all-zero.
    pub zero: usize,
    /// Rejected: saturated.
    pub saturated: usize,
    /// Rejected: out of order.
    pub out_of_order: usize,
    /// Rejected: duplicated timestamp.
    pub duplicate: usize,
    /// Pauses longer than [`Config::max_stream_gap_s`] in the accelerometer stream.
    pub accel_gaps: usize,
    /// Same for the magnetometer stream.
    pub mag_gaps: usize,
}

impl SampleCounts {
    /// Total rejected samples.
    pub fn rejected(&self) -> usize {
        self.non_finite + self.zero + self.saturated + self.out_of_order + self.duplicate
    }
}

/// A known accelerometer calibration (raw = gain * unit + bias), held fixed by the solver.
#[derive(Clone, Debug, PartialEq)]
pub struct TrustedAccel {
    /// Gain (m/s^2 per unit gravity direction).
    pub gain: Matrix3<f64>,
    /// Bias (m/s^2).
    pub bias: Vector3<f64>,
}

/// Estimator settings. Units are in the names.
#[derive(Clone, Debug)]
pub struct Config {
    /// Static-set detector.
    pub detection: DetectionConfig,
    /// Gravity magnitude used by [`Estimate::correct_accel`] (m/s^2).
    pub gravity_m_s2: f64,
    /// Accelerometer samples with an axis at or beyond this are dropped (m/s^2).
    pub accel_saturation_m_s2: f64,
    /// Magnetometer samples with an axis at or beyond this are dropped (T).
    pub mag_saturation_t: f64,
    /// Gyroscope samples with an axis at or beyond this are dropped (rad/s).
    pub gyro_saturation_rad_s: f64,
    /// Fewest sets solved (>= [`MIN_SETS_HARD`]).
    pub min_sets: usize,
    /// Sets needed before [`Progress::ready`].
    pub ready_min_sets: usize,
    /// Refuse when all gravity directions lie within this angle of one direction (deg).
    pub min_gravity_spread_deg: f64,
    /// Refuse when the gravity directions are this close to one plane (smallest eigenvalue of
    /// their second-moment matrix; 1/3 for a uniform sphere, 0 for a plane).
    pub min_gravity_planarity: f64,
    /// Refuse when all field directions lie within this angle of one direction (deg).
    pub min_field_spread_deg: f64,
    /// Subdivision level of the coverage grid (0: 20 cells, 1: 80 cells).
    pub coverage_level: u32,
    /// Gravity cells needed before [`Progress::ready`].
    pub ready_min_gravity_cells: usize,
    /// Known dip (field elevation above the horizon, rad); `None` estimates it.
    pub fixed_dip_rad: Option<f64>,
    /// Known accelerometer calibration; `None` estimates it.
    pub trusted_accel: Option<TrustedAccel>,
    /// Structure of the noise covariances.
    pub noise_model: NoiseModel,
    /// Block-coordinate sweeps at most.
    pub max_sweeps: usize,
    /// Stop sweeping when the log-likelihood changes by less than this, relative.
    pub sweep_rel_tol: f64,
    /// Finish with a joint LM on all parameters.
    pub joint_lm: bool,
    /// `false` reports the raw initialisation (ellipsoid fits, misalignment, dip, q-method)
    /// without the ML refinement: for diagnostics and comparisons.
    pub refine: bool,
    /// Per-set outlier test: reject a set whose whitened residual chi2 exceeds the
    /// `1 - outlier_probability` quantile of chi2(3) (times the median inflation).
    pub outlier_probability: f64,
    /// At most this many sets removed as outliers.
    pub max_outliers: usize,
    /// Also fit the magnetometer ellipsoid to every accepted magnetometer sample outside the
    /// static sets, each with its own unknown direction ("free" samples; the alignment and the
    /// dip still come from the static sets only). Hand-rotated recordings hold most of their
    /// field directions between the poses.
    pub mag_free_samples: bool,
    /// At most this many free samples enter the fit (evenly subsampled beyond, each kept one
    /// weighted by the stride): bounds the solve time of long recordings.
    pub max_free_mag_samples: usize,
    /// A pause longer than this in the accelerometer or magnetometer stream is counted and
    /// reported, and a stream that ends this much before the other is reported as stopped (s).
    pub max_stream_gap_s: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            detection: DetectionConfig::default(),
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            accel_saturation_m_s2: 16.0 * STANDARD_GRAVITY_M_S2,
            mag_saturation_t: 1e-2,
            gyro_saturation_rad_s: 40.0,
            min_sets: MIN_SETS_HARD,
            ready_min_sets: 12,
            min_gravity_spread_deg: 40.0,
            min_gravity_planarity: 0.02,
            min_field_spread_deg: 30.0,
            coverage_level: 0,
            ready_min_gravity_cells: 6,
            fixed_dip_rad: None,
            trusted_accel: None,
            noise_model: NoiseModel::Full,
            max_sweeps: 200,
            sweep_rel_tol: 1e-12,
            joint_lm: true,
            refine: true,
            outlier_probability: 1e-4,
            max_outliers: 3,
            mag_free_samples: true,
            max_free_mag_samples: 20_000,
            max_stream_gap_s: 1.0,
        }
    }
}

fn check(field: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), Error> {
    if ok && value.is_finite() { Ok(()) } else { Err(Error::InvalidConfig { field, value, reason }) }
}

impl Config {
    /// Validate ranges.
    pub fn validate(&self) -> Result<(), Error> {
        let d = &self.detection;
        check("detection.window_s", d.window_s, d.window_s > 0.0, "> 0")?;
        check("detection.accel_still_std_m_s2", d.accel_still_std_m_s2, d.accel_still_std_m_s2 > 0.0, "> 0")?;
        check("detection.mag_still_std_t", d.mag_still_std_t, d.mag_still_std_t > 0.0, "> 0")?;
        check("detection.gyro_still_rad_s", d.gyro_still_rad_s, d.gyro_still_rad_s > 0.0, "> 0")?;
        check("detection.accel_drift_m_s2", d.accel_drift_m_s2, d.accel_drift_m_s2 > 0.0, "> 0")?;
        check("detection.mag_drift_t", d.mag_drift_t, d.mag_drift_t > 0.0, "> 0")?;
        check("detection.min_set_s", d.min_set_s, d.min_set_s >= 0.0, ">= 0")?;
        check("detection.trim_s", d.trim_s, d.trim_s >= 0.0, ">= 0")?;
        check("detection.min_samples_per_set", d.min_samples_per_set as f64, d.min_samples_per_set >= 2, ">= 2")?;
        check("gravity_m_s2", self.gravity_m_s2, self.gravity_m_s2 > 0.0, "> 0")?;
        check("accel_saturation_m_s2", self.accel_saturation_m_s2, self.accel_saturation_m_s2 > 0.0, "> 0")?;
        check("mag_saturation_t", self.mag_saturation_t, self.mag_saturation_t > 0.0, "> 0")?;
        check("gyro_saturation_rad_s", self.gyro_saturation_rad_s, self.gyro_saturation_rad_s > 0.0, "> 0")?;
        check("min_sets", self.min_sets as f64, self.min_sets >= MIN_SETS_HARD, ">= 9")?;
        check("ready_min_sets", self.ready_min_sets as f64, self.ready_min_sets >= self.min_sets, ">= min_sets")?;
        check(
            "min_gravity_spread_deg",
            self.min_gravity_spread_deg,
            (0.0..=180.0).contains(&self.min_gravity_spread_deg),
            "in [0, 180]",
        )?;
        check(
            "min_field_spread_deg",
            self.min_field_spread_deg,
            (0.0..=180.0).contains(&self.min_field_spread_deg),
            "in [0, 180]",
        )?;
        check(
            "min_gravity_planarity",
            self.min_gravity_planarity,
            (0.0..=1.0 / 3.0).contains(&self.min_gravity_planarity),
            "in [0, 1/3]",
        )?;
        check("coverage_level", self.coverage_level as f64, self.coverage_level <= 3, "<= 3")?;
        if let Some(d) = self.fixed_dip_rad {
            check("fixed_dip_rad", d, d.abs() < std::f64::consts::FRAC_PI_2, "|dip| < pi/2")?;
        }
        if let Some(t) = &self.trusted_accel {
            let det = t.gain.determinant();
            check("trusted_accel.gain (determinant)", det, det > 0.0, "invertible, det > 0")?;
            check("trusted_accel.bias (norm)", t.bias.norm(), true, "finite")?;
        }
        check("max_sweeps", self.max_sweeps as f64, self.max_sweeps >= 1, ">= 1")?;
        check("max_stream_gap_s", self.max_stream_gap_s, self.max_stream_gap_s > 0.0, "> 0")?;
        check("max_free_mag_samples", self.max_free_mag_samples as f64, self.max_free_mag_samples >= 1, ">= 1")?;
        check("sweep_rel_tol", self.sweep_rel_tol, self.sweep_rel_tol >= 0.0, ">= 0")?;
        check(
            "outlier_probability",
            self.outlier_probability,
            self.outlier_probability > 0.0 && self.outlier_probability < 1.0,
            "in (0, 1)",
        )?;
        Ok(())
    }
}

/// Why the data cannot be solved (yet). Each variant says what to do about it.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// Fewer static sets than the solver needs.
    TooFewSets {
        /// sets found
        found: usize,
        /// sets required
        required: usize,
    },
    /// All gravity directions lie within a small cap.
    TiltLimited {
        /// angular radius of the cap containing all gravity directions (deg)
        spread_deg: f64,
        /// required (deg)
        required_deg: f64,
        /// body axis (0 x, 1 y, 2 z) closest to the cap's centre: its gain is not observable
        axis: usize,
        /// whether the cap is centred on that axis pointing up (+) or down (-)
        up: bool,
    },
    /// All gravity directions lie near one plane (rotation about a single axis).
    GravityCoplanar {
        /// smallest eigenvalue of the second moment of the directions
        planarity: f64,
        /// required
        required: f64,
    },
    /// The magnetometer sees (nearly) the same direction in every set.
    FieldNotMoving {
        /// angular radius of the cap containing all field directions (deg)
        spread_deg: f64,
        /// required (deg)
        required_deg: f64,
    },
    /// The initial ellipsoid fits failed (degenerate or inconsistent data).
    InitialisationFailed,
    /// Not ready only (never blocks a solve): more sets wanted.
    FewerSetsThanReady {
        /// sets found
        found: usize,
        /// wanted
        wanted: usize,
    },
    /// Not ready only: one sensor stopped publishing while the other goes on.
    SensorStopped {
        /// the silent sensor
        sensor: Sensor,
        /// time between its last sample and the other sensor's last sample (s)
        silent_s: f64,
    },
    /// Not ready only: a sensor paused (poses held during the pauses are lost).
    SensorGaps {
        /// the sensor
        sensor: Sensor,
        /// pauses longer than [`Config::max_stream_gap_s`]
        gaps: usize,
        /// the longest (s)
        longest_s: f64,
    },
    /// Not ready only: gravity directions cover too few grid cells.
    LowGravityCoverage {
        /// cells covered
        cells: usize,
        /// wanted
        wanted: usize,
        /// cells in the grid
        total: usize,
    },
}

impl Refusal {
    /// True if [`Calibrator::solve`] refuses because of it (the others only delay "ready").
    pub fn blocks_solve(&self) -> bool {
        !matches!(
            self,
            Refusal::FewerSetsThanReady { .. }
                | Refusal::LowGravityCoverage { .. }
                | Refusal::SensorStopped { .. }
                | Refusal::SensorGaps { .. }
        )
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::TooFewSets { found, required } => {
                write!(f, "only {found} static sets (need >= {required}): hold the sensor still in more orientations")
            }
            Refusal::TiltLimited { spread_deg, required_deg, axis, up } => {
                let name = ["x", "y", "z"][(*axis).min(2)];
                let pose = if *axis == 2 && *up {
                    "level".to_string()
                } else {
                    format!("body {}{name} up", if *up { "+" } else { "-" })
                };
                write!(
                    f,
                    "all sets within {spread_deg:.0} degrees of {pose} (need > {required_deg:.0}): \
                     accelerometer {name} gain not observable; tilt further, including upside down"
                )
            }
            Refusal::GravityCoplanar { planarity, required } => write!(
                f,
                "gravity directions nearly in one plane (planarity {planarity:.3} < {required:.3}): \
                 rotation about a single axis only; add poses about the other axes"
            ),
            Refusal::FieldNotMoving { spread_deg, required_deg } => write!(
                f,
                "magnetometer directions span only {spread_deg:.1} degrees (need > {required_deg:.0}): \
                 magnetometer stuck, saturated, or not rotating with the body"
            ),
            Refusal::InitialisationFailed => {
                f.write_str("ellipsoid initialisation failed: set means do not lie on an ellipsoid")
            }
            Refusal::FewerSetsThanReady { found, wanted } => {
                write!(f, "only {found} static sets (want >= {wanted} generic orientations)")
            }
            Refusal::SensorStopped { sensor, silent_s } => write!(
                f,
                "{} stopped publishing: no sample in the last {silent_s:.1} s of {} data",
                sensor_name(*sensor),
                sensor_name(other(*sensor))
            ),
            Refusal::SensorGaps { sensor, gaps, longest_s } => write!(
                f,
                "{} paused {gaps} times (longest {longest_s:.1} s): poses held during the pauses are lost",
                sensor_name(*sensor)
            ),
            Refusal::LowGravityCoverage { cells, wanted, total } => write!(
                f,
                "gravity directions cover {cells} of {total} cells (want >= {wanted}): spread the poses over the sphere"
            ),
        }
    }
}

fn sensor_name(s: Sensor) -> &'static str {
    match s {
        Sensor::Accel => "accelerometer",
        Sensor::Mag => "magnetometer",
        Sensor::Gyro => "gyroscope",
    }
}

fn other(s: Sensor) -> Sensor {
    if s == Sensor::Mag { Sensor::Accel } else { Sensor::Mag }
}

/// Coverage and readiness (ArduPilot compass-calibrator style).
#[derive(Clone, Debug)]
pub struct Progress {
    /// Sample counts.
    pub samples: SampleCounts,
    /// Static sets accepted so far.
    pub sets: usize,
    /// Still segments rejected (too short, too few samples).
    pub sets_rejected: usize,
    /// Fraction of the geodesic grid cells hit by the gravity directions of the sets.
    pub gravity_coverage: f64,
    /// Gravity cells hit.
    pub gravity_cells: usize,
    /// Fraction of cells hit by the (roughly hard-iron-centred) field directions.
    pub field_coverage: f64,
    /// Cells of the grid.
    pub total_cells: usize,
    /// Angular radius of the smallest cap holding every gravity direction (deg).
    pub gravity_spread_deg: f64,
    /// Same for the field directions (deg).
    pub field_spread_deg: f64,
    /// All gates pass.
    pub ready: bool,
    /// What is missing (empty when ready), most important first.
    pub reasons: Vec<Refusal>,
    /// Pauses and stops of the streams ([`Refusal::SensorGaps`], [`Refusal::SensorStopped`]):
    /// reported, never blocking (the sets already found stay good).
    pub stream_warnings: Vec<Refusal>,
}

/// Standard deviations of the estimate (same units as the estimate).
#[derive(Clone, Debug)]
pub struct EstimateStd {
    /// of `K_a` entries (zero below the diagonal and when trusted)
    pub accel_gain: Matrix3<f64>,
    /// of `b_a`
    pub accel_bias: Vector3<f64>,
    /// of `K_m` entries
    pub mag_gain: Matrix3<f64>,
    /// of `b_m`
    pub mag_bias: Vector3<f64>,
    /// of the dip (rad; 0 when fixed)
    pub dip_rad: f64,
    /// of the noise covariance entries, Wishart approximation `(S_jj S_kk + S_jk^2) / N`
    pub accel_noise_cov: Matrix3<f64>,
    /// same for the magnetometer
    pub mag_noise_cov: Matrix3<f64>,
    /// of each set orientation (rad, right perturbation of body_from_earth)
    pub orientation_rad: Vec<Vector3<f64>>,
}

/// The calibration (physical units; see the crate docs for the conventions).
#[derive(Clone, Debug)]
pub struct Estimate {
    /// `K_a` (m/s^2 per unit gravity direction), upper-triangular.
    pub accel_gain: Matrix3<f64>,
    /// `b_a` (m/s^2).
    pub accel_bias: Vector3<f64>,
    /// `K_m` (T per unit field direction), full: includes soft iron and the mag-to-accel
    /// misalignment.
    pub mag_gain: Matrix3<f64>,
    /// `b_m`, hard iron (T).
    pub mag_bias: Vector3<f64>,
    /// Field elevation above the horizon (rad); inclination = `-dip`.
    pub dip_rad: f64,
    /// Accelerometer per-sample noise covariance ((m/s^2)^2).
    pub accel_noise_cov: Matrix3<f64>,
    /// Magnetometer per-sample noise covariance (T^2).
    pub mag_noise_cov: Matrix3<f64>,
    /// body_from_earth of each used set (Earth: z up, x magnetic north).
    pub body_from_earth: Vec<UnitQuaternion<f64>>,
    /// Gravity used by [`Estimate::correct_accel`] (m/s^2).
    pub gravity_m_s2: f64,
}

impl Estimate {
    /// Calibrated specific force (m/s^2) in the accelerometer body frame:
    /// `g0 K_a^-1 (raw - b_a)`. `None` if `K_a` is singular.
    pub fn correct_accel(&self, raw_m_s2: &Vector3<f64>) -> Option<Vector3<f64>> {
        Some(self.accel_gain.try_inverse()? * (raw_m_s2 - self.accel_bias) * self.gravity_m_s2)
    }

    /// Calibrated field direction in the accelerometer body frame, in units of the local
    /// field intensity (norm ~1): `K_m^-1 (raw - b_m)`. Multiply by the intensity (T) from a
    /// field model for physical units. `None` if `K_m` is singular.
    pub fn correct_mag(&self, raw_t: &Vector3<f64>) -> Option<Vector3<f64>> {
        Some(self.mag_gain.try_inverse()? * (raw_t - self.mag_bias))
    }

    /// Split `K_m = U Q` with `U` upper-triangular (positive diagonal, T) and `Q` orthogonal
    /// (the magnetometer-to-accelerometer alignment, spec C.5.7). `None` if `K_m` is singular.
    pub fn mag_gain_rq(&self) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
        let j = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
        if self.mag_gain.determinant().abs() < f64::MIN_POSITIVE {
            return None;
        }
        let qr = (j * self.mag_gain).transpose().qr();
        let (q_t, r_t) = (qr.q(), qr.r());
        let mut u = j * r_t.transpose() * j;
        let mut q = j * q_t.transpose();
        let d = Matrix3::from_diagonal(&u.diagonal().map(|v| if v < 0.0 { -1.0 } else { 1.0 }));
        u *= d;
        q = d * q;
        Some((u, q))
    }
}

/// Residuals of one used set.
#[derive(Clone, Debug)]
pub struct SetResidual {
    /// Reduced interval start (s).
    pub t_start_s: f64,
    /// Reduced interval end (s).
    pub t_end_s: f64,
    /// Accelerometer samples.
    pub accel_n: usize,
    /// Magnetometer samples.
    pub mag_n: usize,
    /// Mean residual `ybar - mu` (m/s^2).
    pub accel_residual_m_s2: Vector3<f64>,
    /// Mean residual (T).
    pub mag_residual_t: Vector3<f64>,
    /// `sqrt(n) Sigma^-1/2 r` for the accelerometer (unitless; ~N(0, I) minus dof).
    pub accel_whitened: Vector3<f64>,
    /// Same for the magnetometer.
    pub mag_whitened: Vector3<f64>,
    /// `|accel_whitened|^2 + |mag_whitened|^2`.
    pub chi2: f64,
}

/// What happened to one candidate segment.
#[derive(Clone, Debug)]
pub struct SetRecord {
    /// Still segment start (s; `NaN` for sets given with [`Calibrator::push_set`]).
    pub t_start_s: f64,
    /// Still segment end (s).
    pub t_end_s: f64,
    /// `Ok(index into Report::set_residuals)` or why it was not used.
    pub status: Result<usize, SetRejection>,
}

/// How the refinement stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The block-coordinate sweeps converged (and the joint LM, if run, finished).
    Converged,
    /// [`Config::max_sweeps`] reached; the joint LM (if run) refined from there.
    MaxSweeps,
}

/// Result of [`Calibrator::solve`].
#[derive(Clone, Debug)]
pub struct Report {
    /// The calibration; `None` when refused (see [`Report::refusals`]).
    pub estimate: Option<Estimate>,
    /// Standard deviations of the estimate (`None` if refused or `J^T J` singular).
    pub std: Option<EstimateStd>,
    /// Covariance of the global parameters in physical units, order:
    /// `K_a` upper entries (00, 01, 02, 11, 12, 22), `b_a` (both absent when trusted), `K_m`
    /// row-major, `b_m`, dip (absent when fixed).
    pub covariance: Option<DMatrix<f64>>,
    /// Why the data was refused (non-empty iff `estimate` is `None`).
    pub refusals: Vec<Refusal>,
    /// Every candidate segment and pushed set, in time order, and its fate.
    pub sets: Vec<SetRecord>,
    /// Candidate segments + pushed sets.
    pub sets_found: usize,
    /// Sets used in the final estimate.
    pub sets_used: usize,
    /// Sets not used.
    pub sets_rejected: usize,
    /// Residuals of the used sets.
    pub set_residuals: Vec<SetResidual>,
    /// RMS of all whitened residual components.
    pub whitened_rms: f64,
    /// Its expectation under the model, `sqrt((3M - p) / (6M))` (spec C.7).
    pub expected_whitened_rms: f64,
    /// Log-likelihood (physical units) after each block of each sweep of the final fit.
    pub loglik_per_block: Vec<f64>,
    /// Log-likelihood after each sweep (last entry: after the joint LM, if run).
    pub loglik_per_sweep: Vec<f64>,
    /// Sweeps done.
    pub sweeps: usize,
    /// How the sweeps ended.
    pub termination: Option<Termination>,
    /// How the joint LM ended (`None` if not run).
    pub lm_termination: Option<LmTermination>,
    /// Sample counts.
    pub samples: SampleCounts,
    /// Non-blocking remarks (e.g. fewer sets than "ready").
    pub warnings: Vec<Refusal>,
    /// Magnetometer samples outside the static sets that entered the fit (after subsampling;
    /// 0 when [`Config::mag_free_samples`] is off or samples were given as sets).
    pub free_mag_samples: usize,
    /// Variance of the free samples' residuals relative to the static noise (>= 1): how far
    /// the moving readings are from the fitted ellipsoid beyond sensor noise.
    pub free_mag_variance_factor: f64,
    /// RMS of the free samples' residual norms (T).
    pub free_mag_residual_rms_t: f64,
}

/// Accumulates samples; see the crate docs.
#[derive(Clone, Debug)]
pub struct Calibrator {
    cfg: Config,
    accel: Vec<TimedVector>,
    mag: Vec<TimedVector>,
    gyro: Vec<TimedVector>,
    pushed_sets: Vec<SetStats>,
    counts: SampleCounts,
    /// detector state over the stored samples (advanced on every accepted sample)
    scanner: Scanner,
    /// longest pause of the accelerometer / magnetometer stream (s)
    longest_gap_s: [f64; 2],
}

struct Geometry {
    gravity_spread_deg: f64,
    /// body axis nearest the mean gravity direction, and whether it points up
    gravity_axis: (usize, bool),
    field_spread_deg: f64,
    planarity: f64,
    gravity_cells: usize,
    field_cells: usize,
    total_cells: usize,
}

/// Angular radius (deg) of a small cap holding all unit vectors (centre tried at each vector
/// and at their mean; an upper bound of the minimal cap).
fn spread_deg(dirs: &[Vector3<f64>]) -> f64 {
    if dirs.is_empty() {
        return 0.0;
    }
    let mut centres: Vec<Vector3<f64>> = dirs.to_vec();
    let mean = dirs.iter().sum::<Vector3<f64>>();
    if mean.norm() > 1e-9 {
        centres.push(mean.normalize());
    }
    centres
        .iter()
        .map(|c| dirs.iter().map(|d| c.dot(d).clamp(-1.0, 1.0).acos()).fold(0.0, f64::max))
        .fold(f64::INFINITY, f64::min)
        .to_degrees()
}

fn geometry(sets: &[SetStats], level: u32) -> Geometry {
    let grav: Vec<Vector3<f64>> =
        sets.iter().filter(|s| s.accel_mean.norm() > 0.0).map(|s| s.accel_mean.normalize()).collect();
    let mag_means: Vec<Vector3<f64>> = sets.iter().map(|s| s.mag_mean).collect();
    // rough hard-iron centre: sphere fit when possible, else the mean
    let centre = if mag_means.len() >= 4 {
        let scale = mag_means.iter().map(|v| v.norm()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        let scaled: Vec<Vector3<f64>> = mag_means.iter().map(|v| v / scale).collect();
        model::sphere_centre(&scaled).map(|c| c * scale)
    } else {
        None
    }
    .unwrap_or_else(|| mag_means.iter().sum::<Vector3<f64>>() / mag_means.len().max(1) as f64);
    let field: Vec<Vector3<f64>> = mag_means
        .iter()
        .filter_map(|v| {
            let d = v - centre;
            (d.norm() > 0.0).then(|| d.normalize())
        })
        .collect();
    let mut second = Matrix3::zeros();
    for d in &grav {
        second += d * d.transpose();
    }
    let planarity =
        if grav.is_empty() { 0.0 } else { SymmetricEigen::new(second / grav.len() as f64).eigenvalues.min() };
    let mut gm = CoverageMask::new(level);
    let mut fm = CoverageMask::new(level);
    for d in &grav {
        gm.add(d);
    }
    for d in &field {
        fm.add(d);
    }
    // a stuck magnetometer gives identical means: zero spread even if the centre is arbitrary
    let mag_range = mag_means.iter().map(|v| (v - mag_means[0]).norm()).fold(0.0, f64::max);
    let field_spread = if mag_range == 0.0 { 0.0 } else { spread_deg(&field) };
    let mean_g = grav.iter().sum::<Vector3<f64>>();
    let axis = mean_g.iamax();
    Geometry {
        gravity_axis: (axis, mean_g[axis] >= 0.0),
        gravity_spread_deg: spread_deg(&grav),
        field_spread_deg: field_spread,
        planarity,
        gravity_cells: gm.covered_cells(),
        field_cells: fm.covered_cells(),
        total_cells: gm.grid().num_cells(),
    }
}

fn blocking_refusals(cfg: &Config, n_sets: usize, g: &Geometry) -> Vec<Refusal> {
    let mut r = Vec::new();
    if n_sets < cfg.min_sets {
        r.push(Refusal::TooFewSets { found: n_sets, required: cfg.min_sets });
    }
    if n_sets == 0 {
        return r;
    }
    let accel_free = cfg.trusted_accel.is_none();
    if accel_free && g.gravity_spread_deg < cfg.min_gravity_spread_deg {
        r.push(Refusal::TiltLimited {
            spread_deg: g.gravity_spread_deg,
            required_deg: cfg.min_gravity_spread_deg,
            axis: g.gravity_axis.0,
            up: g.gravity_axis.1,
        });
    } else if accel_free && g.planarity < cfg.min_gravity_planarity {
        r.push(Refusal::GravityCoplanar { planarity: g.planarity, required: cfg.min_gravity_planarity });
    }
    if g.field_spread_deg < cfg.min_field_spread_deg {
        r.push(Refusal::FieldNotMoving { spread_deg: g.field_spread_deg, required_deg: cfg.min_field_spread_deg });
    }
    r
}

fn readiness_warnings(cfg: &Config, n_sets: usize, g: &Geometry) -> Vec<Refusal> {
    let mut r = Vec::new();
    if n_sets < cfg.ready_min_sets {
        r.push(Refusal::FewerSetsThanReady { found: n_sets, wanted: cfg.ready_min_sets });
    }
    if g.gravity_cells < cfg.ready_min_gravity_cells {
        r.push(Refusal::LowGravityCoverage {
            cells: g.gravity_cells,
            wanted: cfg.ready_min_gravity_cells,
            total: g.total_cells,
        });
    }
    r
}

/// A free magnetometer reading (T) and the index of the used set holding it, if any.
type FreeReading = (Vector3<f64>, Option<usize>);

/// Output of one fit on a fixed list of sets (physical units).
struct PhysFit {
    estimate: Estimate,
    std: Option<EstimateStd>,
    covariance: Option<DMatrix<f64>>,
    residuals: Vec<SetResidual>,
    fit: Fit,
    ll_offset: f64,
    free_rms: f64,
    free_n: usize,
}

fn median_norm(v: impl Iterator<Item = f64>) -> f64 {
    let all: Vec<f64> = v.collect();
    stats::median(&all).unwrap_or(1.0)
}

fn fit_sets(cfg: &Config, sets: &[SetStats], free_raw: &[FreeReading], free_count: f64) -> Option<PhysFit> {
    let s_a = median_norm(sets.iter().map(|s| s.accel_mean.norm()));
    let s_m = median_norm(sets.iter().map(|s| s.mag_mean.norm()));
    if !(s_a > 0.0 && s_m > 0.0) {
        return None;
    }
    let work: Vec<WorkSet> = sets
        .iter()
        .map(|s| WorkSet {
            na: s.accel_n as f64,
            ya: s.accel_mean / s_a,
            sa: s.accel_scatter / (s_a * s_a),
            nm: s.mag_n as f64,
            nme: s.mag_n as f64,
            ym: s.mag_mean / s_m,
            sm: s.mag_scatter / (s_m * s_m),
        })
        .collect();
    let free: Vec<FreeMag> =
        free_raw.iter().map(|(y, set)| FreeMag { y: y / s_m, count: free_count, set: *set, w: free_count }).collect();
    let opts = Options {
        fixed_dip: cfg.fixed_dip_rad,
        trusted_accel: cfg.trusted_accel.as_ref().map(|t| (t.gain / s_a, t.bias / s_a)),
        noise_model: cfg.noise_model,
        max_sweeps: cfg.max_sweeps,
        sweep_rel_tol: cfg.sweep_rel_tol,
        joint_lm: cfg.joint_lm,
        refine: cfg.refine,
    };
    let (p0, ca0, cm0) = model::initialise(&work, &free, &opts)?;
    let fit = model::refine(&work, &free, p0, ca0, cm0, &opts);
    let p = &fit.params;
    if !(p.ka.iter().chain(p.km.iter()).all(|v| v.is_finite()) && p.dip.is_finite()) {
        return None;
    }
    let (na_tot, nm_tot) = (work.iter().map(|w| w.na).sum::<f64>(), work.iter().map(|w| w.nm).sum::<f64>());
    let ll_offset = -3.0 * na_tot * s_a.ln() - 3.0 * nm_tot * s_m.ln();
    let estimate = Estimate {
        accel_gain: p.ka * s_a,
        accel_bias: p.ba * s_a,
        mag_gain: p.km * s_m,
        mag_bias: p.bm * s_m,
        dip_rad: p.dip,
        accel_noise_cov: fit.cov_a * (s_a * s_a),
        mag_noise_cov: fit.cov_m * (s_m * s_m),
        body_from_earth: p.rs.iter().map(UnitQuaternion::from_rotation_matrix).collect(),
        gravity_m_s2: cfg.gravity_m_s2,
    };
    // residuals
    let la_inv = fit.cov_a.cholesky().and_then(|c| c.l().try_inverse());
    let lm_inv = fit.cov_m.cholesky().and_then(|c| c.l().try_inverse());
    let m = field_dir(p.dip);
    let residuals = sets
        .iter()
        .zip(&work)
        .zip(&p.rs)
        .map(|((s, w), r)| {
            let ra = w.ya - (p.ka * (r * model::G_EARTH) + p.ba);
            let rm = w.ym - (p.km * (r * m) + p.bm);
            let wa = la_inv.map(|l| l * ra * w.na.sqrt()).unwrap_or_default();
            let wm = lm_inv.map(|l| l * rm * w.nm.sqrt()).unwrap_or_default();
            SetResidual {
                t_start_s: s.t_start_s,
                t_end_s: s.t_end_s,
                accel_n: s.accel_n,
                mag_n: s.mag_n,
                accel_residual_m_s2: ra * s_a,
                mag_residual_t: rm * s_m,
                accel_whitened: wa,
                mag_whitened: wm,
                chi2: wa.norm_squared() + wm.norm_squared(),
            }
        })
        .collect();
    // covariances in physical units
    let ly = fit.layout;
    let (covariance, std) = match &fit.param_cov {
        Some(c) => {
            let g = ly.globals();
            let mut d = vec![1.0; g];
            if let Some(o) = ly.accel {
                d[o..o + 9].iter_mut().for_each(|v| *v = s_a);
            }
            d[ly.mag..ly.mag + 12].iter_mut().for_each(|v| *v = s_m);
            let mut cp = c.globals.clone();
            for i in 0..g {
                for j in 0..g {
                    cp[(i, j)] *= d[i] * d[j];
                }
            }
            let sd = |i: usize| cp[(i, i)].max(0.0).sqrt();
            let mut accel_gain = Matrix3::zeros();
            let mut accel_bias = Vector3::zeros();
            if let Some(o) = ly.accel {
                for (k, &(r, c)) in model::UPPER.iter().enumerate() {
                    accel_gain[(r, c)] = sd(o + k);
                }
                accel_bias = Vector3::new(sd(o + 6), sd(o + 7), sd(o + 8));
            }
            let mag_gain = Matrix3::from_fn(|r, c| sd(ly.mag + 3 * r + c));
            let mag_bias = Vector3::new(sd(ly.mag + 9), sd(ly.mag + 10), sd(ly.mag + 11));
            let wishart = |s: &Matrix3<f64>, n: f64| {
                Matrix3::from_fn(|j, k| ((s[(j, j)] * s[(k, k)] + s[(j, k)] * s[(j, k)]) / n).sqrt())
            };
            let std = EstimateStd {
                accel_gain,
                accel_bias,
                mag_gain,
                mag_bias,
                dip_rad: ly.dip.map(sd).unwrap_or(0.0),
                accel_noise_cov: wishart(&estimate.accel_noise_cov, na_tot),
                mag_noise_cov: wishart(&estimate.mag_noise_cov, nm_tot),
                orientation_rad: c.rot_diag.iter().map(|v| v.map(|x| x.max(0.0).sqrt())).collect(),
            };
            (Some(cp), Some(std))
        }
        None => (None, None),
    };
    let free_rms = {
        let r: Vec<f64> = free.iter().zip(&p.us).map(|(f, u)| (f.y - (p.km * u + p.bm)).norm() * s_m).collect();
        stats::rms(&r).unwrap_or(0.0)
    };
    Some(PhysFit { estimate, std, covariance, residuals, fit, ll_offset, free_rms, free_n: free.len() })
}

impl Calibrator {
    /// New calibrator; `Err` for an invalid config.
    pub fn new(cfg: Config) -> Result<Self, Error> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            accel: Vec::new(),
            mag: Vec::new(),
            gyro: Vec::new(),
            pushed_sets: Vec::new(),
            counts: SampleCounts::default(),
            scanner: Scanner::default(),
            longest_gap_s: [0.0; 2],
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Store one sample (validated; rejections are counted).
    pub fn push(&mut self, obs: Observation) -> Result<Accepted, Rejected> {
        let s = obs.sample;
        let (stream, limit) = match obs.sensor {
            Sensor::Accel => (&mut self.accel, self.cfg.accel_saturation_m_s2),
            Sensor::Mag => (&mut self.mag, self.cfg.mag_saturation_t),
            Sensor::Gyro => (&mut self.gyro, self.cfg.gyro_saturation_rad_s),
        };
        let reason = if !s.t_s.is_finite() || !s.v.iter().all(|v| v.is_finite()) {
            Some(SampleRejection::NonFinite)
        } else if s.v == Vector3::zeros() && obs.sensor != Sensor::Gyro {
            // an exactly zero gyro reading is plausible when still; accel / mag are never zero
            Some(SampleRejection::Zero)
        } else if s.v.amax() >= limit {
            Some(SampleRejection::Saturated)
        } else {
            match stream.last() {
                Some(l) if s.t_s < l.t_s => Some(SampleRejection::OutOfOrder),
                Some(l) if s.t_s == l.t_s => Some(SampleRejection::Duplicate),
                _ => None,
            }
        };
        let c = &mut self.counts;
        match reason {
            Some(reason) => {
                match reason {
                    SampleRejection::NonFinite => c.non_finite += 1,
                    SampleRejection::Zero => c.zero += 1,
                    SampleRejection::Saturated => c.saturated += 1,
                    SampleRejection::OutOfOrder => c.out_of_order += 1,
                    SampleRejection::Duplicate => c.duplicate += 1,
                }
                Err(Rejected { sensor: obs.sensor, reason })
            }
            None => {
                let gap = stream.last().map_or(0.0, |l| s.t_s - l.t_s);
                if gap > self.cfg.max_stream_gap_s {
                    match obs.sensor {
                        Sensor::Accel => c.accel_gaps += 1,
                        Sensor::Mag => c.mag_gaps += 1,
                        Sensor::Gyro => {}
                    }
                    let k = usize::from(obs.sensor == Sensor::Mag);
                    if obs.sensor != Sensor::Gyro {
                        self.longest_gap_s[k] = self.longest_gap_s[k].max(gap);
                    }
                }
                stream.push(s);
                match obs.sensor {
                    Sensor::Accel => c.accel += 1,
                    Sensor::Mag => c.mag += 1,
                    Sensor::Gyro => c.gyro += 1,
                }
                self.scanner.advance(&self.accel, &self.mag, &self.gyro, &self.cfg.detection, false);
                Ok(Accepted { sensor: obs.sensor })
            }
        }
    }

    /// Add an already-reduced static set (from another detector, or a replayed session).
    /// Rejected (`Err` with the reason) if it has too few samples or non-finite values.
    pub fn push_set(&mut self, set: SetStats) -> Result<(), SetRejection> {
        let min = self.cfg.detection.min_samples_per_set;
        let finite = set
            .accel_mean
            .iter()
            .chain(set.mag_mean.iter())
            .chain(set.accel_scatter.iter())
            .chain(set.mag_scatter.iter())
            .all(|v| v.is_finite());
        if set.accel_n < min || set.mag_n < min || !finite {
            return Err(SetRejection::TooFewSamples { accel: set.accel_n, mag: set.mag_n, min });
        }
        self.pushed_sets.push(set);
        Ok(())
    }

    fn candidates(&self) -> Vec<Candidate> {
        // finish a copy of the incremental detector: O(samples since the last closed window)
        let mut scan = self.scanner.clone();
        scan.advance(&self.accel, &self.mag, &self.gyro, &self.cfg.detection, true);
        let mut c = scan.done;
        c.extend(self.pushed_sets.iter().map(|s| Candidate {
            t_start_s: f64::NAN,
            t_end_s: f64::NAN,
            outcome: Ok(s.clone()),
        }));
        c
    }

    /// Free magnetometer samples (working units not applied): every accepted sample outside
    /// the `removed` intervals (outlier sets), with the index into `used` of the set holding
    /// it, evenly subsampled to at most [`Config::max_free_mag_samples`], and the count each
    /// stands for.
    fn free_mag(&self, used: &[(usize, SetStats)], removed: &[(f64, f64)]) -> (Vec<FreeReading>, f64) {
        if !self.cfg.mag_free_samples {
            return (Vec::new(), 1.0);
        }
        let inside = |t: f64, iv: &[(f64, f64, usize)]| iv.iter().find(|(a, b, _)| *a <= t && t <= *b).map(|x| x.2);
        let mut iv: Vec<(f64, f64, usize)> = used
            .iter()
            .enumerate()
            .filter(|(_, (_, s))| s.t_start_s.is_finite())
            .map(|(k, (_, s))| (s.t_start_s, s.t_end_s, k))
            .collect();
        iv.sort_by(|a, b| a.0.total_cmp(&b.0));
        let rem: Vec<(f64, f64, usize)> = removed.iter().map(|&(a, b)| (a, b, 0)).collect();
        let n = self.mag.len();
        let stride = n.div_ceil(self.cfg.max_free_mag_samples).max(1);
        // sets are few: a linear scan per kept sample is cheap next to the solve
        let out = self
            .mag
            .iter()
            .step_by(stride)
            .filter(|s| inside(s.t_s, &rem).is_none())
            .map(|s| (s.v, inside(s.t_s, &iv)))
            .collect();
        (out, stride as f64)
    }

    /// Pauses and stops of the two streams (non-blocking remarks).
    fn stream_warnings(&self) -> Vec<Refusal> {
        let mut r = Vec::new();
        let c = &self.counts;
        for (k, (sensor, gaps)) in [(Sensor::Accel, c.accel_gaps), (Sensor::Mag, c.mag_gaps)].into_iter().enumerate() {
            if gaps > 0 {
                r.push(Refusal::SensorGaps { sensor, gaps, longest_s: self.longest_gap_s[k] });
            }
        }
        if let (Some(a), Some(m)) = (self.accel.last(), self.mag.last()) {
            let d = a.t_s - m.t_s;
            if d > self.cfg.max_stream_gap_s {
                r.push(Refusal::SensorStopped { sensor: Sensor::Mag, silent_s: d });
            } else if -d > self.cfg.max_stream_gap_s {
                r.push(Refusal::SensorStopped { sensor: Sensor::Accel, silent_s: -d });
            }
        }
        r
    }

    /// Coverage and readiness. The detector runs incrementally in [`Calibrator::push`], so this
    /// costs O(sets + samples of the open window), cheap enough to call per message.
    pub fn progress(&self) -> Progress {
        let cands = self.candidates();
        let sets: Vec<SetStats> = cands.iter().filter_map(|c| c.outcome.as_ref().ok().cloned()).collect();
        let g = geometry(&sets, self.cfg.coverage_level);
        let mut reasons = blocking_refusals(&self.cfg, sets.len(), &g);
        reasons.extend(readiness_warnings(&self.cfg, sets.len(), &g));
        let total = g.total_cells.max(1) as f64;
        Progress {
            samples: self.counts,
            sets: sets.len(),
            sets_rejected: cands.len() - sets.len(),
            gravity_coverage: g.gravity_cells as f64 / total,
            gravity_cells: g.gravity_cells,
            field_coverage: g.field_cells as f64 / total,
            total_cells: g.total_cells,
            gravity_spread_deg: g.gravity_spread_deg,
            field_spread_deg: g.field_spread_deg,
            ready: reasons.is_empty(),
            reasons,
            stream_warnings: self.stream_warnings(),
        }
    }

    /// Detect, reduce, check observability, estimate (with per-set outlier rejection).
    /// Refusals are data in the [`Report`]; this never panics on bad input.
    pub fn solve(&self) -> Result<Report, Error> {
        let cands = self.candidates();
        let mut records: Vec<SetRecord> = cands
            .iter()
            .map(|c| SetRecord {
                t_start_s: c.t_start_s,
                t_end_s: c.t_end_s,
                status: c.outcome.as_ref().map(|_| 0).map_err(|e| e.clone()),
            })
            .collect();
        // (record index, set)
        let mut used: Vec<(usize, SetStats)> =
            cands.iter().enumerate().filter_map(|(i, c)| c.outcome.as_ref().ok().map(|s| (i, s.clone()))).collect();
        let mut report = Report {
            estimate: None,
            std: None,
            covariance: None,
            refusals: Vec::new(),
            sets: Vec::new(),
            sets_found: cands.len(),
            sets_used: 0,
            sets_rejected: 0,
            set_residuals: Vec::new(),
            whitened_rms: f64::NAN,
            expected_whitened_rms: f64::NAN,
            loglik_per_block: Vec::new(),
            loglik_per_sweep: Vec::new(),
            sweeps: 0,
            termination: None,
            lm_termination: None,
            samples: self.counts,
            warnings: Vec::new(),
            free_mag_samples: 0,
            free_mag_variance_factor: 1.0,
            free_mag_residual_rms_t: 0.0,
        };
        let finish = |mut report: Report, records: Vec<SetRecord>| {
            report.sets_rejected = records.iter().filter(|r| r.status.is_err()).count();
            report.sets = records;
            report
        };
        let sets_only = |u: &[(usize, SetStats)]| u.iter().map(|(_, s)| s.clone()).collect::<Vec<_>>();
        let g = geometry(&sets_only(&used), self.cfg.coverage_level);
        report.refusals = blocking_refusals(&self.cfg, used.len(), &g);
        report.warnings = readiness_warnings(&self.cfg, used.len(), &g);
        report.warnings.extend(self.stream_warnings());
        if !report.refusals.is_empty() {
            return Ok(finish(report, records));
        }
        let mut removed: Vec<(f64, f64)> = Vec::new();
        let mut outliers = 0;
        let pf = loop {
            let (free, free_count) = self.free_mag(&used, &removed);
            let Some(pf) = fit_sets(&self.cfg, &sets_only(&used), &free, free_count) else {
                report.refusals.push(Refusal::InitialisationFailed);
                return Ok(finish(report, records));
            };
            let chi: Vec<f64> = pf.residuals.iter().map(|r| r.chi2).collect();
            let inflation = (stats::median(&chi).unwrap_or(0.0) / stats::chi2_quantile(0.5, 3.0)).max(1.0);
            let threshold = stats::chi2_quantile(1.0 - self.cfg.outlier_probability, 3.0) * inflation;
            let worst = chi.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, c)| (i, *c));
            match worst {
                Some((i, c)) if c > threshold && outliers < self.cfg.max_outliers && used.len() > self.cfg.min_sets => {
                    let (rec, set) = used.remove(i);
                    // the whole still segment and a window either side: the disturbance that
                    // made the set an outlier is there too, not only in the trimmed interval
                    let (r, w) = (&records[rec], self.cfg.detection.window_s);
                    let (a, b) =
                        if r.t_start_s.is_finite() { (r.t_start_s, r.t_end_s) } else { (set.t_start_s, set.t_end_s) };
                    removed.push((a - w, b + w));
                    records[rec].status = Err(SetRejection::Outlier { chi2: c, threshold });
                    outliers += 1;
                }
                _ => break pf,
            }
        };
        for (k, (rec, _)) in used.iter().enumerate() {
            records[*rec].status = Ok(k);
        }
        let m = used.len();
        let all: Vec<f64> = pf
            .residuals
            .iter()
            .flat_map(|r| r.accel_whitened.iter().chain(r.mag_whitened.iter()).copied().collect::<Vec<_>>())
            .collect();
        report.whitened_rms = stats::rms(&all).unwrap_or(f64::NAN);
        let p = pf.fit.layout.globals() as f64;
        report.expected_whitened_rms = ((3.0 * m as f64 - p).max(0.0) / (6.0 * m as f64)).sqrt();
        report.loglik_per_block = pf.fit.loglik_blocks.iter().map(|l| l + pf.ll_offset).collect();
        report.loglik_per_sweep = pf.fit.loglik_sweeps.iter().map(|l| l + pf.ll_offset).collect();
        report.sweeps = pf.fit.sweeps;
        report.termination =
            Some(if pf.fit.sweeps_converged { Termination::Converged } else { Termination::MaxSweeps });
        report.lm_termination = pf.fit.lm_termination;
        report.sets_used = m;
        report.free_mag_samples = pf.free_n;
        report.free_mag_variance_factor = pf.fit.free_kappa;
        report.free_mag_residual_rms_t = pf.free_rms;
        report.set_residuals = pf.residuals;
        report.covariance = pf.covariance;
        report.std = pf.std;
        report.estimate = Some(pf.estimate);
        Ok(finish(report, records))
    }
}
