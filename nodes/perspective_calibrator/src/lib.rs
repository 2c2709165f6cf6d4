//! Perspective-field camera calibrator node: the focal length (and optionally one distortion
//! parameter) of a camera, and the gravity direction of every view, from ordinary images of
//! man-made scenes. The estimator is `calib-perspective` (GeoCalib-style LM over dense up and
//! latitude fields, with exact fields for distorted models); this crate wires it to ROS 2.
//!
//! # Inputs (relative names; remap them)
//! - `image` (sensor_msgs/Image; mono8, rgb8, bgr8, ... see calib-convert) and
//!   `image/compressed` (sensor_msgs/CompressedImage, PNG or JPEG). With `field_source:
//!   classical` each frame (at most one per `min_frame_interval_s`) goes through the built-in
//!   training-free extractor (LSD-style segments with NFA validation, vanishing points by
//!   RANSAC, a Manhattan frame whose orthogonality gives the focal length, refined jointly with
//!   the distortion of the chosen `model`; dense fields rendered from it). The running
//!   intrinsics undistort each new frame's segments before its vanishing points are searched
//!   (the alternation of spec §6.2), and an IMU gravity picks the vertical axis (else the axis
//!   closest to image up; beyond about 35° of roll and pitch together a Manhattan scene alone is
//!   ambiguous). With `external`
//!   the images are only used for the overlay. Remap both when you remap one (node-kit remaps
//!   topic by topic).
//! - `camera_info` (optional): the image size, and the principal point when K is non-zero
//!   and `use_camera_info_principal_point` is true; otherwise the principal point is the image
//!   centre `((W−1)/2, (H−1)/2)`.
//! - `imu` (optional, sensor_msgs/Imu): the specific force of a still IMU is a gravity prior
//!   (σ `imu_gravity_sigma_deg`) for the view with the nearest stamp (within `imu_max_dt_s`);
//!   `camera_from_imu_xyzw` rotates it into the optical frame. With a gravity prior the focal
//!   length is observable from up fields alone.
//! - External fields (`field_source: external`), e.g. from a learned network (GeoCalib,
//!   PerspectiveFields) running elsewhere. Four sensor_msgs/Image topics with the **same header
//!   stamp** per view, row major, little- or big-endian as `is_bigendian` says, `step` >= the
//!   packed row:
//!   - `fields/up`: encoding `32FC2`, per pixel (u_x, u_y) = the image direction of "up" at that
//!     pixel (x right, y down, pixels; need not be unit length). For a level camera it is
//!     (0, −1). GeoCalib's `up_field` is exactly this.
//!   - `fields/latitude`: `32FC1`, latitude of the pixel's ray above the horizontal plane,
//!     **radians** in [−π/2, π/2] (GeoCalib's `latitude_field`).
//!   - `fields/up_confidence`, `fields/latitude_confidence`: `32FC1` in [0, 1] (0 ignores the
//!     pixel; GeoCalib's sigmoid confidences). Optional when `external_confidences` is false
//!     (then every finite pixel has confidence 1).
//!
//!   A field of `w x h` pixels covers the whole image of `W x H` at the scale
//!   `s = external_field_scale` (full-resolution pixels per field pixel): `w·s = W` and
//!   `h·s = H`. Field pixel (row i, column j) sits at the full-resolution pixel
//!   `(s·j + (s−1)/2, s·i + (s−1)/2)` (pixel centres at integer coordinates). The image size comes
//!   from `camera_info` or the `image_width`/`image_height` parameters (0: `w·s x h·s`). A view
//!   whose size disagrees with the stated scale, or with more than half of its pixels non-finite,
//!   is rejected with a reason.
//!
//! # Outputs
//! `~/result` (arbicalib_msgs/CameraCalibration, latched, with per-view gravity and covariance),
//! `~/camera_info` (sensor_msgs/CameraInfo, latched; native distortion converted to `plumb_bob`
//! with the fitting residual in `distortion_conversion_rms_px`), `~/gravity`
//! (geometry_msgs/Vector3Stamped per processed frame: unit gravity in the optical frame),
//! `~/overlay` (sensor_msgs/Image rgb8, latched: the last keyframe with the horizon in red,
//! latitude contours every 10° in yellow and up vectors in green), `~/progress`,
//! `/diagnostics`; files `camera.yaml` (camera_calibration_parsers format) and `overlay.png`
//! in the output directory.
//!
//! # Streaming policy
//! Every frame: fields, per-frame gravity with the current intrinsics, a χ² gate against the
//! current intrinsics (zoom / refocus detection, reset after repeated rejections), keyframe
//! selection by information gain and (roll, pitch) coverage, a joint LM every few keyframes and
//! marginalisation of dropped keyframes (calib-perspective `stream`). Ready to solve once the
//! intrinsics are determined and `min_views` keyframes exist; converged when σ_f/f < 0.5 %,
//! σ_vfov < 0.2°, and `min_keyframes` keyframes span `min_pitch_span_deg` of pitch.
#![deny(missing_docs)]

use std::collections::BTreeMap;

use anyhow::Context as _;
use calib_convert::image::{PixelFormat, Pixels};
use calib_core::camera::{Camera, CameraModel, PlumbBob};
use calib_msgs::arbicalib_msgs::{CalibrationProgress, CameraCalibration, ViewGravity};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::{Vector3 as RosVector3, Vector3Stamped};
use calib_msgs::sensor_msgs::{CameraInfo, Image};
use calib_msgs::std_msgs::Header;
use calib_perspective::classical::{ClassicalConfig, ExtractionHint, GrayImage, extract_fields_with};
use calib_perspective::stream::{FrameDecision, StreamConfig, StreamingCalibrator};
use calib_perspective::{
    Config, FieldModel, FieldObservation, FocalPrior, GravityPrior, Observability, PerspectiveFields, Report,
};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use node_kit::{
    Calibrator, Input, InputKind, InputSpec, NodeSpec, Outgoing, ParamSpec, Params, Rejection, ServiceCall,
    SolveContext, Solved,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Input topic names.
pub mod topics {
    /// Raw image.
    pub const IMAGE: &str = "image";
    /// Compressed image.
    pub const IMAGE_COMPRESSED: &str = "image/compressed";
    /// Camera info (size, principal point).
    pub const CAMERA_INFO: &str = "camera_info";
    /// IMU (gravity prior).
    pub const IMU: &str = "imu";
    /// External up field (32FC2).
    pub const FIELD_UP: &str = "fields/up";
    /// External latitude field (32FC1, radians).
    pub const FIELD_LATITUDE: &str = "fields/latitude";
    /// External up confidence (32FC1).
    pub const FIELD_UP_CONFIDENCE: &str = "fields/up_confidence";
    /// External latitude confidence (32FC1).
    pub const FIELD_LATITUDE_CONFIDENCE: &str = "fields/latitude_confidence";
}

/// Node name and parameters.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "perspective_calibrator",
        description: "focal length, distortion and per-view gravity of a camera from ordinary images (perspective fields)",
        params: vec![
            ParamSpec::string("field_source", "classical").choices(&["classical", "external"]).describe(
                "classical: built-in line/vanishing-point extractor on `image`; external: fields on fields/* topics",
            ),
            ParamSpec::string("model", "pinhole")
                .choices(&["pinhole", "simple_radial", "division", "ucm"])
                .describe("camera model fitted (shared by all views)"),
            ParamSpec::int("field_scale", 4)
                .unit("px per field px")
                .range(1.0, 16.0)
                .describe("classical extractor: field resolution is the image divided by this"),
            ParamSpec::double("external_field_scale", 8.0)
                .unit("px per field px")
                .range(0.5, 64.0)
                .describe("external fields: full-resolution pixels per field pixel (field w * scale = image W)"),
            ParamSpec::bool("external_confidences", true).describe(
                "external fields: wait for fields/up_confidence and fields/latitude_confidence (false: confidence 1)",
            ),
            ParamSpec::int("image_width", 0)
                .unit("px")
                .range(0.0, 100000.0)
                .describe("image width when no camera_info (0: from the image / fields)"),
            ParamSpec::int("image_height", 0)
                .unit("px")
                .range(0.0, 100000.0)
                .describe("image height when no camera_info (0: from the image / fields)"),
            ParamSpec::bool("use_camera_info_principal_point", true)
                .describe("take the principal point from camera_info when its K is non-zero (else the image centre)"),
            ParamSpec::double("min_frame_interval_s", 0.2)
                .unit("s")
                .range(0.0, 3600.0)
                .describe("process at most one frame per interval (header stamps); others are skipped and counted"),
            ParamSpec::int("max_keyframes", 30).unit("views").range(2.0, 500.0).describe("keyframe window"),
            ParamSpec::int("min_views", 3).unit("views").range(1.0, 500.0).describe("keyframes needed before a solve"),
            ParamSpec::int("min_keyframes", 5)
                .unit("views")
                .range(1.0, 500.0)
                .describe("convergence: keyframes spanning min_pitch_span_deg"),
            ParamSpec::double("min_pitch_span_deg", 20.0)
                .unit("deg")
                .range(0.0, 180.0)
                .describe("convergence: pitch span of the keyframes"),
            ParamSpec::double("info_gain_threshold", 0.01)
                .unit("nats")
                .range(0.0, 100.0)
                .describe("keyframe when the intrinsics information grows by more"),
            ParamSpec::double("bin_deg", 10.0)
                .unit("deg")
                .range(1.0, 90.0)
                .describe("(roll, pitch) coverage bin; a frame filling an empty bin is a keyframe"),
            ParamSpec::double("focal_prior_px", 0.0)
                .unit("px")
                .range(0.0, 1e6)
                .describe("focal length prior (0: none)"),
            ParamSpec::double("focal_prior_sigma_px", 50.0)
                .unit("px")
                .range(1e-3, 1e6)
                .describe("σ of the focal prior"),
            ParamSpec::double("imu_gravity_sigma_deg", 1.0)
                .unit("deg")
                .range(0.01, 45.0)
                .describe("σ of the IMU gravity prior"),
            ParamSpec::double("imu_max_dt_s", 0.05)
                .unit("s")
                .range(0.0, 10.0)
                .describe("IMU sample must be this close to the image stamp"),
            ParamSpec::doubles("camera_from_imu_xyzw", &[0.0, 0.0, 0.0, 1.0])
                .length(4)
                .describe("rotation from the IMU frame into the camera optical frame (quaternion x y z w)"),
            ParamSpec::string("camera_name", "camera").describe("camera_name in camera.yaml"),
            ParamSpec::bool("publish_overlay", true).describe("latched ~/overlay image and overlay.png"),
            ParamSpec::string("set_camera_info_service", "").describe(
                "a camera driver's sensor_msgs/srv/SetCameraInfo (e.g. camera/set_camera_info) to store the calibration in, live only; empty: never called",
            ),
            ParamSpec::string("set_camera_info_when", "converged")
                .choices(&["converged", "every_solve"])
                .describe("call set_camera_info_service only once the stream has converged, or after every solve"),
            ParamSpec::int("seed", 1)
                .range(0.0, 1e15)
                .describe("seed of the vanishing-point RANSAC (deterministic results)"),
        ],
    }
}

fn parse_model(s: &str) -> anyhow::Result<FieldModel> {
    Ok(match s {
        "pinhole" => FieldModel::Pinhole,
        "simple_radial" => FieldModel::SimpleRadial,
        "division" => FieldModel::Division,
        "ucm" => FieldModel::Ucm,
        o => anyhow::bail!("unknown model {o:?}"),
    })
}

/// Fields of one stamp arriving on separate topics.
#[derive(Debug, Default, Clone)]
struct PartialFields {
    up: Option<(usize, usize, Vec<[f32; 2]>)>,
    latitude: Option<(usize, usize, Vec<f32>)>,
    up_confidence: Option<(usize, usize, Vec<f32>)>,
    latitude_confidence: Option<(usize, usize, Vec<f32>)>,
}

/// Field views buffered at most (by stamp) while waiting for their other topics.
const MAX_PENDING_FIELDS: usize = 8;
/// A view with more than this fraction of non-finite field pixels is rejected.
const MAX_NON_FINITE_FRACTION: f64 = 0.5;
/// IMU specific force accepted as "still" within this of 9.81 m/s².
const IMU_STILL_TOLERANCE_M_S2: f64 = 1.5;

/// A frame that did not take part in the solve, with its reason (for the result's views).
#[derive(Debug, Clone)]
struct Skipped {
    stamp: Time,
    gravity: Option<Vector3<f64>>,
    reason: String,
}

/// The node's calibrator.
pub struct PerspectiveNode {
    external: bool,
    field_scale: usize,
    external_scale: f64,
    external_confidences: bool,
    param_size: (u32, u32),
    use_info_pp: bool,
    min_interval_ns: i64,
    min_views: usize,
    imu_sigma_rad: f64,
    imu_max_dt_ns: i64,
    camera_from_imu: UnitQuaternion<f64>,
    camera_name: String,
    publish_overlay: bool,
    set_camera_info: Option<(String, bool)>,
    stream_cfg: StreamConfig,
    stream: Option<StreamingCalibrator>,
    rng: ChaCha8Rng,
    info_size: Option<(u32, u32)>,
    principal_point: Option<[f64; 2]>,
    frame_id: String,
    last_frame_ns: Option<i64>,
    imu: Option<(i64, Vector3<f64>)>,
    pending: BTreeMap<i64, PartialFields>,
    last_image: Option<(i64, Pixels)>,
    keyframe_image: Option<(i64, Pixels)>,
    /// Image size of the calibration last published (latched), until a reset withdraws it.
    published: Option<(u32, u32)>,
    frames_used: u32,
    skipped: Vec<Skipped>,
    rejected: BTreeMap<String, u32>,
    last_stamp: Time,
}

impl PerspectiveNode {
    /// Build from checked parameters.
    pub fn from_params(p: &Params) -> anyhow::Result<Self> {
        let model = parse_model(p.str("model"))?;
        let q = p.f64s("camera_from_imu_xyzw");
        anyhow::ensure!(q.len() == 4, "camera_from_imu_xyzw needs 4 values, got {}", q.len());
        let quat = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
        anyhow::ensure!(quat.norm() > 1e-6, "camera_from_imu_xyzw is a zero quaternion");
        let focal_prior = (p.f64("focal_prior_px") > 0.0)
            .then(|| FocalPrior { focal_px: p.f64("focal_prior_px"), sigma_px: p.f64("focal_prior_sigma_px") });
        let base = Config { model, focal_prior, ..Config::default() };
        let stream_cfg = StreamConfig {
            base,
            max_keyframes: p.i64("max_keyframes") as usize,
            info_gain_threshold: p.f64("info_gain_threshold"),
            bin_deg: p.f64("bin_deg"),
            min_keyframes: p.i64("min_keyframes") as usize,
            min_pitch_span_deg: p.f64("min_pitch_span_deg"),
            ..StreamConfig::default()
        };
        // Validate now so a bad combination is a start-up error, not a silent failure later.
        StreamingCalibrator::new(stream_cfg.clone()).context("perspective calibrator configuration")?;
        Ok(PerspectiveNode {
            external: p.str("field_source") == "external",
            field_scale: p.i64("field_scale") as usize,
            external_scale: p.f64("external_field_scale"),
            external_confidences: p.bool("external_confidences"),
            param_size: (p.i64("image_width") as u32, p.i64("image_height") as u32),
            use_info_pp: p.bool("use_camera_info_principal_point"),
            min_interval_ns: (p.f64("min_frame_interval_s") * 1e9) as i64,
            min_views: p.i64("min_views") as usize,
            imu_sigma_rad: p.f64("imu_gravity_sigma_deg").to_radians(),
            imu_max_dt_ns: (p.f64("imu_max_dt_s") * 1e9) as i64,
            camera_from_imu: UnitQuaternion::from_quaternion(quat),
            camera_name: p.str("camera_name").to_string(),
            publish_overlay: p.bool("publish_overlay"),
            set_camera_info: Some(p.str("set_camera_info_service"))
                .filter(|s| !s.is_empty())
                .map(|s| (s.to_string(), p.str("set_camera_info_when") == "converged")),
            stream_cfg,
            stream: None,
            rng: ChaCha8Rng::seed_from_u64(p.i64("seed") as u64),
            info_size: None,
            principal_point: None,
            frame_id: String::new(),
            last_frame_ns: None,
            imu: None,
            pending: BTreeMap::new(),
            last_image: None,
            keyframe_image: None,
            published: None,
            frames_used: 0,
            skipped: Vec::new(),
            rejected: BTreeMap::new(),
            last_stamp: Time::default(),
        })
    }

    fn reject(&mut self, r: Rejection) -> Rejection {
        *self.rejected.entry(r.reason.clone()).or_default() += 1;
        r
    }

    fn skip(&mut self, stamp: Time, gravity: Option<Vector3<f64>>, r: Rejection) -> Rejection {
        self.skipped.push(Skipped { stamp, gravity, reason: format!("{}: {}", r.reason, r.detail) });
        self.reject(r)
    }

    fn stream(&mut self) -> Result<&mut StreamingCalibrator, Rejection> {
        if self.stream.is_none() {
            let mut cfg = self.stream_cfg.clone();
            cfg.base.principal_point = self.principal_point;
            self.stream = Some(StreamingCalibrator::new(cfg).map_err(|e| Rejection::new("config", e.to_string()))?);
        }
        self.stream.as_mut().ok_or_else(|| Rejection::new("config", "no calibrator"))
    }

    fn gravity_prior(&self, ns: i64) -> Option<GravityPrior> {
        let (t, f) = self.imu?;
        if (t - ns).abs() > self.imu_max_dt_ns || (f.norm() - 9.81).abs() > IMU_STILL_TOLERANCE_M_S2 {
            return None;
        }
        // A still IMU measures the specific force, which points up: gravity is its negative.
        Some(GravityPrior { gravity_in_camera: -(self.camera_from_imu * f.normalize()), sigma_rad: self.imu_sigma_rad })
    }

    /// Rate limit on header stamps; `Err` when the frame comes too soon after the last one.
    fn rate_ok(&mut self, ns: i64) -> Result<(), Rejection> {
        if let Some(last) = self.last_frame_ns
            && ns - last < self.min_interval_ns
            && ns >= last
        {
            return Err(self.reject(Rejection::new(
                "rate_limited",
                format!(
                    "frame {:.3} s after the last processed one (< min_frame_interval_s)",
                    (ns - last) as f64 * 1e-9
                ),
            )));
        }
        Ok(())
    }

    fn on_image(&mut self, stamp: Time, frame_id: &str, px: Pixels, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        let ns = stamp.as_nanos();
        if self.external {
            self.last_image = Some((ns, px));
            return Ok(());
        }
        if let Some((w, h)) = self.info_size
            && (w, h) != (px.width, px.height)
        {
            let r = Rejection::new(
                "image_size_mismatch",
                format!("image {}x{} but camera_info says {w}x{h}", px.width, px.height),
            );
            return Err(self.skip(stamp, None, r));
        }
        self.rate_ok(ns)?;
        self.last_frame_ns = Some(ns);
        let img = GrayImage::from_u8(px.width as usize, px.height as usize, &px.data)
            .map_err(|e| Rejection::new("image_too_small", e.to_string()))?;
        let model = self.stream_cfg.base.model;
        let cfg = ClassicalConfig {
            field_scale: self.field_scale,
            principal_point: self.principal_point,
            model,
            estimate_distortion: model != FieldModel::Pinhole,
            ..ClassicalConfig::default()
        };
        // Alternation across frames (spec §6.2): the running intrinsics undistort this frame's
        // segments before its vanishing points are searched; the IMU picks the vertical axis.
        let prog = self.stream.as_ref().map(|s| s.progress());
        let gravity = self.gravity_prior(ns);
        let hint = ExtractionHint {
            gravity_in_camera: gravity.map(|g| g.gravity_in_camera),
            focal_px: prog.as_ref().and_then(|p| p.focal_px),
            distortion: prog.as_ref().and_then(|p| p.distortion),
        };
        let fields = match extract_fields_with(&img, &cfg, &hint, &mut self.rng) {
            Ok(f) => f,
            Err(e) => {
                let key = match e {
                    calib_perspective::Error::TooFewSegments { .. } => "no_lines",
                    calib_perspective::Error::NoVerticalVanishingPoint { .. } => "no_vertical_vanishing_point",
                    calib_perspective::Error::VerticalTooTilted { .. } => "vertical_ambiguous",
                    _ => "extraction_failed",
                };
                return Err(self.skip(stamp, None, Rejection::new(key, e.to_string())));
            }
        };
        let mut obs = fields.observation;
        obs.stamp_ns = ns;
        obs.gravity_prior = gravity;
        self.push_view(stamp, frame_id, obs, Some(px), out)
    }

    fn push_view(
        &mut self,
        stamp: Time,
        frame_id: &str,
        obs: FieldObservation,
        image: Option<Pixels>,
        out: &mut Vec<Outgoing>,
    ) -> Result<(), Rejection> {
        let ns = stamp.as_nanos();
        let res = match self.stream()?.push(&obs) {
            Ok(r) => r,
            Err(e) => {
                let key = match e {
                    calib_perspective::Error::ImageSizeChanged { .. } => "image_size_changed",
                    calib_perspective::Error::TooFewPixels { .. } => "too_few_field_pixels",
                    calib_perspective::Error::ResolutionMismatch { .. } => "field_resolution_mismatch",
                    _ => "view_unusable",
                };
                return Err(self.skip(stamp, None, Rejection::new(key, e.to_string())));
            }
        };
        if self.frame_id.is_empty() {
            self.frame_id = frame_id.to_string();
        }
        self.last_stamp = stamp;
        if let Some(g) = res.gravity_in_camera {
            let msg = Vector3Stamped {
                header: Header { stamp, frame_id: frame_id.to_string() },
                vector: RosVector3 { x: g.x, y: g.y, z: g.z },
            };
            out.push(Outgoing::stream("~/gravity", &msg).map_err(|e| Rejection::new("encode", e.to_string()))?);
        }
        if let FrameDecision::Reset { d2 } = res.decision {
            self.withdraw(stamp, frame_id, d2, out)?;
        }
        match res.decision {
            FrameDecision::Bootstrap | FrameDecision::Keyframe { .. } | FrameDecision::Reset { .. } => {
                self.frames_used += 1;
                if let Some(px) =
                    image.or_else(|| self.last_image.as_ref().filter(|(t, _)| *t == ns).map(|(_, p)| p.clone()))
                {
                    self.keyframe_image = Some((ns, px));
                }
                Ok(())
            }
            FrameDecision::Tracked { info_gain } => {
                self.frames_used += 1;
                let r = Rejection::new(
                    "not_keyframe",
                    format!("information gain {info_gain:.4} nats and no new (roll, pitch) bin"),
                );
                self.skipped.push(Skipped {
                    stamp,
                    gravity: res.gravity_in_camera,
                    reason: format!("tracked only: {}", r.detail),
                });
                Ok(())
            }
            FrameDecision::GateRejected { d2, threshold } => {
                let r = Rejection::new(
                    "intrinsics_gate",
                    format!(
                        "frame's intrinsics disagree with the estimate: d2 {d2:.1} > {threshold:.1} (zoom or refocus?)"
                    ),
                );
                Err(self.skip(stamp, res.gravity_in_camera, r))
            }
            FrameDecision::NotObservable { reason } => {
                Err(self.skip(stamp, None, Rejection::new("intrinsics_unobservable", reason)))
            }
        }
    }

    /// After a reset (the camera zoomed or refocused) the latched calibration no longer holds:
    /// replace it with an uncalibrated `camera_info` (K all zero, the sensor_msgs convention for
    /// "not calibrated") and a `~/result` that says why, until the next solve publishes anew.
    fn withdraw(&mut self, stamp: Time, frame_id: &str, d2: f64, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        let Some((width, height)) = self.published.take() else { return Ok(()) };
        let header = Header { stamp, frame_id: frame_id.to_string() };
        let info = CameraInfo { header: header.clone(), width, height, ..Default::default() };
        let note = format!(
            "calibration withdrawn: frames disagree with it (d2 {d2:.1} above the gate several times: zoom or refocus?); recalibrating from new views"
        );
        let result = CameraCalibration {
            header,
            camera_info: info.clone(),
            vfov: f64::NAN,
            vfov_std: f64::NAN,
            termination: "withdrawn (camera changed)".into(),
            notes: vec![note],
            ..Default::default()
        };
        let enc = |e: anyhow::Error| Rejection::new("encode", e.to_string());
        out.push(Outgoing::latched("~/camera_info", &info).map_err(enc)?);
        out.push(Outgoing::latched("~/result", &result).map_err(enc)?);
        Ok(())
    }

    fn image_size_for_fields(&self, w: usize, h: usize) -> (u32, u32) {
        if let Some(s) = self.info_size {
            return s;
        }
        let s = self.external_scale;
        let pw = if self.param_size.0 > 0 { self.param_size.0 } else { (w as f64 * s).round() as u32 };
        let ph = if self.param_size.1 > 0 { self.param_size.1 } else { (h as f64 * s).round() as u32 };
        (pw, ph)
    }

    fn on_field(&mut self, topic: &str, img: &Image, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        let channels = if topic == topics::FIELD_UP { 2 } else { 1 };
        let vals = decode_float(img, channels).map_err(|r| self.reject(r))?;
        let ns = img.header.stamp.as_nanos();
        let (w, h) = (img.width as usize, img.height as usize);
        let entry = self.pending.entry(ns).or_default();
        match topic {
            topics::FIELD_UP => entry.up = Some((w, h, vals.chunks_exact(2).map(|c| [c[0], c[1]]).collect())),
            topics::FIELD_LATITUDE => entry.latitude = Some((w, h, vals)),
            topics::FIELD_UP_CONFIDENCE => entry.up_confidence = Some((w, h, vals)),
            _ => entry.latitude_confidence = Some((w, h, vals)),
        }
        let complete = entry.up.is_some()
            && entry.latitude.is_some()
            && (!self.external_confidences || (entry.up_confidence.is_some() && entry.latitude_confidence.is_some()));
        if !complete {
            while self.pending.len() > MAX_PENDING_FIELDS {
                self.pending.pop_first();
                self.reject(Rejection::new("fields_incomplete", "a field view never received all its topics"));
            }
            return Ok(());
        }
        let Some(p) = self.pending.remove(&ns) else { return Ok(()) };
        // Older incomplete views will not complete any more (topics arrive in stamp order).
        let stale: Vec<i64> = self.pending.range(..ns).map(|(k, _)| *k).collect();
        for k in stale {
            self.pending.remove(&k);
            self.reject(Rejection::new(
                "fields_incomplete",
                format!("field view at {k} ns never received all its topics"),
            ));
        }
        let stamp = img.header.stamp;
        let (Some((uw, uh, up)), Some((lw, lh, latitude))) = (p.up, p.latitude) else { return Ok(()) };
        let n = uw * uh;
        let sizes = [
            Some((lw, lh)),
            p.up_confidence.as_ref().map(|c| (c.0, c.1)),
            p.latitude_confidence.as_ref().map(|c| (c.0, c.1)),
        ];
        if let Some((bw, bh)) = sizes.into_iter().flatten().find(|&s| s != (uw, uh)) {
            let r = Rejection::new(
                "field_size_mismatch",
                format!("up field {uw}x{uh} but another field of the view is {bw}x{bh}"),
            );
            return Err(self.skip(stamp, None, r));
        }
        let (iw, ih) = self.image_size_for_fields(uw, uh);
        let s = self.external_scale;
        if ((uw as f64 * s) - iw as f64).abs() > 0.5 || ((uh as f64 * s) - ih as f64).abs() > 0.5 {
            let r = Rejection::new(
                "field_resolution_mismatch",
                format!(
                    "field {uw}x{uh} at the stated scale {s} covers {:.0}x{:.0}, the image is {iw}x{ih}",
                    uw as f64 * s,
                    uh as f64 * s
                ),
            );
            return Err(self.skip(stamp, None, r));
        }
        let bad_up = up.iter().filter(|u| !(u[0].is_finite() && u[1].is_finite())).count();
        let bad_lat = latitude.iter().filter(|v| !v.is_finite()).count();
        if bad_up.max(bad_lat) as f64 > MAX_NON_FINITE_FRACTION * n as f64 {
            let r = Rejection::new(
                "non_finite_fields",
                format!("{bad_up} up and {bad_lat} latitude values of {n} are NaN or infinite"),
            );
            return Err(self.skip(stamp, None, r));
        }
        let ones = || vec![1.0f32; n];
        let fields = PerspectiveFields {
            width: uw,
            height: uh,
            up,
            latitude,
            up_confidence: p.up_confidence.map_or_else(ones, |c| c.2),
            latitude_confidence: p.latitude_confidence.map_or_else(ones, |c| c.2),
        };
        let mut obs = FieldObservation::new(iw, ih, fields).with_stamp(ns);
        obs.gravity_prior = self.gravity_prior(ns);
        let frame = img.header.frame_id.clone();
        self.push_view(stamp, &frame, obs, None, out)
    }
}

/// Float pixels of a `32FC1` / `32FC2` image, packed row major.
fn decode_float(img: &Image, channels: usize) -> Result<Vec<f32>, Rejection> {
    let want = if channels == 2 { "32FC2" } else { "32FC1" };
    if img.encoding != want {
        return Err(Rejection::new("field_bad_encoding", format!("encoding {:?}, expected {want}", img.encoding)));
    }
    let (w, h) = (img.width as usize, img.height as usize);
    let row = w * channels * 4;
    let step = img.step as usize;
    if w == 0 || h == 0 || step < row || img.data.len() < step * (h - 1) + row {
        return Err(Rejection::new(
            "field_too_short",
            format!(
                "{w}x{h} {want} with step {step} needs {} bytes, got {}",
                step * h.saturating_sub(1) + row,
                img.data.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(w * h * channels);
    for r in 0..h {
        for c in img.data[r * step..r * step + row].chunks_exact(4) {
            let b = [c[0], c[1], c[2], c[3]];
            out.push(if img.is_bigendian != 0 { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) });
        }
    }
    Ok(out)
}

impl Calibrator for PerspectiveNode {
    type Result = CameraCalibration;

    fn inputs(&self) -> Vec<InputSpec> {
        let mut v = vec![
            InputSpec { required: !self.external, ..InputSpec::sensor(topics::IMAGE, InputKind::Image) },
            InputSpec::optional(topics::IMAGE_COMPRESSED, InputKind::CompressedImage),
            InputSpec::optional(topics::CAMERA_INFO, InputKind::CameraInfo),
            InputSpec::optional(topics::IMU, InputKind::Imu),
        ];
        if self.external {
            v.push(InputSpec::sensor(topics::FIELD_UP, InputKind::Image));
            v.push(InputSpec::sensor(topics::FIELD_LATITUDE, InputKind::Image));
            v.push(InputSpec {
                required: self.external_confidences,
                ..InputSpec::sensor(topics::FIELD_UP_CONFIDENCE, InputKind::Image)
            });
            v.push(InputSpec {
                required: self.external_confidences,
                ..InputSpec::sensor(topics::FIELD_LATITUDE_CONFIDENCE, InputKind::Image)
            });
        }
        v
    }

    fn push(&mut self, topic: &str, input: &Input, out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        match (topic, input) {
            (topics::IMAGE, Input::Image(m)) => {
                let px =
                    calib_convert::image::image_to_gray8(m).map_err(|e| self.skip(m.header.stamp, None, e.into()))?;
                self.on_image(m.header.stamp, &m.header.frame_id, px, out)
            }
            (topics::IMAGE_COMPRESSED, Input::CompressedImage(m)) => {
                let px = calib_convert::image::compressed_to(m, PixelFormat::Gray8)
                    .map_err(|e| self.skip(m.header.stamp, None, e.into()))?;
                self.on_image(m.header.stamp, &m.header.frame_id, px, out)
            }
            (topics::CAMERA_INFO, Input::CameraInfo(m)) => {
                if m.width == 0 || m.height == 0 {
                    return Err(self.reject(Rejection::new("camera_info_no_size", "camera_info width/height zero")));
                }
                if let Some(s) = self.info_size
                    && s != (m.width, m.height)
                {
                    return Err(self.reject(Rejection::new(
                        "camera_info_size_changed",
                        format!("camera_info {}x{} after {}x{}", m.width, m.height, s.0, s.1),
                    )));
                }
                self.info_size = Some((m.width, m.height));
                if self.use_info_pp
                    && self.stream.is_none()
                    && m.k[0] > 0.0
                    && m.k[4] > 0.0
                    && m.k.iter().all(|v| v.is_finite())
                {
                    self.principal_point = Some([m.k[2], m.k[5]]);
                }
                Ok(())
            }
            (topics::IMU, Input::Imu(m)) => {
                let s = calib_convert::imu::imu_sample(m).map_err(|e| self.reject(e.into()))?;
                self.imu = Some((m.header.stamp.as_nanos(), s.accel));
                Ok(())
            }
            (t, Input::Image(m)) if t.starts_with("fields/") => self.on_field(t, m, out),
            _ => Err(self.reject(Rejection::new("unexpected_type", format!("{topic}: not an input of this node")))),
        }
    }

    fn progress(&self) -> CalibrationProgress {
        let sp = self.stream.as_ref().map(|s| s.progress());
        let keyframes = sp.as_ref().map_or(0, |p| p.keyframes);
        let span = sp.as_ref().map_or(0.0, |p| p.pitch_span_deg);
        let focal = sp.as_ref().and_then(|p| p.focal_px);
        let ready = focal.is_some() && keyframes >= self.min_views;
        let cfg = &self.stream_cfg;
        let conv = sp
            .as_ref()
            .and_then(|p| Some(p.sigma_focal_px? / p.focal_px?))
            .map_or(0.0, |rel| (cfg.converged_rel_focal / rel).min(1.0));
        let status = match &sp {
            None => format!("waiting for {}", if self.external { "external fields" } else { "images" }),
            Some(p) => {
                let f = p.focal_px.map_or("f unknown".to_string(), |f| {
                    format!("f {f:.1} px (sigma {:.1})", p.sigma_focal_px.unwrap_or(f64::NAN))
                });
                let gate = if ready { "ready".to_string() } else { format!("need {} keyframes", self.min_views) };
                let c = if p.converged { "converged".to_string() } else { format!("not converged: {}", p.message) };
                format!("{} frames, {} keyframes, pitch span {:.1} deg, {f}; {gate}; {c}", p.frames, p.keyframes, span)
            }
        };
        CalibrationProgress {
            coverage_names: vec!["keyframes".into(), "pitch_span".into(), "focal_convergence".into()],
            coverage_fractions: vec![
                (keyframes as f64 / cfg.min_keyframes.max(1) as f64).min(1.0),
                if cfg.min_pitch_span_deg > 0.0 { (span / cfg.min_pitch_span_deg).min(1.0) } else { 1.0 },
                conv,
            ],
            sample_unit: "image views".into(),
            samples_accepted: self.frames_used,
            samples_rejected: self.rejected.values().sum(),
            rejection_reasons: self.rejected.keys().cloned().collect(),
            rejection_counts: self.rejected.values().copied().collect(),
            ready,
            status,
            ..Default::default()
        }
    }

    fn solve(&mut self, ctx: &SolveContext) -> anyhow::Result<Solved<CameraCalibration>> {
        let stream = self.stream.as_ref().context("no usable view yet")?;
        let prog = stream.progress();
        anyhow::ensure!(
            prog.focal_px.is_some() && prog.keyframes >= self.min_views,
            "need {} keyframes with determined intrinsics, have {} ({})",
            self.min_views,
            prog.keyframes,
            prog.message
        );
        let rep = stream.solve().context("joint solve")?;
        let (focal, cam) = match (&rep.observability, rep.estimate.focal_px, rep.estimate.camera()) {
            (Observability::FocalUnobservable { reason }, _, _) => anyhow::bail!("no focal length: {reason}"),
            (_, Some(f), Some(c)) => (f, c),
            _ => anyhow::bail!("the solve gave no camera ({:?})", rep.observability),
        };
        let header = Header { stamp: ctx.stamp, frame_id: self.frame_id.clone() };
        let (w, h) = (rep.estimate.image_width, rep.estimate.image_height);
        let (info, conv_rms) = camera_info(&cam, w, h, header.clone())?;
        let result = calibration_message(
            &rep,
            &cam,
            focal,
            info.clone(),
            conv_rms,
            &self.skipped,
            ctx,
            header,
            &prog,
            self.external,
        )?;
        let mut s = Solved::new(
            result,
            format!(
                "{} keyframes: f {focal:.2} px (sigma {:.2}), vfov {:.2} deg, {} {:.4}, principal point ({:.1}, {:.1}), up-field residual median {:.2} deg; {}",
                rep.estimate.views.len(),
                rep.uncertainty.as_ref().map_or(f64::NAN, |u| u.focal_px),
                rep.estimate.vfov_rad.unwrap_or(f64::NAN).to_degrees(),
                rep.estimate.model.name(),
                rep.estimate.distortion,
                rep.estimate.principal_point[0],
                rep.estimate.principal_point[1],
                rep.residuals.up_median_deg,
                if prog.converged { "converged" } else { "not converged" }
            ),
        );
        if !prog.converged {
            s.warnings.push(format!("not converged: {}", prog.message));
        }
        if !matches!(rep.observability, Observability::Observable) {
            s.warnings.push(format!("{:?}", rep.observability));
        }
        s.files.push(("camera.yaml".into(), camera_yaml(&info, &self.camera_name).into_bytes()));
        if let Some((service, only_converged)) = &self.set_camera_info
            && (prog.converged || !only_converged)
        {
            s.service_calls.push(ServiceCall::SetCameraInfo { service: service.clone(), camera_info: info.clone() });
        }
        s.latched.push(Outgoing::latched("~/camera_info", &info)?);
        if self.publish_overlay
            && let Some((ns, px)) = &self.keyframe_image
            && let Some(v) = rep.estimate.views.iter().find(|v| v.stamp_ns == *ns)
        {
            let ov = overlay(px, &cam, &v.up_in_camera);
            s.files.push(("overlay.png".into(), calib_convert::image::encode_png(&ov)?));
            let mut img = calib_convert::image::pixels_to_image(&ov);
            img.header = Header { stamp: Time::from_nanos(*ns), frame_id: self.frame_id.clone() };
            s.latched.push(Outgoing::latched("~/overlay", &img)?);
        }
        self.published = Some((w, h));
        Ok(s)
    }
}

/// CameraInfo of the native camera: pinhole as `plumb_bob` with zero distortion; distorted
/// models as the `plumb_bob` (k1, k2, k3) fitted to it over the image. Returns the RMS pixel
/// difference of the conversion.
pub fn camera_info(cam: &Camera, w: u32, h: u32, header: Header) -> anyhow::Result<(CameraInfo, f64)> {
    let pin = cam.pinhole();
    let k = [pin.fx, 0.0, pin.cx, 0.0, pin.fy, pin.cy, 0.0, 0.0, 1.0];
    let (d, rms) = match cam {
        Camera::Pinhole(_) => (vec![0.0; 5], 0.0),
        _ => fit_plumb_bob(cam, w, h)?,
    };
    Ok((
        CameraInfo {
            header,
            width: w,
            height: h,
            distortion_model: "plumb_bob".into(),
            d,
            k,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [pin.fx, 0.0, pin.cx, 0.0, 0.0, pin.fy, pin.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..Default::default()
        },
        rms,
    ))
}

/// Grid of pixels the conversion is fitted and measured on (per axis).
const FIT_GRID: usize = 24;

/// Least-squares `plumb_bob` radial terms: `m_d = m (1 + k1 r² + k2 r⁴ + k3 r⁶)` over a grid of
/// the image, `m` the undistorted normalised point of the native model's ray.
fn fit_plumb_bob(cam: &Camera, w: u32, h: u32) -> anyhow::Result<(Vec<f64>, f64)> {
    let pin = cam.pinhole();
    let mut samples = Vec::new();
    for i in 0..=FIT_GRID {
        for j in 0..=FIT_GRID {
            let p = Vector2::new(
                j as f64 / FIT_GRID as f64 * (w as f64 - 1.0),
                i as f64 / FIT_GRID as f64 * (h as f64 - 1.0),
            );
            let Some(b) = cam.lift(&p) else { continue };
            if b.z <= 1e-6 {
                continue;
            }
            samples.push((p, b));
        }
    }
    anyhow::ensure!(
        samples.len() >= 10,
        "distortion conversion: only {} grid pixels are in the model's domain",
        samples.len()
    );
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    for (p, b) in &samples {
        let m = Vector2::new(b.x / b.z, b.y / b.z);
        let md = Vector2::new((p.x - pin.cx) / pin.fx, (p.y - pin.cy) / pin.fy);
        let r2 = m.norm_squared();
        for a in 0..2 {
            let row = Vector3::new(m[a] * r2, m[a] * r2 * r2, m[a] * r2 * r2 * r2);
            ata += row * row.transpose();
            atb += row * (md[a] - m[a]);
        }
    }
    let kk = ata.lu().solve(&atb).context("distortion conversion: singular fit")?;
    let d = [kk[0], kk[1], 0.0, 0.0, kk[2]];
    let pb = PlumbBob::new(pin, d).context("distortion conversion")?;
    let mut se = 0.0;
    let mut n = 0usize;
    for (p, b) in &samples {
        if let Some(q) = pb.project(b) {
            se += (q - p).norm_squared();
            n += 1;
        }
    }
    anyhow::ensure!(n > 0, "distortion conversion: the fitted plumb_bob projects no grid ray");
    Ok((d.to_vec(), (se / n as f64).sqrt()))
}

#[allow(clippy::too_many_arguments)]
fn calibration_message(
    rep: &Report,
    cam: &Camera,
    focal: f64,
    info: CameraInfo,
    conv_rms: f64,
    skipped: &[Skipped],
    ctx: &SolveContext,
    header: Header,
    prog: &calib_perspective::stream::StreamProgress,
    external: bool,
) -> anyhow::Result<CameraCalibration> {
    let pin = cam.pinhole();
    let n = rep.estimate.views.len();
    let has_k = rep.estimate.model != FieldModel::Pinhole;
    let mut names = vec!["f".to_string(), "cx".into(), "cy".into()];
    let mut params = vec![focal, pin.cx, pin.cy];
    let (mut sf, mut sk, mut cfk, mut vfov_std) = (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    if let Some(u) = &rep.uncertainty {
        sf = u.focal_px;
        sk = u.distortion;
        // the angle the image spans top to bottom (for the pinhole the same as 2 atan(H / 2f))
        vfov_std = u.edge_vfov_rad;
        if has_k {
            cfk = focal * u.covariance[(2 * n, 2 * n + 1)];
        }
    }
    if has_k {
        names.push(match rep.estimate.model {
            FieldModel::SimpleRadial => "k1".into(),
            FieldModel::Division => "lambda".into(),
            _ => "xi".into(),
        });
        params.push(rep.estimate.distortion);
    }
    let mut std = vec![sf, 0.0, 0.0];
    if has_k {
        std.push(sk);
    }
    let p = params.len();
    let mut cov = vec![0.0; p * p];
    cov[0] = sf * sf;
    if has_k {
        cov[3] = cfk;
        cov[3 * p] = cfk;
        cov[p * p - 1] = sk * sk;
    }
    let mut views: Vec<(i64, ViewGravity)> = rep
        .estimate
        .views
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let c = rep.gravity_covariance(i).unwrap_or_else(|| Matrix3::from_element(f64::NAN));
            let vs = rep.uncertainty.as_ref().and_then(|u| u.views.get(i));
            let g = v.gravity_in_camera;
            (
                v.stamp_ns,
                ViewGravity {
                    stamp: Time::from_nanos(v.stamp_ns),
                    gravity: RosVector3 { x: g.x, y: g.y, z: g.z },
                    gravity_covariance: std::array::from_fn(|k| c[(k / 3, k % 3)]),
                    roll: v.roll_rad,
                    pitch: v.pitch_rad,
                    roll_std: vs.map_or(f64::NAN, |s| s.roll_rad),
                    pitch_std: vs.map_or(f64::NAN, |s| s.pitch_rad),
                    used: true,
                    rejection_reason: String::new(),
                },
            )
        })
        .collect();
    for s in skipped {
        let g = s.gravity.unwrap_or_else(|| Vector3::from_element(f64::NAN));
        let (roll, pitch) = match s.gravity {
            Some(g) => calib_core::camera::roll_pitch_from_up(&-g),
            None => (f64::NAN, f64::NAN),
        };
        views.push((
            s.stamp.as_nanos(),
            ViewGravity {
                stamp: s.stamp,
                gravity: RosVector3 { x: g.x, y: g.y, z: g.z },
                gravity_covariance: [f64::NAN; 9],
                roll,
                pitch,
                roll_std: f64::NAN,
                pitch_std: f64::NAN,
                used: false,
                rejection_reason: s.reason.clone(),
            },
        ));
    }
    views.sort_by_key(|v| v.0);
    let mut notes = vec![
        format!(
            "fields: {}",
            if external {
                "external (fields/* topics)"
            } else {
                "built-in classical extractor (line segments, vanishing points)"
            }
        ),
        format!("principal point fixed at ({:.2}, {:.2}) px (not estimated), square pixels", pin.cx, pin.cy),
        format!("observability: {:?}", rep.observability),
        format!(
            "stream: {} frames, {} keyframes, {} marginalised, {} resets, pitch span {:.1} deg; {}",
            prog.frames,
            prog.keyframes,
            prog.marginalised,
            prog.resets,
            prog.pitch_span_deg,
            if prog.converged { "converged".to_string() } else { format!("not converged: {}", prog.message) }
        ),
    ];
    if has_k {
        notes.push(format!(
            "vfov is the angle the image spans top to bottom through the principal point: {:.3} deg; the focal length's pinhole equivalent 2 atan(H / 2f) is {:.3} deg",
            rep.estimate.edge_vfov_rad.unwrap_or(f64::NAN).to_degrees(),
            rep.estimate.vfov_rad.unwrap_or(f64::NAN).to_degrees()
        ));
        notes.push(format!(
            "camera_info: {} {:.5} converted to plumb_bob, RMS difference {conv_rms:.3} px over the image",
            rep.estimate.model.name(),
            rep.estimate.distortion
        ));
    }
    Ok(CameraCalibration {
        header,
        camera_info: info,
        camera_model: rep.estimate.model.name().into(),
        model_params: params,
        model_param_names: names,
        model_param_std: std,
        intrinsics_covariance: cov,
        vfov: rep.estimate.edge_vfov_rad.or(rep.estimate.vfov_rad).unwrap_or(f64::NAN),
        vfov_std,
        distortion_conversion_rms_px: conv_rms,
        residual_rms: rep.residuals.up_rms_deg,
        residual_median: rep.residuals.up_median_deg,
        residual_unit: "deg (angle between observed and model up vectors)".into(),
        views_used: n as u32,
        views_rejected: views.iter().filter(|v| !v.1.used).count() as u32,
        views: views.into_iter().map(|v| v.1).collect(),
        iterations: rep.iterations as u32,
        termination: format!("{:?}", rep.termination),
        notes,
        provenance: ctx.provenance.clone(),
    })
}

/// camera_calibration_parsers YAML of a CameraInfo.
pub fn camera_yaml(info: &CameraInfo, camera_name: &str) -> String {
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:.9}")).collect::<Vec<_>>().join(", ");
    format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {camera_name}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\ndistortion_model: {}\ndistortion_coefficients:\n  rows: 1\n  cols: {}\n  data: [{}]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: [{}]\n",
        info.width,
        info.height,
        list(&info.k),
        info.distortion_model,
        info.d.len(),
        list(&info.d),
        list(&info.r),
        list(&info.p)
    )
}

/// Overlay spacing of the drawn up vectors, pixels.
const OVERLAY_ARROW_SPACING_PX: usize = 40;

/// The image (grey, as rgb8) with the horizon (red), latitude contours every 10° (yellow) and the
/// model up field (green ticks) of `cam` and `up`, as GeoCalib's demo draws them.
pub fn overlay(px: &Pixels, cam: &Camera, up: &Vector3<f64>) -> Pixels {
    let (w, h) = (px.width as usize, px.height as usize);
    let mut rgb: Vec<u8> = px.data.iter().flat_map(|&g| [g / 2 + 40, g / 2 + 40, g / 2 + 40]).collect();
    let step = 10f64.to_radians();
    let band: Vec<Option<i64>> = (0..w * h)
        .map(|i| {
            let b = cam.lift(&Vector2::new((i % w) as f64, (i / w) as f64))?;
            let lat = (b.normalize().dot(up)).clamp(-1.0, 1.0).asin();
            Some((lat / step).floor() as i64)
        })
        .collect();
    let set = |x: usize, y: usize, c: [u8; 3], rgb: &mut [u8]| {
        if x < w && y < h {
            rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&c);
        }
    };
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            let a = band[y * w + x];
            for b in [band[y * w + x + 1], band[(y + 1) * w + x]] {
                if let (Some(a), Some(b)) = (a, b)
                    && a != b
                {
                    let horizon = a.max(b) == 0;
                    let c = if horizon { [255, 0, 0] } else { [255, 220, 0] };
                    set(x, y, c, &mut rgb);
                    if horizon {
                        set(x, y + 1, c, &mut rgb);
                        set(x + 1, y, c, &mut rgb);
                    }
                }
            }
        }
    }
    let half = OVERLAY_ARROW_SPACING_PX / 2;
    for y in (half..h).step_by(OVERLAY_ARROW_SPACING_PX) {
        for x in (half..w).step_by(OVERLAY_ARROW_SPACING_PX) {
            let Some(f) = calib_core::camera::field_at(cam, &Vector2::new(x as f64, y as f64), up) else { continue };
            for t in 0..(half as i64 * 3 / 4) {
                let (xx, yy) = (x as f64 + f.up.x * t as f64, y as f64 + f.up.y * t as f64);
                if xx >= 0.0 && yy >= 0.0 {
                    set(xx.round() as usize, yy.round() as usize, [0, 255, 0], &mut rgb);
                }
            }
            set(x, y, [0, 120, 255], &mut rgb);
        }
    }
    Pixels { width: px.width, height: px.height, format: PixelFormat::Rgb8, data: rgb }
}
