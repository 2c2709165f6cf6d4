//! Static-set detection on time-stamped streams and reduction to sufficient statistics
//! (spec C.3).
//!
//! The accelerometer timeline is cut into consecutive windows of `window_s`. A window is still
//! when it holds enough samples of both sensors, every axis standard deviation is below the
//! sensor's threshold and (if a gyroscope is present) every angular rate is below its threshold.
//! Consecutive still windows whose means stay within the drift thresholds of the run's first
//! window are merged into a set; a set shorter than `min_set_s` is rejected; `trim_s` is dropped
//! at both ends and the remaining samples of each sensor are reduced to (count, mean, scatter).
//! The two sensors are paired by time only: each has its own rate and timestamps.
use nalgebra::{Matrix3, Vector3};

/// A time-stamped 3-vector sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedVector {
    /// Time (s), any epoch shared by all streams.
    pub t_s: f64,
    /// The reading.
    pub v: Vector3<f64>,
}

/// Thresholds of the static-set detector.
#[derive(Clone, Debug)]
pub struct DetectionConfig {
    /// Length of a detection window (s).
    pub window_s: f64,
    /// A window is still if every accelerometer axis std is below this (m/s^2).
    pub accel_still_std_m_s2: f64,
    /// A window is still if every magnetometer axis std is below this (T).
    pub mag_still_std_t: f64,
    /// A window is still if every gyroscope rate norm is below this (rad/s); ignored without gyro.
    pub gyro_still_rad_s: f64,
    /// A still window joins the current set only if its accelerometer mean is within this of
    /// the set's first window (m/s^2); catches slow rotations.
    pub accel_drift_m_s2: f64,
    /// Same for the magnetometer (T); catches rotations about the vertical.
    pub mag_drift_t: f64,
    /// Minimum duration of a set before trimming (s).
    pub min_set_s: f64,
    /// Dropped at both ends of a set (s).
    pub trim_s: f64,
    /// Minimum samples of each sensor in a set after trimming.
    pub min_samples_per_set: usize,
}

impl Default for DetectionConfig {
    fn default() -> Self {
        Self {
            window_s: 0.5,
            accel_still_std_m_s2: 0.1,
            mag_still_std_t: 2.0e-6,
            gyro_still_rad_s: 0.03,
            accel_drift_m_s2: 0.2,
            mag_drift_t: 2.0e-6,
            min_set_s: 1.0,
            trim_s: 0.2,
            min_samples_per_set: 10,
        }
    }
}

impl DetectionConfig {
    /// Preset for sensors rotated by hand between poses held against a surface or in the hand:
    /// tolerates tremor (0.35 m/s^2, 1.5 uT per axis within a window) and slow drift within a set.
    /// Quasi-static sets violate the static model slightly; expect larger residuals.
    pub fn hand_held() -> Self {
        Self {
            window_s: 0.5,
            accel_still_std_m_s2: 0.35,
            mag_still_std_t: 1.5e-6,
            gyro_still_rad_s: 0.15,
            accel_drift_m_s2: 0.6,
            mag_drift_t: 3.0e-6,
            min_set_s: 1.0,
            trim_s: 0.1,
            min_samples_per_set: 10,
        }
    }
}

/// Sufficient statistics of one static set, physical units.
#[derive(Clone, Debug, PartialEq)]
pub struct SetStats {
    /// Start of the reduced interval (s, after trimming).
    pub t_start_s: f64,
    /// End of the reduced interval (s).
    pub t_end_s: f64,
    /// Accelerometer samples reduced.
    pub accel_n: usize,
    /// Mean specific force (m/s^2).
    pub accel_mean: Vector3<f64>,
    /// Scatter `(1/n) sum (y - mean)(y - mean)^T` ((m/s^2)^2).
    pub accel_scatter: Matrix3<f64>,
    /// Magnetometer samples reduced.
    pub mag_n: usize,
    /// Mean field (T).
    pub mag_mean: Vector3<f64>,
    /// Scatter (T^2).
    pub mag_scatter: Matrix3<f64>,
}

/// Mean and scatter (divisor n) of readings; `None` when empty.
pub fn reduce(v: &[TimedVector]) -> Option<(usize, Vector3<f64>, Matrix3<f64>)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().fold(Vector3::zeros(), |a, s| a + s.v) / n;
    let sc = v.iter().fold(Matrix3::zeros(), |a, s| {
        let d = s.v - mean;
        a + d * d.transpose()
    }) / n;
    Some((v.len(), mean, sc))
}

impl SetStats {
    /// Reduce the samples of both sensors of one set.
    pub fn from_samples(accel: &[TimedVector], mag: &[TimedVector], t_start_s: f64, t_end_s: f64) -> Option<Self> {
        let (accel_n, accel_mean, accel_scatter) = reduce(accel)?;
        let (mag_n, mag_mean, mag_scatter) = reduce(mag)?;
        Some(Self { t_start_s, t_end_s, accel_n, accel_mean, accel_scatter, mag_n, mag_mean, mag_scatter })
    }
}

/// Why a candidate static segment did not become a set.
#[derive(Clone, Debug, PartialEq)]
pub enum SetRejection {
    /// Still for less than the minimum duration.
    TooShort {
        /// still duration (s)
        duration_s: f64,
        /// required (s)
        min_s: f64,
    },
    /// Too few samples of a sensor after trimming.
    TooFewSamples {
        /// accelerometer samples
        accel: usize,
        /// magnetometer samples
        mag: usize,
        /// required of each
        min: usize,
    },
    /// Rejected by the solver: its mean residual is inconsistent with the others (magnetic
    /// disturbance, motion, a bumped sensor).
    Outlier {
        /// whitened squared residual of the set
        chi2: f64,
        /// rejection threshold
        threshold: f64,
    },
}

impl std::fmt::Display for SetRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SetRejection::TooShort { duration_s, min_s } => {
                write!(f, "still for only {duration_s:.2} s (< {min_s:.2} s): hold each pose longer")
            }
            SetRejection::TooFewSamples { accel, mag, min } => {
                write!(f, "only {accel} accelerometer / {mag} magnetometer samples after trimming (< {min})")
            }
            SetRejection::Outlier { chi2, threshold } => write!(
                f,
                "residual chi2 {chi2:.1} > {threshold:.1}: inconsistent with the other sets \
                 (magnetic disturbance or motion)"
            ),
        }
    }
}

/// A candidate segment and its fate.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Start of the still segment (s, before trimming).
    pub t_start_s: f64,
    /// End of the still segment (s).
    pub t_end_s: f64,
    /// The reduced set, or why there is none.
    pub outcome: Result<SetStats, SetRejection>,
}

#[derive(Clone, Debug)]
struct WindowStats {
    mean_a: Vector3<f64>,
    mean_m: Vector3<f64>,
}

fn axis_std_max(v: &[TimedVector]) -> f64 {
    let n = v.len() as f64;
    let mean = v.iter().fold(Vector3::zeros(), |a, s| a + s.v) / n;
    let var = v.iter().fold(Vector3::zeros(), |a, s| a + (s.v - mean).component_mul(&(s.v - mean))) / n;
    var.amax().sqrt()
}

fn mean_of(v: &[TimedVector]) -> Vector3<f64> {
    v.iter().fold(Vector3::zeros(), |a, s| a + s.v) / v.len() as f64
}

/// Indices `[lo, hi)` of the samples with `t0 <= t < t1` (streams are sorted by time).
fn range(v: &[TimedVector], t0: f64, t1: f64) -> (usize, usize) {
    (v.partition_point(|s| s.t_s < t0), v.partition_point(|s| s.t_s < t1))
}

/// Incremental static-set detector: the same windows and decisions as [`detect_sets`], advanced
/// as samples arrive, so progress costs O(new samples) instead of O(all samples).
#[derive(Clone, Debug, Default)]
pub(crate) struct Scanner {
    ia: usize,
    im: usize,
    ig: usize,
    prev_w: Option<f64>,
    /// the open run: (start time, end time, first window statistics)
    run: Option<(f64, f64, WindowStats)>,
    /// Closed candidates, in time order.
    pub done: Vec<Candidate>,
}

impl Scanner {
    fn close(&mut self, accel: &[TimedVector], mag: &[TimedVector], cfg: &DetectionConfig) {
        if let Some((t0, t1, _)) = self.run.take() {
            self.done.push(finish(accel, mag, t0, t1, cfg));
        }
    }

    /// Process every complete window of the sorted streams (all of them when `flush`, which
    /// also closes the open run). The gyroscope stream may be empty.
    pub fn advance(
        &mut self,
        accel: &[TimedVector],
        mag: &[TimedVector],
        gyro: &[TimedVector],
        cfg: &DetectionConfig,
        flush: bool,
    ) {
        let Some(first) = accel.first() else {
            return;
        };
        let last_a = accel.last().map_or(f64::NEG_INFINITY, |s| s.t_s);
        // A window is decided once every stream has a sample past its end. The magnetometer is
        // waited for even when silent (its samples may be pushed after the accelerometer's);
        // a missing gyroscope only drops the rate check. A stalled stream leaves the work to
        // the flush of `Calibrator::progress` / `solve`, which stays correct.
        let reached = |s: &[TimedVector], t1: f64| s.last().is_some_and(|l| l.t_s >= t1);
        let min_window = 3usize;
        // two-pointer sweeps keep the whole pass O(N); windows without accelerometer samples are
        // skipped (a time jump cannot make the loop long) and close the open set
        while self.ia < accel.len() {
            let w = ((accel[self.ia].t_s - first.t_s) / cfg.window_s).floor();
            // round-off can land a sample of window p back in p: windows only move forward
            let w = match self.prev_w {
                Some(p) if w <= p => p + 1.0,
                _ => w,
            };
            let t0 = first.t_s + w * cfg.window_s;
            let t1 = t0 + cfg.window_s;
            if !flush && !(last_a >= t1 && reached(mag, t1) && (gyro.is_empty() || reached(gyro, t1))) {
                return;
            }
            if self.prev_w.is_some_and(|p| w != p + 1.0) {
                self.close(accel, mag, cfg);
            }
            self.prev_w = Some(w);
            let a0 = self.ia;
            while self.ia < accel.len() && accel[self.ia].t_s < t1 {
                self.ia += 1;
            }
            if self.ia == a0 {
                // round-off put the sample on the window edge: consume it so the loop advances
                self.ia += 1;
            }
            while self.im < mag.len() && mag[self.im].t_s < t0 {
                self.im += 1;
            }
            let m0 = self.im;
            while self.im < mag.len() && mag[self.im].t_s < t1 {
                self.im += 1;
            }
            while self.ig < gyro.len() && gyro[self.ig].t_s < t0 {
                self.ig += 1;
            }
            let g0 = self.ig;
            while self.ig < gyro.len() && gyro[self.ig].t_s < t1 {
                self.ig += 1;
            }
            let (wa, wm, wg) = (&accel[a0..self.ia], &mag[m0..self.im], &gyro[g0..self.ig]);
            let still = wa.len() >= min_window
                && wm.len() >= 2
                && axis_std_max(wa) <= cfg.accel_still_std_m_s2
                && axis_std_max(wm) <= cfg.mag_still_std_t
                && wg.iter().all(|s| s.v.norm() <= cfg.gyro_still_rad_s);
            if !still {
                self.close(accel, mag, cfg);
                continue;
            }
            let ws = WindowStats { mean_a: mean_of(wa), mean_m: mean_of(wm) };
            match &mut self.run {
                Some((_, end, first_w))
                    if (ws.mean_a - first_w.mean_a).amax() <= cfg.accel_drift_m_s2
                        && (ws.mean_m - first_w.mean_m).amax() <= cfg.mag_drift_t =>
                {
                    *end = t1;
                }
                _ => {
                    self.close(accel, mag, cfg);
                    self.run = Some((t0, t1, ws));
                }
            }
        }
        if flush {
            self.close(accel, mag, cfg);
        }
    }
}

/// Find the static sets of sorted streams. The gyroscope stream may be empty.
pub fn detect_sets(
    accel: &[TimedVector],
    mag: &[TimedVector],
    gyro: &[TimedVector],
    cfg: &DetectionConfig,
) -> Vec<Candidate> {
    let mut s = Scanner::default();
    s.advance(accel, mag, gyro, cfg, true);
    s.done
}

fn finish(accel: &[TimedVector], mag: &[TimedVector], t0: f64, t1: f64, cfg: &DetectionConfig) -> Candidate {
    let duration_s = t1 - t0;
    let outcome = if duration_s + 1e-9 < cfg.min_set_s {
        Err(SetRejection::TooShort { duration_s, min_s: cfg.min_set_s })
    } else {
        let (s, e) = (t0 + cfg.trim_s, t1 - cfg.trim_s);
        let (a0, a1) = range(accel, s, e);
        let (m0, m1) = range(mag, s, e);
        let (na, nm) = (a1 - a0, m1 - m0);
        if na < cfg.min_samples_per_set || nm < cfg.min_samples_per_set {
            Err(SetRejection::TooFewSamples { accel: na, mag: nm, min: cfg.min_samples_per_set })
        } else {
            SetStats::from_samples(&accel[a0..a1], &mag[m0..m1], s, e).ok_or(SetRejection::TooFewSamples {
                accel: na,
                mag: nm,
                min: cfg.min_samples_per_set,
            })
        }
    };
    Candidate { t_start_s: t0, t_end_s: t1, outcome }
}

#[cfg(test)]
mod tests {
    use super::*;
    use calib_synth::imu::{ImuScenario, generate_recording};

    fn tv(v: &[(f64, Vector3<f64>)]) -> Vec<TimedVector> {
        v.iter().map(|&(t_s, v)| TimedVector { t_s, v }).collect()
    }

    #[test]
    fn finds_every_hold_of_a_synthetic_recording() {
        let mut sc = ImuScenario::benign(8, 300);
        sc.mag_rate_hz = 75.0;
        let rec = generate_recording(&sc, 5);
        let (a, m, g) = (tv(&rec.accel), tv(&rec.mag), tv(&rec.gyro));
        for gyro in [&g[..], &[][..]] {
            let c = detect_sets(&a, &m, gyro, &DetectionConfig::default());
            let sets: Vec<&SetStats> = c.iter().filter_map(|c| c.outcome.as_ref().ok()).collect();
            assert_eq!(sets.len(), 8, "{c:?}");
            for (s, (h0, h1)) in sets.iter().zip(&rec.truth.holds_s) {
                // each set lies inside its hold
                assert!(s.t_start_s >= *h0 && s.t_end_s <= *h1);
                // 3 s hold, 0.5 s windows, 0.2 s trim: at least 1.5 s of data survives
                assert!(s.accel_n >= 150 && s.mag_n >= 110, "{} {}", s.accel_n, s.mag_n);
            }
        }
    }

    #[test]
    fn short_holds_are_rejected_with_reason() {
        let mut sc = ImuScenario::benign(3, 120);
        sc.hold_s = 0.8;
        let rec = generate_recording(&sc, 1);
        let c = detect_sets(&tv(&rec.accel), &tv(&rec.mag), &[], &DetectionConfig::default());
        assert!(c.iter().all(|c| c.outcome.is_err()));
        assert!(c.iter().any(|c| matches!(c.outcome, Err(SetRejection::TooShort { .. }))));
    }

    #[test]
    fn time_jumps_do_not_stall_and_split_sets() {
        let rec = generate_recording(&ImuScenario::benign(4, 300), 3);
        let mut a = tv(&rec.accel);
        let mut m = tv(&rec.mag);
        // a jump of 1e12 s in the middle of the second hold
        let (h0, h1) = rec.truth.holds_s[1];
        let cut = 0.5 * (h0 + h1);
        for s in a.iter_mut().chain(m.iter_mut()).filter(|s| s.t_s >= cut) {
            s.t_s += 1e12;
        }
        let c = detect_sets(&a, &m, &[], &DetectionConfig::default());
        let sets = c.iter().filter(|c| c.outcome.is_ok()).count();
        // holds 0, 2, 3 intact; hold 1 split into two halves of 1.5 s: each >= 1 s survives
        assert!((4..=5).contains(&sets), "{c:?}");
    }

    #[test]
    fn empty_streams_give_nothing() {
        assert!(detect_sets(&[], &[], &[], &DetectionConfig::default()).is_empty());
    }
}
