//! `imu_calibrator`: simultaneous magnetometer + accelerometer calibration (gains, biases,
//! soft/hard iron, magnetometer-to-accelerometer alignment, dip, noise covariances, each with
//! a standard deviation) from static or hand-held poses, on node-kit. The estimator is
//! [`calib_imu`]; this crate only converts messages, gates readiness and formats outputs.
//!
//! Inputs: `imu/data_raw` (sensor_msgs/Imu: specific force, and the angular rate when its
//! covariance is not marked "not provided", used only to detect stillness) and `imu/mag`
//! (sensor_msgs/MagneticField, tesla). Both are paired by header stamp.
//!
//! Outputs: `~/result` (arbicalib_msgs/ImuCalibration, latched), `~/progress` with the
//! fraction of a geodesic grid covered by gravity and field directions and a ready gate with
//! specific reasons, and once a result exists the corrected streams `imu/data_corrected`
//! (specific force, m/s^2) and `imu/mag_corrected` (field in the accelerometer frame, tesla),
//! live for every new message and in bag mode for the whole bag after the final solve.
//! Files beside result.yaml / result.json: `imu_filter_madgwick.yaml` (hard iron only) and
//! `imu_report.png`.
#![deny(missing_docs)]

mod font;
mod report;

use std::collections::BTreeMap;

use anyhow::{Context as _, bail};
use calib_imu::{
    Calibrator as Estimator, Config, DetectionConfig, Estimate, NoiseModel, Observation, Report, SampleRejection,
    TrustedAccel,
};
use calib_msgs::arbicalib_msgs::{CalibrationProgress, ImuCalibration};
use calib_msgs::geometry_msgs::Quaternion;
use calib_msgs::sensor_msgs::{Imu, MagneticField};
use calib_msgs::std_msgs::Header;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use node_kit::{
    Calibrator, Input, InputKind, InputSpec, NodeSpec, Outgoing, ParamSpec, Params, Rejection, RunMode, SolveContext,
    Solved,
};

/// Input topics.
pub const IMU_TOPIC: &str = "imu/data_raw";
/// Magnetometer input topic.
pub const MAG_TOPIC: &str = "imu/mag";
/// Corrected accelerometer stream.
pub const IMU_CORRECTED_TOPIC: &str = "imu/data_corrected";
/// Corrected magnetometer stream.
pub const MAG_CORRECTED_TOPIC: &str = "imu/mag_corrected";
/// Name of the imu_filter_madgwick parameter file.
pub const MADGWICK_FILE: &str = "imu_filter_madgwick.yaml";
/// Name of the PNG report.
pub const REPORT_FILE: &str = "imu_report.png";

/// Node name and parameters.
pub fn spec() -> NodeSpec {
    let d = DetectionConfig::default();
    let c = Config::default();
    let g0 = calib_imu::STANDARD_GRAVITY_M_S2;
    NodeSpec {
        name: "imu_calibrator",
        description: "magnetometer + accelerometer gains, biases, alignment and noise from static poses",
        params: vec![
            ParamSpec::string("detection_preset", "still")
                .choices(&["still", "hand_held", "custom"])
                .describe("static-set thresholds: still (resting on a surface), hand_held (tremor), custom (the detection_* values)"),
            ParamSpec::double("detection_window_s", d.window_s).unit("s").range(0.05, 10.0).describe("custom: detection window"),
            ParamSpec::double("detection_accel_still_std_m_s2", d.accel_still_std_m_s2)
                .unit("m/s^2")
                .range(1e-6, 10.0)
                .describe("custom: a window is still if every accelerometer axis std is below this"),
            ParamSpec::double("detection_mag_still_std_t", d.mag_still_std_t)
                .unit("T")
                .range(1e-12, 1e-3)
                .describe("custom: same for the magnetometer"),
            ParamSpec::double("detection_gyro_still_rad_s", d.gyro_still_rad_s)
                .unit("rad/s")
                .range(1e-6, 10.0)
                .describe("custom: a window is still if every angular rate is below this (ignored without gyro)"),
            ParamSpec::double("detection_accel_drift_m_s2", d.accel_drift_m_s2)
                .unit("m/s^2")
                .range(1e-6, 100.0)
                .describe("custom: a still window joins the current set only within this of its first window"),
            ParamSpec::double("detection_mag_drift_t", d.mag_drift_t)
                .unit("T")
                .range(1e-12, 1e-3)
                .describe("custom: same for the magnetometer"),
            ParamSpec::double("detection_min_set_s", d.min_set_s).unit("s").range(0.0, 600.0).describe("custom: shortest set"),
            ParamSpec::double("detection_trim_s", d.trim_s).unit("s").range(0.0, 60.0).describe("custom: dropped at both ends of a set"),
            ParamSpec::int("detection_min_samples_per_set", d.min_samples_per_set as i64)
                .unit("samples")
                .range(2.0, 1e7)
                .describe("custom: fewest samples of each sensor in a set"),
            ParamSpec::double("gravity_m_s2", c.gravity_m_s2).unit("m/s^2").range(9.7, 9.9).describe("local gravity for the corrected specific force"),
            ParamSpec::double("field_norm_t", 0.0)
                .unit("T")
                .range(0.0, 1e-3)
                .describe("local field intensity (e.g. from WMM) to scale the corrected field; 0: the geometric mean gain"),
            ParamSpec::double("accel_saturation_m_s2", c.accel_saturation_m_s2).unit("m/s^2").range(1.0, 1e4).describe("readings with an axis at or beyond this are rejected"),
            ParamSpec::double("mag_saturation_t", c.mag_saturation_t).unit("T").range(1e-7, 1.0).describe("readings with an axis at or beyond this are rejected"),
            ParamSpec::double("gyro_saturation_rad_s", c.gyro_saturation_rad_s).unit("rad/s").range(0.1, 1e3).describe("readings with an axis at or beyond this are rejected"),
            ParamSpec::int("min_sets", c.min_sets as i64).unit("sets").range(9.0, 1e5).describe("fewest static sets solved (the ellipsoid initialisation needs 9)"),
            ParamSpec::int("ready_min_sets", c.ready_min_sets as i64).unit("sets").range(9.0, 1e5).describe("sets before the ready gate opens (spec: 12 generic, better 24-48)"),
            ParamSpec::double("min_gravity_spread_deg", c.min_gravity_spread_deg)
                .unit("deg")
                .range(0.0, 180.0)
                .describe("refuse when all gravity directions lie within this of one direction"),
            ParamSpec::double("min_gravity_planarity", c.min_gravity_planarity)
                .unit("1")
                .range(0.0, 1.0 / 3.0)
                .describe("refuse when gravity directions are this close to one plane (1/3 uniform sphere, 0 plane)"),
            ParamSpec::double("min_field_spread_deg", c.min_field_spread_deg)
                .unit("deg")
                .range(0.0, 180.0)
                .describe("refuse when all field directions lie within this of one direction"),
            ParamSpec::int("coverage_level", c.coverage_level as i64).unit("1").range(0.0, 3.0).describe("geodesic grid subdivision (0: 20 cells, 1: 80)"),
            ParamSpec::int("ready_min_gravity_cells", c.ready_min_gravity_cells as i64).unit("cells").range(0.0, 1280.0).describe("gravity grid cells needed before ready"),
            ParamSpec::bool("estimate_dip", true).describe("estimate the dip; false: use fixed_inclination_deg"),
            ParamSpec::double("fixed_inclination_deg", 60.0)
                .unit("deg")
                .range(-89.9, 89.9)
                .describe("known inclination (positive when the field points below the horizon, as WMM) when estimate_dip is false"),
            ParamSpec::bool("trust_accel", false).describe("hold the accelerometer calibration fixed at trusted_accel_gain / _bias"),
            ParamSpec::doubles("trusted_accel_gain", &[g0, 0.0, 0.0, 0.0, g0, 0.0, 0.0, 0.0, g0])
                .unit("m/s^2")
                .length(9)
                .describe("row-major raw = gain * unit_gravity + bias (estimator convention), upper-triangular"),
            ParamSpec::doubles("trusted_accel_bias", &[0.0, 0.0, 0.0]).unit("m/s^2").length(3).describe("trusted accelerometer bias"),
            ParamSpec::string("noise_model", "full").choices(&["full", "diagonal", "isotropic"]).describe("structure of the noise covariances"),
            ParamSpec::int("max_sweeps", c.max_sweeps as i64).unit("sweeps").range(1.0, 1e5).describe("block-coordinate sweeps at most"),
            ParamSpec::double("sweep_rel_tol", c.sweep_rel_tol).unit("1").range(0.0, 1.0).describe("stop sweeping below this relative log-likelihood change"),
            ParamSpec::bool("joint_lm", c.joint_lm).describe("finish with a joint Levenberg-Marquardt on all parameters"),
            ParamSpec::double("outlier_probability", c.outlier_probability)
                .unit("1")
                .range(1e-12, 0.5)
                .describe("a set whose chi2 exceeds the 1 - p quantile of chi2(3) is removed as an outlier"),
            ParamSpec::int("max_outliers", c.max_outliers as i64).unit("sets").range(0.0, 1e4).describe("at most this many outlier sets removed"),
            ParamSpec::double("max_stream_gap_s", c.max_stream_gap_s)
                .unit("s")
                .range(1e-3, 3600.0)
                .describe("a pause longer than this in the Imu or MagneticField stream is counted; a stream ending this much before the other is reported as stopped"),
            ParamSpec::bool("mag_free_samples", c.mag_free_samples)
                .describe("also fit the magnetometer ellipsoid to every sample between the static sets (alignment and dip still from the sets)"),
            ParamSpec::int("max_free_mag_samples", c.max_free_mag_samples as i64)
                .unit("samples")
                .range(1.0, 1e7)
                .describe("at most this many free magnetometer samples in the fit (evenly subsampled beyond)"),
            ParamSpec::bool("publish_corrected", true).describe("publish imu/data_corrected and imu/mag_corrected once calibrated"),
            ParamSpec::bool("write_report_png", true).describe("write imu_report.png with every result"),
        ],
    }
}

fn estimator_config(p: &Params) -> anyhow::Result<Config> {
    let detection = match p.str("detection_preset") {
        "still" => DetectionConfig::default(),
        "hand_held" => DetectionConfig::hand_held(),
        _ => DetectionConfig {
            window_s: p.f64("detection_window_s"),
            accel_still_std_m_s2: p.f64("detection_accel_still_std_m_s2"),
            mag_still_std_t: p.f64("detection_mag_still_std_t"),
            gyro_still_rad_s: p.f64("detection_gyro_still_rad_s"),
            accel_drift_m_s2: p.f64("detection_accel_drift_m_s2"),
            mag_drift_t: p.f64("detection_mag_drift_t"),
            min_set_s: p.f64("detection_min_set_s"),
            trim_s: p.f64("detection_trim_s"),
            min_samples_per_set: p.i64("detection_min_samples_per_set") as usize,
        },
    };
    let trusted_accel = if p.bool("trust_accel") {
        let g = p.f64s("trusted_accel_gain");
        let b = p.f64s("trusted_accel_bias");
        anyhow::ensure!(g.len() == 9 && b.len() == 3, "trusted_accel_gain needs 9 values and trusted_accel_bias 3");
        Some(TrustedAccel { gain: Matrix3::from_row_slice(&g), bias: Vector3::new(b[0], b[1], b[2]) })
    } else {
        None
    };
    let cfg = Config {
        detection,
        gravity_m_s2: p.f64("gravity_m_s2"),
        accel_saturation_m_s2: p.f64("accel_saturation_m_s2"),
        mag_saturation_t: p.f64("mag_saturation_t"),
        gyro_saturation_rad_s: p.f64("gyro_saturation_rad_s"),
        min_sets: p.i64("min_sets") as usize,
        ready_min_sets: p.i64("ready_min_sets") as usize,
        min_gravity_spread_deg: p.f64("min_gravity_spread_deg"),
        min_gravity_planarity: p.f64("min_gravity_planarity"),
        min_field_spread_deg: p.f64("min_field_spread_deg"),
        coverage_level: p.i64("coverage_level") as u32,
        ready_min_gravity_cells: p.i64("ready_min_gravity_cells") as usize,
        // the estimator's dip is the elevation above the horizon: minus the inclination
        fixed_dip_rad: (!p.bool("estimate_dip")).then(|| -p.f64("fixed_inclination_deg").to_radians()),
        trusted_accel,
        noise_model: match p.str("noise_model") {
            "diagonal" => NoiseModel::Diagonal,
            "isotropic" => NoiseModel::Isotropic,
            _ => NoiseModel::Full,
        },
        max_sweeps: p.i64("max_sweeps") as usize,
        sweep_rel_tol: p.f64("sweep_rel_tol"),
        joint_lm: p.bool("joint_lm"),
        refine: true,
        outlier_probability: p.f64("outlier_probability"),
        max_outliers: p.i64("max_outliers") as usize,
        mag_free_samples: p.bool("mag_free_samples"),
        max_stream_gap_s: p.f64("max_stream_gap_s"),
        max_free_mag_samples: p.i64("max_free_mag_samples") as usize,
    };
    cfg.validate().context("imu_calibrator parameters")?;
    Ok(cfg)
}

/// One stored Imu message (what the corrected stream needs; frame and covariances come from
/// the first message).
#[derive(Debug, Clone, Copy)]
struct ImuRecord {
    stamp_ns: i64,
    orientation: Quaternion,
    gyro: Vector3<f64>,
    accel: Vector3<f64>,
}

/// The calibration applied to live and recorded readings (physical units).
#[derive(Debug, Clone)]
struct Correction {
    estimate: Estimate,
    /// corrected field = field_norm * K_m^-1 (raw - b_m) (T)
    field_norm_t: f64,
    accel_cov: [f64; 9],
    mag_cov: [f64; 9],
}

impl Correction {
    fn new(estimate: Estimate, field_norm_param: f64) -> Option<Self> {
        let ka_inv = estimate.accel_gain.try_inverse()?;
        let km_inv = estimate.mag_gain.try_inverse()?;
        let field_norm_t =
            if field_norm_param > 0.0 { field_norm_param } else { estimate.mag_gain.determinant().abs().cbrt() };
        let g = estimate.gravity_m_s2;
        let ca = ka_inv * estimate.accel_noise_cov * ka_inv.transpose() * (g * g);
        let cm = km_inv * estimate.mag_noise_cov * km_inv.transpose() * (field_norm_t * field_norm_t);
        Some(Correction { estimate, field_norm_t, accel_cov: row_major(&ca), mag_cov: row_major(&cm) })
    }
    fn accel(&self, raw: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.estimate.correct_accel(raw)
    }
    fn mag(&self, raw: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.estimate.correct_mag(raw).map(|v| v * self.field_norm_t)
    }
}

fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(2, 0)], m[(2, 1)], m[(2, 2)]]
}

fn rejection_key(r: SampleRejection) -> &'static str {
    match r {
        SampleRejection::NonFinite => "non_finite",
        SampleRejection::Zero => "zero_vector",
        SampleRejection::Saturated => "saturated",
        SampleRejection::OutOfOrder => "time_backwards",
        SampleRejection::Duplicate => "duplicate_stamp",
    }
}

/// The calibrator node state.
#[derive(Debug)]
pub struct ImuNode {
    est: Estimator,
    field_norm_param: f64,
    publish_corrected: bool,
    /// publish corrected streams per incoming message (not in bag mode)
    publish_live: bool,
    write_png: bool,
    /// header stamp (ns) that maps to estimator time 0
    epoch_ns: Option<i64>,
    imu_template: Option<Imu>,
    mag_frame: String,
    mag_cov_template: [f64; 9],
    imu_log: Vec<ImuRecord>,
    mag_log: Vec<(i64, Vector3<f64>)>,
    imu_ok: u64,
    mag_ok: u64,
    rejected: BTreeMap<String, u32>,
    correction: Option<Correction>,
}

impl ImuNode {
    /// Build from checked parameters.
    pub fn from_params(p: &Params) -> anyhow::Result<Self> {
        let cfg = estimator_config(p)?;
        let est = Estimator::new(cfg).context("imu_calibrator parameters")?;
        Ok(ImuNode {
            est,
            field_norm_param: p.f64("field_norm_t"),
            // live until node-kit says otherwise (set_mode, before the first input)
            publish_live: p.bool("publish_corrected"),
            publish_corrected: p.bool("publish_corrected"),
            write_png: p.bool("write_report_png"),
            epoch_ns: None,
            imu_template: None,
            mag_frame: String::new(),
            mag_cov_template: [0.0; 9],
            imu_log: Vec::new(),
            mag_log: Vec::new(),
            imu_ok: 0,
            mag_ok: 0,
            rejected: BTreeMap::new(),
            correction: None,
        })
    }

    fn reject(&mut self, r: Rejection) -> Rejection {
        *self.rejected.entry(r.reason.clone()).or_default() += 1;
        r
    }

    fn t_s(&mut self, ns: i64) -> f64 {
        let e = *self.epoch_ns.get_or_insert(ns);
        (ns - e) as f64 * 1e-9
    }

    fn corrected_imu(&self, c: &Correction, r: &ImuRecord) -> Option<Imu> {
        let mut m = self.imu_template.clone()?;
        m.header.stamp = calib_msgs::builtin_interfaces::Time::from_nanos(r.stamp_ns);
        m.orientation = r.orientation;
        m.angular_velocity = calib_convert::imu::to_ros(&r.gyro);
        m.linear_acceleration = calib_convert::imu::to_ros(&c.accel(&r.accel)?);
        m.linear_acceleration_covariance = c.accel_cov;
        Some(m)
    }

    fn corrected_mag(&self, c: &Correction, stamp_ns: i64, raw: &Vector3<f64>) -> Option<MagneticField> {
        // expressed in the accelerometer (IMU) frame
        let frame = self.imu_template.as_ref().map_or_else(|| self.mag_frame.clone(), |m| m.header.frame_id.clone());
        Some(MagneticField {
            header: Header { stamp: calib_msgs::builtin_interfaces::Time::from_nanos(stamp_ns), frame_id: frame },
            magnetic_field: calib_convert::imu::to_ros(&c.mag(raw)?),
            magnetic_field_covariance: c.mag_cov,
        })
    }

    fn no_mag_message(&self) -> String {
        format!(
            "no magnetometer data: 0 sensor_msgs/MagneticField messages accepted on {MAG_TOPIC} ({} Imu messages); \
             this calibrator needs a magnetometer stream (remap {MAG_TOPIC} to it)",
            self.imu_ok
        )
    }

    fn push_imu(&mut self, m: &Imu, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        let s = calib_convert::imu::imu_sample(m).map_err(|e| self.reject(e.into()))?;
        let ns = m.header.stamp.as_nanos();
        let t = self.t_s(ns);
        if let Err(r) = self.est.push(Observation::accel(t, s.accel)) {
            return Err(self.reject(Rejection::new(rejection_key(r.reason), format!("accelerometer: {}", r.reason))));
        }
        // REP-145: covariance[0] = -1 marks the angular rate as not provided
        if m.angular_velocity_covariance[0] != -1.0 {
            // a rejected gyro sample only loses the stillness check of that instant
            let _ = self.est.push(Observation::gyro(t, s.gyro));
        }
        if self.imu_template.is_none() {
            self.imu_template = Some(m.clone());
        }
        let rec = ImuRecord { stamp_ns: ns, orientation: m.orientation, gyro: s.gyro, accel: s.accel };
        self.imu_log.push(rec);
        self.imu_ok += 1;
        if self.publish_live
            && let Some(c) = &self.correction
            && let Some(msg) = self.corrected_imu(c, &rec)
        {
            out.push(Outgoing::stream(IMU_CORRECTED_TOPIC, &msg).map_err(|e| Rejection::new("encode", e.to_string()))?);
        }
        Ok(())
    }

    fn push_mag(&mut self, m: &MagneticField, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        let v = calib_convert::imu::magnetic_field(m).map_err(|e| self.reject(e.into()))?;
        let ns = m.header.stamp.as_nanos();
        let t = self.t_s(ns);
        if let Err(r) = self.est.push(Observation::mag(t, v)) {
            return Err(self.reject(Rejection::new(rejection_key(r.reason), format!("magnetometer: {}", r.reason))));
        }
        if self.mag_ok == 0 {
            self.mag_frame = m.header.frame_id.clone();
            self.mag_cov_template = m.magnetic_field_covariance;
        }
        self.mag_log.push((ns, v));
        self.mag_ok += 1;
        if self.publish_live
            && let Some(c) = &self.correction
            && let Some(msg) = self.corrected_mag(c, ns, &v)
        {
            out.push(Outgoing::stream(MAG_CORRECTED_TOPIC, &msg).map_err(|e| Rejection::new("encode", e.to_string()))?);
        }
        Ok(())
    }

    // k indexes the axis name and several vectors/matrices at once
    #[allow(clippy::needless_range_loop)]
    fn result_message(&self, rep: &Report, c: &Correction, ctx: &SolveContext) -> ImuCalibration {
        let e = &c.estimate;
        let g = e.gravity_m_s2;
        let ka_inv = e.accel_gain.try_inverse().unwrap_or_else(Matrix3::zeros);
        // K_m = U Q (U upper-triangular, Q = mag_from_accel): calibrated = Q^T U^-1 (raw - b)
        let (mut u, mut q) = e.mag_gain_rq().unwrap_or((e.mag_gain, Matrix3::identity()));
        if q.determinant() < 0.0 {
            // left-handed magnetometer axes: keep the rotation proper, the sign goes into the gain
            u = -u;
            q = -q;
        }
        let u_inv = u.try_inverse().unwrap_or_else(Matrix3::zeros);
        let accel_from_mag = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(q.transpose()));
        let std = rep.std.as_ref();
        let mut names = Vec::new();
        let mut values = Vec::new();
        let mut stds = Vec::new();
        let mut add = |n: String, v: f64, s: f64| {
            names.push(n);
            values.push(v);
            stds.push(s);
        };
        let ax = ["x", "y", "z"];
        for r in 0..3 {
            for col in r..3 {
                add(format!("K_a_{r}{col}_m_s2"), e.accel_gain[(r, col)], std.map_or(0.0, |s| s.accel_gain[(r, col)]));
            }
        }
        for k in 0..3 {
            add(format!("b_a_{}_m_s2", ax[k]), e.accel_bias[k], std.map_or(0.0, |s| s.accel_bias[k]));
        }
        for r in 0..3 {
            for col in 0..3 {
                add(format!("K_m_{r}{col}_t"), e.mag_gain[(r, col)], std.map_or(0.0, |s| s.mag_gain[(r, col)]));
            }
        }
        for k in 0..3 {
            add(format!("b_m_{}_t", ax[k]), e.mag_bias[k], std.map_or(0.0, |s| s.mag_bias[k]));
        }
        add("inclination_rad".into(), -e.dip_rad, std.map_or(0.0, |s| s.dip_rad));
        for k in 0..3 {
            add(
                format!("accel_noise_std_{}_m_s2", ax[k]),
                e.accel_noise_cov[(k, k)].sqrt(),
                std.map_or(0.0, |s| s.accel_noise_cov[(k, k)] / (2.0 * e.accel_noise_cov[(k, k)].sqrt().max(1e-300))),
            );
        }
        for k in 0..3 {
            add(
                format!("mag_noise_std_{}_t", ax[k]),
                e.mag_noise_cov[(k, k)].sqrt(),
                std.map_or(0.0, |s| s.mag_noise_cov[(k, k)] / (2.0 * e.mag_noise_cov[(k, k)].sqrt().max(1e-300))),
            );
        }
        let rms = |v: &mut dyn Iterator<Item = f64>| {
            let all: Vec<f64> = v.collect();
            if all.is_empty() { 0.0 } else { (all.iter().map(|x| x * x).sum::<f64>() / all.len() as f64).sqrt() }
        };
        let accel_rms = rms(&mut rep.set_residuals.iter().map(|r| r.accel_residual_m_s2.norm()));
        let mag_rms = rms(&mut rep.set_residuals.iter().map(|r| r.mag_residual_t.norm()));
        let dip_rms = rms(&mut dip_residuals(rep, e).into_iter());
        let mut notes = vec![
            format!(
                "model: calibrated accel = accel_gain (raw - accel_bias) = g0 K_a^-1 (raw - b_a) with g0 = {g} m/s^2; \
                 calibrated field = accel_from_mag mag_gain (raw - mag_bias), scaled to field_norm"
            ),
            "estimator parameters K_a, K_m (raw = K unit + b) with standard deviations are in parameter_names/values/std"
                .into(),
            format!(
                "{} static sets found, {} used, {} rejected; whitened residual RMS {:.3} (expected {:.3})",
                rep.sets_found, rep.sets_used, rep.sets_rejected, rep.whitened_rms, rep.expected_whitened_rms
            ),
        ];
        if self.field_norm_param <= 0.0 {
            notes.push(
                "field_norm is the geometric mean of the magnetometer gain (no field_norm_t given): the corrected field \
                 has that magnitude, not necessarily the local intensity"
                    .into(),
            );
        }
        notes.extend(rep.warnings.iter().map(|w| w.to_string()));
        let s = rep.samples;
        if s.rejected() > 0 {
            notes.push(format!(
                "samples rejected by the estimator: {} non-finite, {} zero, {} saturated, {} out of order, {} duplicated",
                s.non_finite, s.zero, s.saturated, s.out_of_order, s.duplicate
            ));
        }
        ImuCalibration {
            header: Header {
                stamp: ctx.stamp,
                frame_id: self.imu_template.as_ref().map(|m| m.header.frame_id.clone()).unwrap_or_default(),
            },
            accel_gain: row_major(&(ka_inv * g)),
            accel_bias: [e.accel_bias.x, e.accel_bias.y, e.accel_bias.z],
            mag_gain: row_major(&(u_inv * c.field_norm_t)),
            mag_bias: [e.mag_bias.x, e.mag_bias.y, e.mag_bias.z],
            accel_from_mag: Quaternion {
                x: accel_from_mag.i,
                y: accel_from_mag.j,
                z: accel_from_mag.k,
                w: accel_from_mag.w,
            },
            magnetic_dip: -e.dip_rad,
            magnetic_dip_std: std.map_or(0.0, |s| s.dip_rad),
            field_norm: c.field_norm_t,
            gravity_norm: g,
            accel_noise_covariance: c.accel_cov,
            mag_noise_covariance: c.mag_cov,
            parameter_names: names,
            parameter_values: values,
            parameter_std: stds,
            accel_residual_rms: accel_rms,
            mag_residual_rms: mag_rms,
            dip_residual_rms: dip_rms,
            sets_used: rep.sets_used as u32,
            sets_rejected: rep.sets_rejected as u32,
            termination: format!(
                "{:?} after {} sweeps; joint LM: {}",
                rep.termination,
                rep.sweeps,
                rep.lm_termination.map_or("not run".to_string(), |t| format!("{t:?}"))
            ),
            notes,
            provenance: ctx.provenance.clone(),
        }
    }

    fn madgwick_yaml(&self, e: &Estimate) -> String {
        format!(
            "# imu_filter_madgwick parameters written by arbicalib imu_calibrator.\n\
             # Hard iron (mag_bias_*, tesla) ONLY: imu_filter_madgwick subtracts a bias and has no soft-iron,\n\
             # scale or axis-alignment terms. Soft iron, gains, the magnetometer-to-accelerometer alignment\n\
             # and the accelerometer calibration are only in the full result (result.yaml / result.json,\n\
             # or the corrected streams {IMU_CORRECTED_TOPIC} and {MAG_CORRECTED_TOPIC}).\n\
             imu_filter:\n  ros__parameters:\n    mag_bias_x: {:e}\n    mag_bias_y: {:e}\n    mag_bias_z: {:e}\n",
            e.mag_bias.x, e.mag_bias.y, e.mag_bias.z
        )
    }
}

/// Per used set: angle between corrected gravity and field minus its estimated value (rad).
fn dip_residuals(rep: &Report, e: &Estimate) -> Vec<f64> {
    let m = Vector3::new(e.dip_rad.cos(), 0.0, e.dip_rad.sin());
    rep.set_residuals
        .iter()
        .zip(&e.body_from_earth)
        .filter_map(|(r, q)| {
            // set mean = model + residual
            let ya = e.accel_gain * (q * Vector3::z()) + e.accel_bias + r.accel_residual_m_s2;
            let ym = e.mag_gain * (q * m) + e.mag_bias + r.mag_residual_t;
            let va = e.correct_accel(&ya)?.normalize();
            let vm = e.correct_mag(&ym)?.normalize();
            Some(va.dot(&vm).clamp(-1.0, 1.0).asin() - e.dip_rad)
        })
        .collect()
}

impl Calibrator for ImuNode {
    type Result = ImuCalibration;

    fn inputs(&self) -> Vec<InputSpec> {
        vec![InputSpec::sensor(IMU_TOPIC, InputKind::Imu), InputSpec::sensor(MAG_TOPIC, InputKind::MagneticField)]
    }

    fn set_mode(&mut self, mode: RunMode) {
        // In bag mode the corrected streams are regenerated for the whole bag with the final
        // calibration (finish_bag); publishing them per message as well would record
        // duplicates made with intermediate calibrations.
        self.publish_live = self.publish_corrected && mode == RunMode::Live;
    }

    fn push(&mut self, _topic: &str, input: &Input, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        match input {
            Input::Imu(m) => self.push_imu(m, out),
            Input::MagneticField(m) => self.push_mag(m, out),
            _ => Err(self.reject(Rejection::new("unexpected_type", "not an input of this node"))),
        }
    }

    fn progress(&self) -> CalibrationProgress {
        let base = CalibrationProgress {
            coverage_names: vec!["gravity_directions".into(), "field_directions".into()],
            coverage_fractions: vec![0.0, 0.0],
            sample_unit: "messages".into(),
            samples_accepted: (self.imu_ok + self.mag_ok).min(u32::MAX as u64) as u32,
            samples_rejected: self.rejected.values().sum(),
            rejection_reasons: self.rejected.keys().cloned().collect(),
            rejection_counts: self.rejected.values().copied().collect(),
            ready: false,
            ..Default::default()
        };
        if self.imu_ok == 0 || self.mag_ok == 0 {
            // without both sensors no set can form: skip the detector (it would wait for them)
            let status = if self.imu_ok == 0 {
                format!("waiting for sensor_msgs/Imu on {IMU_TOPIC} ({} magnetometer messages so far)", self.mag_ok)
            } else {
                self.no_mag_message()
            };
            return CalibrationProgress { status, ..base };
        }
        let p = self.est.progress();
        let status = {
            let head = format!(
                "{} static sets, gravity directions cover {}/{} cells, field {:.0} %",
                p.sets,
                p.gravity_cells,
                p.total_cells,
                p.field_coverage * 100.0
            );
            let mut text = if p.ready {
                format!("{head}: ready")
            } else {
                let why: Vec<String> = p.reasons.iter().map(|r| r.to_string()).collect();
                format!("{head}; {}", why.join("; "))
            };
            for w in &p.stream_warnings {
                text += &format!("; {w}");
            }
            text
        };
        CalibrationProgress {
            coverage_fractions: vec![p.gravity_coverage, p.field_coverage],
            ready: p.ready,
            status,
            ..base
        }
    }

    fn solve(&mut self, ctx: &SolveContext) -> anyhow::Result<Solved<ImuCalibration>> {
        if self.mag_ok == 0 {
            bail!("{}", self.no_mag_message());
        }
        let rep = self.est.solve().context("imu solve")?;
        let Some(estimate) = rep.estimate.clone() else {
            let why: Vec<String> = rep.refusals.iter().map(|r| r.to_string()).collect();
            bail!("refused ({} sets found, {} usable): {}", rep.sets_found, rep.sets_used, why.join("; "));
        };
        let c = Correction::new(estimate, self.field_norm_param)
            .ok_or_else(|| anyhow::anyhow!("estimated gains are singular"))?;
        let result = self.result_message(&rep, &c, ctx);
        let e = &c.estimate;
        let summary = format!(
            "{} sets used ({} rejected): accel scale [{:.4} {:.4} {:.4}] bias [{:.3} {:.3} {:.3}] m/s^2; \
             hard iron [{:.2} {:.2} {:.2}] uT; field {:.2} uT; inclination {:.2} +- {:.3} deg; whitened rms {:.2} (expected {:.2})",
            rep.sets_used,
            rep.sets_rejected,
            e.accel_gain[(0, 0)] / e.gravity_m_s2,
            e.accel_gain[(1, 1)] / e.gravity_m_s2,
            e.accel_gain[(2, 2)] / e.gravity_m_s2,
            e.accel_bias.x,
            e.accel_bias.y,
            e.accel_bias.z,
            e.mag_bias.x * 1e6,
            e.mag_bias.y * 1e6,
            e.mag_bias.z * 1e6,
            c.field_norm_t * 1e6,
            -e.dip_rad.to_degrees(),
            rep.std.as_ref().map_or(f64::NAN, |s| s.dip_rad.to_degrees()),
            rep.whitened_rms,
            rep.expected_whitened_rms,
        );
        let summary = format!(
            "{summary}; {} magnetometer samples between the sets (residual rms {:.3} uT, variance factor {:.2})",
            rep.free_mag_samples,
            rep.free_mag_residual_rms_t * 1e6,
            rep.free_mag_variance_factor
        );
        let mut solved = Solved::new(result, summary);
        solved.warnings = rep.warnings.iter().map(|w| w.to_string()).collect();
        if rep.whitened_rms > 3.0 * rep.expected_whitened_rms.max(0.1) {
            solved.warnings.push(format!(
                "whitened residual RMS {:.2} is far above its expectation {:.2}: sets are not static enough or the \
                 field changed between poses (use detection_preset hand_held for hand-held data)",
                rep.whitened_rms, rep.expected_whitened_rms
            ));
        }
        solved.files.push((MADGWICK_FILE.into(), self.madgwick_yaml(e).into_bytes()));
        if self.write_png {
            let cov = self.est.progress();
            let data = report::ReportData {
                estimate: e,
                report: &rep,
                accel: self.imu_log.iter().map(|r| r.accel).collect(),
                mag: self.mag_log.iter().map(|m| m.1).collect(),
                gravity_cells: cov.gravity_cells,
                field_cells: (cov.field_coverage * cov.total_cells as f64).round() as usize,
                total_cells: cov.total_cells,
            };
            match report::render_png(&data) {
                Ok(png) => solved.files.push((REPORT_FILE.into(), png)),
                Err(err) => solved.warnings.push(format!("PNG report not written: {err:#}")),
            }
        }
        self.correction = Some(c);
        Ok(solved)
    }

    fn finish_bag(&mut self, out: &mut Vec<Outgoing>) {
        let Some(c) = &self.correction else { return };
        if !self.publish_corrected {
            return;
        }
        // merged by stamp so output.mcap stays in time order
        let (mut i, mut j) = (0, 0);
        while i < self.imu_log.len() || j < self.mag_log.len() {
            let take_imu =
                j >= self.mag_log.len() || (i < self.imu_log.len() && self.imu_log[i].stamp_ns <= self.mag_log[j].0);
            let o = if take_imu {
                let r = self.imu_log[i];
                i += 1;
                self.corrected_imu(c, &r)
                    .and_then(|m| Outgoing::stream(IMU_CORRECTED_TOPIC, &m).ok())
                    .map(|o| (o, r.stamp_ns))
            } else {
                let (ns, v) = self.mag_log[j];
                j += 1;
                self.corrected_mag(c, ns, &v)
                    .and_then(|m| Outgoing::stream(MAG_CORRECTED_TOPIC, &m).ok())
                    .map(|o| (o, ns))
            };
            if let Some((o, ns)) = o {
                out.push(o.at_nanos(ns.max(0) as u64));
            }
        }
    }
}
