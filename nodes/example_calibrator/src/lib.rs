//! A tiny calibrator that exercises node-kit end to end: from a still IMU on `imu/data_raw`
//! it estimates gyro bias and noise and the accelerometer bias along gravity and its noise,
//! and publishes an `arbicalib_msgs/ImuCalibration` plus the `imu_level <- imu` transform
//! that levels the IMU (on `/tf_static`). Optional inputs `camera/image_raw` and `points` are
//! only validated and counted, so malformed images and clouds are exercised too.
//!
//! Only the bias component along gravity is observable from one still pose; the
//! perpendicular components are reported as zero and said so in `notes`.
#![deny(missing_docs)]

use calib_msgs::arbicalib_msgs::{CalibrationProgress, ImuCalibration};
use calib_msgs::geometry_msgs::Vector3Stamped;
use calib_msgs::std_msgs::Header;
use nalgebra::{UnitQuaternion, Vector3};
use node_kit::{
    Calibrator, Input, InputKind, InputSpec, NodeSpec, Outgoing, ParamSpec, Params, Rejection, SolveContext, Solved,
};

/// Node name and parameters.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "example_calibrator",
        description: "gyro/accel bias and noise of a still IMU (node-kit example)",
        params: vec![
            ParamSpec::int("min_samples", 500)
                .unit("samples")
                .range(10.0, 1e7)
                .describe("samples needed before a solve"),
            ParamSpec::double("still_gyro_threshold_rad_s", 0.2)
                .unit("rad/s")
                .range(0.0, 10.0)
                .describe("samples with a larger angular rate are rejected as motion"),
            ParamSpec::double("gravity_m_s2", 9.80665)
                .unit("m/s^2")
                .range(9.7, 9.9)
                .describe("local gravity magnitude"),
            ParamSpec::string("level_frame", "imu_level").describe("child-of-nothing frame whose z is up"),
            ParamSpec::bool("publish_corrected", false).describe("publish ~/imu_corrected (gyro bias removed)"),
        ],
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Welford {
    n: u64,
    mean: Vector3<f64>,
    m2: Vector3<f64>,
}

impl Welford {
    fn push(&mut self, x: &Vector3<f64>) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d.component_mul(&(x - self.mean));
    }
    fn var(&self) -> Vector3<f64> {
        if self.n < 2 { Vector3::zeros() } else { self.m2 / (self.n - 1) as f64 }
    }
}

/// The calibrator.
#[derive(Debug)]
pub struct ImuStats {
    min_samples: u64,
    still_threshold: f64,
    gravity: f64,
    level_frame: String,
    publish_corrected: bool,
    frame: String,
    gyro: Welford,
    accel: Welford,
    rejected: std::collections::BTreeMap<String, u32>,
    images_ok: u32,
    clouds_ok: u32,
}

impl ImuStats {
    /// Build from checked parameters.
    pub fn from_params(p: &Params) -> anyhow::Result<Self> {
        Ok(ImuStats {
            min_samples: p.i64("min_samples") as u64,
            still_threshold: p.f64("still_gyro_threshold_rad_s"),
            gravity: p.f64("gravity_m_s2"),
            level_frame: p.str("level_frame").to_string(),
            publish_corrected: p.bool("publish_corrected"),
            frame: String::new(),
            gyro: Welford::default(),
            accel: Welford::default(),
            rejected: Default::default(),
            images_ok: 0,
            clouds_ok: 0,
        })
    }

    fn reject(&mut self, r: Rejection) -> Rejection {
        *self.rejected.entry(r.reason.clone()).or_default() += 1;
        r
    }
}

impl Calibrator for ImuStats {
    type Result = ImuCalibration;

    fn inputs(&self) -> Vec<InputSpec> {
        vec![
            InputSpec::sensor("imu/data_raw", InputKind::Imu),
            InputSpec::optional("camera/image_raw", InputKind::Image),
            InputSpec::optional("points", InputKind::PointCloud2),
        ]
    }

    fn push(&mut self, _topic: &str, input: &Input, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        match input {
            Input::Imu(m) => {
                let s = calib_convert::imu::imu_sample(m).map_err(|e| self.reject(e.into()))?;
                if s.gyro.norm() > self.still_threshold {
                    let r = Rejection::new(
                        "moving",
                        format!("|gyro| {:.3} rad/s > {:.3}", s.gyro.norm(), self.still_threshold),
                    );
                    return Err(self.reject(r));
                }
                if self.frame.is_empty() {
                    self.frame = m.header.frame_id.clone();
                }
                self.gyro.push(&s.gyro);
                self.accel.push(&s.accel);
                if self.publish_corrected {
                    let mut c = m.clone();
                    c.angular_velocity = calib_convert::imu::to_ros(&(s.gyro - self.gyro.mean));
                    out.push(
                        Outgoing::stream("~/imu_corrected", &c).map_err(|e| Rejection::new("encode", e.to_string()))?,
                    );
                }
                Ok(())
            }
            Input::Image(m) => {
                calib_convert::image::validate(m).map_err(|e| self.reject(e.into()))?;
                self.images_ok += 1;
                Ok(())
            }
            Input::PointCloud2(m) => {
                calib_convert::cloud::decode(m, Default::default()).map_err(|e| self.reject(e.into()))?;
                self.clouds_ok += 1;
                Ok(())
            }
            _ => Err(self.reject(Rejection::new("unexpected_type", "not an input of this node"))),
        }
    }

    fn progress(&self) -> CalibrationProgress {
        let n = self.gyro.n;
        let frac = (n as f64 / self.min_samples as f64).min(1.0);
        let ready = n >= self.min_samples;
        CalibrationProgress {
            coverage_names: vec!["still_samples".into()],
            coverage_fractions: vec![frac],
            sample_unit: "imu messages".into(),
            samples_accepted: (n + self.images_ok as u64 + self.clouds_ok as u64) as u32,
            samples_rejected: self.rejected.values().sum(),
            rejection_reasons: self.rejected.keys().cloned().collect(),
            rejection_counts: self.rejected.values().copied().collect(),
            ready,
            status: if ready {
                format!("{n} still samples: ready")
            } else {
                format!("{n}/{} still samples; keep the IMU still", self.min_samples)
            },
            ..Default::default()
        }
    }

    fn solve(&mut self, ctx: &SolveContext) -> anyhow::Result<Solved<ImuCalibration>> {
        let n = self.gyro.n;
        anyhow::ensure!(n >= self.min_samples, "need {} still samples, have {n}", self.min_samples);
        let m = self.accel.mean;
        let up = m.try_normalize(1e-9).ok_or_else(|| anyhow::anyhow!("mean specific force is zero"))?;
        let accel_bias = m - up * self.gravity;
        let gv = self.gyro.var();
        let av = self.accel.var();
        let sqrt_n = (n as f64).sqrt();
        let mut names = Vec::new();
        let mut values = Vec::new();
        let mut std = Vec::new();
        for (i, ax) in ["x", "y", "z"].iter().enumerate() {
            names.push(format!("gyro_bias_{ax}"));
            values.push(self.gyro.mean[i]);
            std.push(gv[i].sqrt() / sqrt_n);
        }
        for (i, ax) in ["x", "y", "z"].iter().enumerate() {
            names.push(format!("gyro_noise_std_{ax}"));
            values.push(gv[i].sqrt());
            std.push(gv[i].sqrt() / (2.0 * (n as f64 - 1.0)).sqrt());
        }
        let header = Header { stamp: ctx.stamp, frame_id: self.frame.clone() };
        let result_header = header.clone();
        let diag = |v: Vector3<f64>| [v.x, 0.0, 0.0, 0.0, v.y, 0.0, 0.0, 0.0, v.z];
        let result = ImuCalibration {
            header: result_header,
            accel_gain: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            accel_bias: [accel_bias.x, accel_bias.y, accel_bias.z],
            mag_gain: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            gravity_norm: self.gravity,
            accel_noise_covariance: diag(av),
            parameter_names: names,
            parameter_values: values,
            parameter_std: std,
            accel_residual_rms: av.sum().sqrt(),
            sets_used: 1,
            termination: "closed form (mean and variance of still samples)".into(),
            notes: vec![
                "accel_bias is only the component along gravity (one still pose)".into(),
                format!("{} images and {} point clouds validated", self.images_ok, self.clouds_ok),
            ],
            provenance: ctx.provenance.clone(),
            ..Default::default()
        };
        let level_from_imu =
            UnitQuaternion::rotation_between(&up, &Vector3::z()).unwrap_or_else(UnitQuaternion::identity);
        let iso = nalgebra::Isometry3::from_parts(nalgebra::Translation3::identity(), level_from_imu);
        let tf = calib_convert::tf::transform_stamped(&self.level_frame, &self.frame, ctx.stamp, &iso);
        let mut s = Solved::new(
            result,
            format!(
                "{n} samples: gyro bias [{:.5} {:.5} {:.5}] rad/s, gyro noise [{:.5} {:.5} {:.5}] rad/s, accel bias along g {:+.4} m/s^2",
                self.gyro.mean.x,
                self.gyro.mean.y,
                self.gyro.mean.z,
                gv.x.sqrt(),
                gv.y.sqrt(),
                gv.z.sqrt(),
                m.norm() - self.gravity
            ),
        );
        s.transforms.push(tf);
        // A standard-typed latched output, readable by any ROS 2 tool without arbicalib_msgs.
        let bias = Vector3Stamped { header, vector: calib_convert::imu::to_ros(&self.gyro.mean) };
        s.latched.push(Outgoing::latched("~/gyro_bias", &bias)?);
        Ok(s)
    }
}
