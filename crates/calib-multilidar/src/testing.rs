//! Synthetic-scene helpers shared by the tests, examples and benches (feature `testing`):
//! `calib_synth::multilidar` data to [`Observation`]s, and error metrics against the truth.

use crate::{GnssMeasurement, ImuMeasurement, Observation, PoseMeasurement, Sweep};
use calib_synth::multilidar::{Data, Scenario};
use nalgebra::{Isometry3, Matrix3, Matrix6, Vector6};

/// Which pose source the observations carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// Localiser poses (PoseStamped-like) plus the IMU yaw rate.
    PoseAndImu,
    /// GNSS position fixes (local ENU, NavSatFix-like, with the position noise of the
    /// scenario) plus the IMU yaw rate: no heading measurement.
    GnssAndImu,
}

/// Pose covariance of the scenario's localiser noise (x, y, z, roll, pitch, yaw).
pub fn pose_covariance(sc: &Scenario) -> Matrix6<f64> {
    let pn = sc.pose_noise;
    Matrix6::from_diagonal(&Vector6::new(
        pn.position_m.powi(2),
        pn.position_m.powi(2),
        pn.position_m.powi(2),
        pn.roll_pitch_rad.powi(2),
        pn.roll_pitch_rad.powi(2),
        pn.yaw_rad.powi(2),
    ))
}

/// Time-ordered observations: localiser poses, IMU yaw rate, sweeps.
pub fn observations(sc: &Scenario, data: &Data) -> Vec<Observation> {
    observations_with(sc, data, PoseSource::PoseAndImu)
}

/// Time-ordered observations with the chosen pose source.
pub fn observations_with(sc: &Scenario, data: &Data, source: PoseSource) -> Vec<Observation> {
    let pn = sc.pose_noise;
    let cov = pose_covariance(sc);
    let mut obs: Vec<Observation> = Vec::new();
    for p in &data.poses {
        match source {
            PoseSource::PoseAndImu => obs.push(Observation::Pose(PoseMeasurement {
                time_s: p.time_s,
                world_from_vehicle: p.world_from_vehicle,
                covariance: cov,
            })),
            PoseSource::GnssAndImu => obs.push(Observation::Gnss(GnssMeasurement::Local {
                time_s: p.time_s,
                position_m: p.world_from_vehicle.translation.vector,
                covariance: Matrix3::identity() * pn.position_m.powi(2),
            })),
        }
        obs.push(Observation::Imu(ImuMeasurement {
            time_s: p.time_s + 1e-4,
            yaw_rate_rad_s: p.yaw_rate_rad_s,
            yaw_rate_std_rad_s: pn.yaw_rate_rad_s,
            roll_pitch_rad: None,
            attitude_std_rad: 0.0,
        }));
    }
    for s in &data.sweeps {
        obs.push(Observation::Sweep(Sweep {
            sensor: s.sensor,
            time_s: s.time_s,
            points: s.points.clone(),
            point_time_s: None,
        }));
    }
    obs.sort_by(|a, b| a.time_s().total_cmp(&b.time_s()));
    obs
}

/// Rotation (deg) and translation (cm) error of `est` against `truth`.
pub fn err(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let d = est.inverse() * truth;
    (d.rotation.angle().to_degrees(), 100.0 * (est.translation.vector - truth.translation.vector).norm())
}

/// Rotation error (deg) of `est` against `truth`, translation ignored.
pub fn rot_err_deg(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> f64 {
    est.rotation.angle_to(&truth.rotation).to_degrees()
}

/// Rotation error as xyz rotation-vector components (deg) of `truth * est^-1` (vehicle frame).
pub fn rot_err_vec_deg(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> [f64; 3] {
    let w = (truth.rotation * est.rotation.inverse()).scaled_axis();
    [w.x.to_degrees(), w.y.to_degrees(), w.z.to_degrees()]
}

/// Sensor-to-sensor error of sensor `s` relative to sensor `r`: (deg, cm).
pub fn s2s_err_ref(est: &[Isometry3<f64>], truth: &[Isometry3<f64>], r: usize, s: usize) -> (f64, f64) {
    err(&(est[r].inverse() * est[s]), &(truth[r].inverse() * truth[s]))
}

/// Sensor-to-sensor error of sensor `s` relative to sensor 0: (deg, cm).
pub fn s2s_err(est: &[Isometry3<f64>], truth: &[Isometry3<f64>], s: usize) -> (f64, f64) {
    s2s_err_ref(est, truth, 0, s)
}
