//! Sphere-target LiDAR-camera calibrator node: estimates `camera_from_lidar` (the transform
//! from the point cloud's frame into the camera_info frame, `p_camera = T * p_lidar`) from
//! scenes in which a ball of known radius is seen by the camera and the LiDAR.
//!
//! Inputs: `image` (sensor_msgs/Image) or `image/compressed` (CompressedImage PNG/JPEG),
//! `camera_info`, `points` (PointCloud2 of any layout with x, y, z).
//!
//! Scene collection: every image (at most one per `image_period_s`) is searched for the ball.
//! While the detected centre stays within `still_px` the scene stays open and LiDAR sweeps
//! stamped within `pair_tolerance_s` of its images are accumulated. The scene is closed when
//! the ball moves, disappears, `max_sweeps_per_scene` sweeps are collected, or before a solve;
//! it is accepted only when the image detection and the LiDAR detection (on the accumulated
//! sweeps, per-ray medians) both pass, the ball was also still in the LiDAR (centres of the
//! first and second half of the sweeps within `lidar_still_m`) and their depths agree.
//! Datasets with one image and one scan per pose work with `max_sweeps_per_scene: 1`.
//! Images that arrive before the first camera_info are kept (up to 8) and searched once the
//! intrinsics are known; beyond that each is a counted `camera_info_missing` rejection.
//!
//! Outputs: `~/result` (arbicalib_msgs/ExtrinsicCalibration, latched), `/tf_static` (camera
//! frame <- LiDAR frame), `~/overlay` (latched: the last accepted scene with the LiDAR points
//! projected with the result, coloured by range, the fitted contour, the image centre in green
//! and the projected LiDAR centre in red), `~/progress`, `/diagnostics`; files
//! `overlay_scene_NN.png`, `scenes.json` (per-scene detections and residuals) and
//! `urdf_joint.xml` (xyz + rpy) beside result.yaml / result.json.
#![deny(missing_docs)]

use std::collections::{BTreeMap, VecDeque};

use calib_convert::image::{PixelFormat as CvFormat, Pixels};
use calib_core::camera::{Camera, CameraModel};
use calib_msgs::arbicalib_msgs::{CalibrationProgress, ExtrinsicCalibration};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::std_msgs::Header;
use calib_sphere::{
    Accepted, Calibrator as SphereCal, Config, DetectorConfig, ExtrinsicConfig, Image, LidarConfig, Observation,
    PixelFormat, Report, Sweep, detect_sphere,
};
use nalgebra::{Isometry3, Matrix3, Matrix6, Vector2, Vector3};
use node_kit::{
    Calibrator, Input, InputKind, InputSpec, NodeSpec, Outgoing, ParamSpec, Params, Rejection, SolveContext, Solved,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Images kept while waiting for the first camera_info.
const EARLY_IMAGES: usize = 8;

/// Node name and parameters.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "sphere_calibrator",
        description: "LiDAR-camera extrinsic (camera_from_lidar) from a ball of known radius",
        params: vec![
            ParamSpec::double("sphere_radius_m", 0.1).unit("m").range(0.01, 5.0).describe("radius of the ball"),
            ParamSpec::double("min_depth_m", 1.0)
                .unit("m")
                .range(0.1, 100.0)
                .describe("nearest camera-to-ball distance expected (image size prior)"),
            ParamSpec::double("max_depth_m", 5.0)
                .unit("m")
                .range(0.2, 200.0)
                .describe("farthest camera-to-ball distance expected (image size prior)"),
            ParamSpec::double("target_hue_deg", -1.0)
                .unit("deg")
                .range(-1.0, 360.0)
                .describe("hue of a coloured ball (colour route); -1: colour-agnostic edge route only"),
            ParamSpec::double("hue_window_deg", 10.0)
                .unit("deg")
                .range(1.0, 90.0)
                .describe("half-width of the hue window"),
            ParamSpec::double("min_saturation", 0.4)
                .unit("1")
                .range(0.0, 1.0)
                .describe("colour route: minimum saturation"),
            ParamSpec::bool("expect_damage", false)
                .describe("damaged / dirty / partly occluded targets: relaxes coverage and solidity checks"),
            ParamSpec::double("max_contour_rms_px", 1.0)
                .unit("px")
                .range(0.1, 10.0)
                .describe("largest RMS distance of the contour points to the fitted sphere contour"),
            ParamSpec::double("contour_inlier_px", 1.5)
                .unit("px")
                .range(0.2, 10.0)
                .describe("contour inlier threshold"),
            ParamSpec::int("max_seeds", 4).unit("1").range(1.0, 64.0).describe("edge route: circle seeds per ranking (votes, circle score); up to 2x this many candidates per image"),
            ParamSpec::string("lidar_kind", "spinning").choices(&["spinning", "solid_state", "rosette"]).describe(
                "scan pattern: repeating rays (spinning, solid_state: per-ray medians) or non-repetitive (rosette)",
            ),
            ParamSpec::bool("lidar_forward_only", true)
                .describe("keep only LiDAR points with x > 0 (LiDAR looks along +x)"),
            ParamSpec::double("lidar_max_range_m", 8.0)
                .unit("m")
                .range(0.5, 300.0)
                .describe("LiDAR ROI: maximum range"),
            ParamSpec::double("lidar_min_range_m", 0.5)
                .unit("m")
                .range(0.0, 100.0)
                .describe("LiDAR ROI: minimum range"),
            ParamSpec::double("lidar_inlier_m", 0.02)
                .unit("m")
                .range(0.001, 0.5)
                .describe("sphere RANSAC inlier distance (about 3 x range noise)"),
            ParamSpec::double("max_lever_arm_m", 0.3)
                .unit("m")
                .range(0.0, 50.0)
                .describe("largest camera-LiDAR distance: image depth and LiDAR range may differ by this + 30 %"),
            ParamSpec::double("still_px", 3.0)
                .unit("px")
                .range(0.1, 100.0)
                .describe("the ball is still while its image centre moves less than this"),
            ParamSpec::double("lidar_still_m", 0.02)
                .unit("m")
                .range(0.001, 10.0)
                .describe("the ball is still in the LiDAR while the centres of the first and second half of a scene's sweeps differ by less than this"),
            ParamSpec::double("image_period_s", 0.2)
                .unit("s")
                .range(0.0, 60.0)
                .describe("images closer than this to the last searched one are skipped (detection cost)"),
            ParamSpec::double("pair_tolerance_s", 0.15)
                .unit("s")
                .range(0.0, 10.0)
                .describe("a sweep joins a scene if stamped within this of its images"),
            ParamSpec::double("scene_gap_s", 2.0)
                .unit("s")
                .range(0.01, 3600.0)
                .describe("a scene closes when no image detection came for this long"),
            ParamSpec::int("min_sweeps_per_scene", 1)
                .unit("sweeps")
                .range(1.0, 10000.0)
                .describe("sweeps needed per scene"),
            ParamSpec::int("max_sweeps_per_scene", 50)
                .unit("sweeps")
                .range(1.0, 10000.0)
                .describe("a scene closes (and is evaluated) after this many sweeps"),
            ParamSpec::double("min_scene_separation_m", 0.1)
                .unit("m")
                .range(0.0, 10.0)
                .describe("a new scene must be this far from every accepted one"),
            ParamSpec::int("min_scenes", 8).unit("scenes").range(4.0, 1000.0).describe("ready gate: accepted scenes"),
            ParamSpec::int("min_quadrants", 4)
                .unit("1")
                .range(0.0, 4.0)
                .describe("ready gate: image quadrants covered"),
            ParamSpec::double("min_depth_span_m", 1.0)
                .unit("m")
                .range(0.0, 100.0)
                .describe("ready gate: depth span of the accepted scenes"),
            ParamSpec::double("outlier_min_px", 3.0)
                .unit("px")
                .range(0.1, 1000.0)
                .describe("a scene is an outlier only if its residual exceeds this (and 5 sigma)"),
            ParamSpec::int("max_overlays", 12).unit("images").range(0.0, 200.0).describe("overlay PNGs written"),
            ParamSpec::int("seed", 0).unit("1").range(0.0, 1e9).describe("RANSAC seed (determinism)"),
        ],
    }
}

/// An accepted scene kept for overlays.
#[derive(Debug, Clone)]
struct Kept {
    image: Pixels,
    points: Vec<Vector3<f64>>,
}

/// A scene being collected.
#[derive(Debug, Clone)]
struct Building {
    t_first: f64,
    t_last_image: f64,
    image: Image,
    pixels: Pixels,
    center_px: Vector2<f64>,
    sweeps: Vec<Sweep>,
}

/// The node.
pub struct SphereNode {
    cfg: Config,
    image_period_s: f64,
    pair_tolerance_s: f64,
    scene_gap_s: f64,
    max_overlays: usize,
    camera: Option<Camera>,
    camera_frame: String,
    lidar_frame: String,
    cal: Option<SphereCal<Camera>>,
    rng: ChaCha8Rng,
    building: Option<Building>,
    pending: VecDeque<(f64, Sweep)>,
    /// Images that came before the first camera_info (stamp, frame, pixels).
    early_images: VecDeque<(f64, String, Pixels)>,
    last_searched: Option<f64>,
    kept: Vec<Kept>,
    rejected: BTreeMap<String, u32>,
    accepted_inputs: u32,
    last_report: Option<Report>,
}

fn stamp_s(t: &Time) -> f64 {
    calib_convert::stamp_seconds(t)
}

impl SphereNode {
    /// Build from checked parameters.
    pub fn from_params(p: &Params) -> anyhow::Result<Self> {
        let radius = p.f64("sphere_radius_m");
        let hue = p.f64("target_hue_deg");
        let kind = p.str("lidar_kind");
        let detector = DetectorConfig {
            radius_m: radius,
            min_depth_m: p.f64("min_depth_m"),
            max_depth_m: p.f64("max_depth_m"),
            target_hue_deg: (hue >= 0.0).then_some(hue),
            hue_window_deg: p.f64("hue_window_deg"),
            min_saturation: p.f64("min_saturation"),
            expect_damage: p.bool("expect_damage"),
            max_rms_px: p.f64("max_contour_rms_px"),
            inlier_px: p.f64("contour_inlier_px"),
            max_seeds: p.i64("max_seeds") as usize,
            ..DetectorConfig::default()
        };
        let mut lidar = LidarConfig {
            radius_m: radius,
            roi_min_x_m: p.bool("lidar_forward_only").then_some(0.0),
            roi_min_range_m: p.f64("lidar_min_range_m"),
            roi_max_range_m: p.f64("lidar_max_range_m"),
            inlier_m: p.f64("lidar_inlier_m"),
            ..LidarConfig::default()
        };
        if kind == "rosette" {
            // Non-repetitive scan: rays do not repeat, so no per-ray medians.
            lidar.min_returns_per_ray = 1;
            lidar.ray_merge_rad = 1e-6;
        }
        let min_sweeps = p.i64("min_sweeps_per_scene") as usize;
        let max_sweeps = p.i64("max_sweeps_per_scene") as usize;
        anyhow::ensure!(
            max_sweeps >= min_sweeps,
            "max_sweeps_per_scene ({max_sweeps}) must be >= min_sweeps_per_scene ({min_sweeps})"
        );
        anyhow::ensure!(
            detector.max_depth_m > detector.min_depth_m,
            "max_depth_m ({}) must be > min_depth_m ({})",
            detector.max_depth_m,
            detector.min_depth_m
        );
        let seed = p.i64("seed") as u64;
        let cfg = Config {
            radius_m: radius,
            detector,
            lidar,
            extrinsic: ExtrinsicConfig { outlier_min_px: p.f64("outlier_min_px"), ..ExtrinsicConfig::default() },
            still_px: p.f64("still_px"),
            lidar_still_m: p.f64("lidar_still_m"),
            min_sweeps_per_scene: min_sweeps,
            max_sweeps_per_scene: max_sweeps,
            min_scene_separation_m: p.f64("min_scene_separation_m"),
            min_scenes_ready: p.i64("min_scenes") as usize,
            min_quadrants_ready: p.i64("min_quadrants") as usize,
            min_depth_span_m: p.f64("min_depth_span_m"),
            max_lever_arm_m: p.f64("max_lever_arm_m"),
            seed,
        };
        // Validate the estimator configuration now (with a dummy camera) so a bad parameter
        // file fails at start-up, not at the first camera_info.
        let dummy = Camera::Pinhole(calib_core::camera::Pinhole::new(500.0, 500.0, 320.0, 240.0)?);
        SphereCal::new(cfg.clone(), dummy).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(SphereNode {
            cfg,
            image_period_s: p.f64("image_period_s"),
            pair_tolerance_s: p.f64("pair_tolerance_s"),
            scene_gap_s: p.f64("scene_gap_s"),
            max_overlays: p.i64("max_overlays") as usize,
            camera: None,
            camera_frame: String::new(),
            lidar_frame: String::new(),
            cal: None,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xba11),
            building: None,
            pending: VecDeque::new(),
            early_images: VecDeque::new(),
            last_searched: None,
            kept: Vec::new(),
            rejected: BTreeMap::new(),
            accepted_inputs: 0,
            last_report: None,
        })
    }

    fn reject(&mut self, reason: &str, detail: impl Into<String>) -> Rejection {
        *self.rejected.entry(reason.to_string()).or_default() += 1;
        Rejection::new(reason, detail)
    }

    fn on_camera_info(&mut self, m: &calib_msgs::sensor_msgs::CameraInfo) -> Result<(), Rejection> {
        let cam = Camera::from_camera_info_parts(&m.distortion_model, m.width, m.height, &m.k, &m.d)
            .map_err(|e| self.reject("camera_info_invalid", e.to_string()))?;
        match &self.camera {
            Some(c) if *c == cam => Ok(()),
            Some(_) => Err(self.reject(
                "camera_info_changed",
                "camera_info differs from the first one; the first is kept (restart to change intrinsics)",
            )),
            None => {
                self.camera = Some(cam);
                self.camera_frame = m.header.frame_id.clone();
                let cal = SphereCal::new(self.cfg.clone(), cam).map_err(|e| self.reject("config", e.to_string()))?;
                self.cal = Some(cal);
                // Images that arrived before the intrinsics are searched now, in order (their
                // rejections are counted inside on_image).
                let early: Vec<(f64, String, Pixels)> = self.early_images.drain(..).collect();
                for (t, frame, px) in early {
                    let _ = self.on_image(t, &frame, px);
                }
                Ok(())
            }
        }
    }

    fn on_image(&mut self, t: f64, frame: &str, pixels: Pixels) -> Result<(), Rejection> {
        let Some(cam) = self.camera else {
            // Kept until the first camera_info (bags often record the image first); the
            // oldest is dropped, and counted, beyond EARLY_IMAGES.
            self.early_images.push_back((t, frame.to_string(), pixels));
            if self.early_images.len() > EARLY_IMAGES {
                self.early_images.pop_front();
                return Err(self.reject(
                    "camera_info_missing",
                    format!(
                        "no valid camera_info received yet; more than {EARLY_IMAGES} images waiting, oldest dropped"
                    ),
                ));
            }
            return Ok(());
        };
        if frame != self.camera_frame && !frame.is_empty() && !self.camera_frame.is_empty() {
            return Err(self.reject(
                "image_frame_mismatch",
                format!("image frame '{frame}' differs from camera_info frame '{}'", self.camera_frame),
            ));
        }
        if let Some(last) = self.last_searched
            && t >= last
            && t - last < self.image_period_s
        {
            // Throttled: the open scene stays open (its images keep arriving).
            if let Some(b) = self.building.as_mut() {
                b.t_last_image = t;
            }
            return Ok(());
        }
        self.last_searched = Some(t);
        let img = Image::new(pixels.width as usize, pixels.height as usize, PixelFormat::Rgb8, pixels.data.clone())
            .map_err(|e| self.reject("image_invalid", e.to_string()))?;
        let det = detect_sphere(&img, &cam, &self.cfg.detector, &mut self.rng);
        match det {
            Err(e) => {
                self.close_building();
                Err(self.reject(e.key(), e.to_string()))
            }
            Ok(d) => {
                if let Some(b) = self.building.as_mut()
                    && (b.center_px - d.center_px).norm() <= self.cfg.still_px
                    && t - b.t_last_image <= self.scene_gap_s
                {
                    b.t_last_image = t;
                    return Ok(());
                }
                self.close_building();
                let tol = self.pair_tolerance_s;
                let mut sweeps = Vec::new();
                self.pending.retain(|(s, sw)| {
                    if (s - t).abs() <= tol {
                        sweeps.push(sw.clone());
                        false
                    } else {
                        *s > t
                    }
                });
                self.building =
                    Some(Building { t_first: t, t_last_image: t, image: img, pixels, center_px: d.center_px, sweeps });
                if self.building.as_ref().is_some_and(|b| b.sweeps.len() >= self.cfg.max_sweeps_per_scene) {
                    self.close_building();
                }
                Ok(())
            }
        }
    }

    fn on_cloud(&mut self, m: &calib_msgs::sensor_msgs::PointCloud2) -> Result<(), Rejection> {
        let cloud = calib_convert::cloud::decode(m, Default::default()).map_err(|e| {
            let r: Rejection = e.into();
            self.reject(&r.reason, r.detail)
        })?;
        if cloud.xyz.is_empty() {
            return Err(self
                .reject("cloud_empty", format!("no finite points ({} non-finite dropped)", cloud.dropped_non_finite)));
        }
        if self.lidar_frame.is_empty() {
            self.lidar_frame = m.header.frame_id.clone();
        } else if m.header.frame_id != self.lidar_frame {
            return Err(self.reject(
                "cloud_frame_mismatch",
                format!("cloud frame '{}' differs from the first one '{}'", m.header.frame_id, self.lidar_frame),
            ));
        }
        let t = stamp_s(&m.header.stamp);
        let sweep = Sweep { points: cloud.xyz.iter().map(|p| p.coords).collect(), ray_ids: None };
        let tol = self.pair_tolerance_s;
        if let Some(b) = self.building.as_mut()
            && t >= b.t_first - tol
            && t <= b.t_last_image + tol
        {
            b.sweeps.push(sweep);
            if b.sweeps.len() >= self.cfg.max_sweeps_per_scene {
                self.close_building();
            }
            return Ok(());
        }
        self.pending.push_back((t, sweep));
        // Keep only sweeps that could still pair with a coming image.
        while self.pending.len() > self.cfg.max_sweeps_per_scene.max(1)
            || self.pending.front().is_some_and(|(s, _)| *s < t - tol - self.image_period_s)
        {
            self.pending.pop_front();
        }
        Ok(())
    }

    /// Closes the open scene and hands it to the estimator.
    fn close_building(&mut self) {
        let Some(b) = self.building.take() else { return };
        let Some(cal) = self.cal.as_mut() else { return };
        let overlay_points: Vec<Vector3<f64>> = b.sweeps.last().map(|s| s.points.clone()).unwrap_or_default();
        let r = cal.push(Observation::Scene { stamp_s: b.t_first, image: b.image, sweeps: b.sweeps });
        match r {
            Ok(Accepted::Scene { .. }) => {
                self.kept.push(Kept { image: b.pixels, points: overlay_points });
            }
            Ok(_) => {}
            Err(rej) => {
                log_rejection(&rej.reason.to_string());
            }
        }
    }

    fn pending_scene(&self) -> usize {
        self.building.as_ref().is_some_and(|b| b.sweeps.len() >= self.cfg.min_sweeps_per_scene) as usize
    }

    /// The last report (after a successful solve).
    pub fn last_report(&self) -> Option<&Report> {
        self.last_report.as_ref()
    }
}

fn log_rejection(_s: &str) {}

/// Covariance of the right perturbation `T exp(xi)` mapped to the left one `exp(xi') T`
/// (the message convention): `xi' = Ad_T xi`, `Ad_T = [[R, [t]x R], [0, R]]` for `[rho; phi]`.
pub fn right_to_left_covariance(t: &Isometry3<f64>, cov: &Matrix6<f64>) -> Matrix6<f64> {
    let r: Matrix3<f64> = t.rotation.to_rotation_matrix().into_inner();
    let tx = t.translation.vector.cross_matrix();
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&(tx * r));
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad * cov * ad.transpose()
}

/// Roll, pitch, yaw (URDF convention, fixed axes x-y-z) of a rotation.
fn rpy(t: &Isometry3<f64>) -> (f64, f64, f64) {
    t.rotation.euler_angles()
}

/// Colour of a range on a blue (near) -> red (far) ramp.
fn ramp(x: f64) -> [u8; 3] {
    let x = x.clamp(0.0, 1.0);
    let r = (255.0 * (1.5 - (4.0 * x - 3.0).abs()).clamp(0.0, 1.0)) as u8;
    let g = (255.0 * (1.5 - (4.0 * x - 2.0).abs()).clamp(0.0, 1.0)) as u8;
    let b = (255.0 * (1.5 - (4.0 * x - 1.0).abs()).clamp(0.0, 1.0)) as u8;
    [r, g, b]
}

fn put(img: &mut Pixels, x: i64, y: i64, c: [u8; 3]) {
    if x < 0 || y < 0 || x >= img.width as i64 || y >= img.height as i64 {
        return;
    }
    let i = (y as usize * img.width as usize + x as usize) * 3;
    img.data[i..i + 3].copy_from_slice(&c);
}

fn cross(img: &mut Pixels, p: &Vector2<f64>, half: i64, c: [u8; 3]) {
    let (x, y) = (p.x.round() as i64, p.y.round() as i64);
    for d in -half..=half {
        for w in -1..=1 {
            put(img, x + d, y + w, c);
            put(img, x + w, y + d, c);
        }
    }
}

/// Draws LiDAR points (projected with `t`), the fitted contour and both centres.
fn draw_overlay(
    kept: &Kept,
    scene: &calib_sphere::Scene,
    camera: &Camera,
    t: &Isometry3<f64>,
    max_range_m: f64,
) -> Pixels {
    let mut img = kept.image.clone();
    let dot = (img.width / 640).max(1) as i64;
    for p in &kept.points {
        let q = t * nalgebra::Point3::from(*p);
        if q.z <= 0.0 {
            continue;
        }
        if let Some(px) = camera.project(&q.coords) {
            let c = ramp(p.norm() / max_range_m);
            for dy in 0..dot {
                for dx in 0..dot {
                    put(&mut img, px.x.round() as i64 + dx, px.y.round() as i64 + dy, c);
                }
            }
        }
    }
    // The contour is fitted in undistorted pixels: map it back through the camera.
    let pin = camera.pinhole();
    let e = &scene.image.ellipse_undistorted;
    for k in 0..720 {
        let a = k as f64 * std::f64::consts::TAU / 720.0;
        let u = e.point(a);
        let ray = Vector3::new((u.x - pin.cx) / pin.fx, (u.y - pin.cy) / pin.fy, 1.0);
        if let Some(px) = camera.project(&ray) {
            put(&mut img, px.x.round() as i64, px.y.round() as i64, [255, 255, 0]);
            put(&mut img, px.x.round() as i64 + 1, px.y.round() as i64, [255, 255, 0]);
        }
    }
    let half = (img.width / 100).max(4) as i64;
    cross(&mut img, &scene.image.center_px, half, [0, 255, 0]);
    let xl = t * nalgebra::Point3::from(scene.lidar.center_m);
    if let Some(px) = camera.project(&xl.coords) {
        cross(&mut img, &px, half, [255, 0, 0]);
    }
    img
}

impl Calibrator for SphereNode {
    type Result = ExtrinsicCalibration;

    fn inputs(&self) -> Vec<InputSpec> {
        vec![
            InputSpec::optional("image", InputKind::Image),
            InputSpec::optional("image/compressed", InputKind::CompressedImage),
            InputSpec::sensor("camera_info", InputKind::CameraInfo),
            InputSpec::sensor("points", InputKind::PointCloud2),
        ]
    }

    fn push(&mut self, _topic: &str, input: &Input, _out: &mut Vec<Outgoing>) -> Result<(), Rejection> {
        let r = match input {
            Input::CameraInfo(m) => self.on_camera_info(m),
            Input::Image(m) => {
                let px = calib_convert::image::image_to(m, CvFormat::Rgb8).map_err(|e| {
                    let r: Rejection = e.into();
                    self.reject(&r.reason, r.detail)
                })?;
                self.on_image(stamp_s(&m.header.stamp), &m.header.frame_id, px)
            }
            Input::CompressedImage(m) => {
                let px = calib_convert::image::compressed_to(m, CvFormat::Rgb8).map_err(|e| {
                    let r: Rejection = e.into();
                    self.reject(&r.reason, r.detail)
                })?;
                self.on_image(stamp_s(&m.header.stamp), &m.header.frame_id, px)
            }
            Input::PointCloud2(m) => self.on_cloud(m),
            _ => Err(self.reject("unexpected_type", "not an input of this node")),
        };
        if r.is_ok() {
            self.accepted_inputs += 1;
        }
        r
    }

    fn progress(&self) -> CalibrationProgress {
        let mut reasons = self.rejected.clone();
        let (ready, status, names, fracs, accepted) = match &self.cal {
            None => (
                false,
                format!("waiting for camera_info ({} images waiting)", self.early_images.len()),
                vec![],
                vec![],
                0,
            ),
            Some(cal) => {
                let p = cal.progress_with_pending(self.pending_scene());
                for (k, v) in &p.rejections {
                    *reasons.entry(k.to_string()).or_default() += *v as u32;
                }
                let quads = p.quadrant_counts.iter().filter(|&&c| c > 0).count();
                let span = p.depth_range_m.map_or(0.0, |(a, b)| b - a);
                let names = vec!["scenes".to_string(), "image_quadrants".to_string(), "depth_span".to_string()];
                let fracs = vec![
                    (p.scenes_accepted as f64 / self.cfg.min_scenes_ready.max(1) as f64).min(1.0),
                    quads as f64 / 4.0,
                    if self.cfg.min_depth_span_m > 0.0 { (span / self.cfg.min_depth_span_m).min(1.0) } else { 1.0 },
                ];
                let depth =
                    p.depth_range_m.map_or("no depth yet".to_string(), |(a, b)| format!("depth {a:.2}-{b:.2} m"));
                let open = self
                    .building
                    .as_ref()
                    .map_or(String::new(), |b| format!("; open scene: {} sweeps", b.sweeps.len()));
                let status = if p.ready {
                    format!("{} scenes, quadrants {:?}, {depth}{open}: ready", p.scenes_accepted, p.quadrant_counts)
                } else {
                    format!(
                        "{} scenes, quadrants {:?}, {depth}{open}; missing: {}",
                        p.scenes_accepted,
                        p.quadrant_counts,
                        p.missing.join("; ")
                    )
                };
                (p.ready, status, names, fracs, p.scenes_accepted as u32)
            }
        };
        CalibrationProgress {
            coverage_names: names,
            coverage_fractions: fracs,
            sample_unit: "scenes".into(),
            samples_accepted: accepted,
            samples_rejected: reasons.values().sum(),
            rejection_reasons: reasons.keys().cloned().collect(),
            rejection_counts: reasons.values().copied().collect(),
            ready,
            status,
            ..Default::default()
        }
    }

    fn solve(&mut self, ctx: &SolveContext) -> anyhow::Result<Solved<ExtrinsicCalibration>> {
        // A scene still being collected is evaluated now.
        if self.pending_scene() > 0 {
            self.close_building();
        }
        if self.cal.is_none() {
            let n = self.early_images.len();
            if n > 0 {
                *self.rejected.entry("camera_info_missing".to_string()).or_default() += n as u32;
                self.early_images.clear();
            }
            anyhow::bail!("no camera_info received: {n} images could not be searched for the ball");
        }
        let cal = self.cal.as_ref().ok_or_else(|| anyhow::anyhow!("no camera_info received"))?;
        let camera = *cal.camera();
        let rep = cal.solve().map_err(|e| anyhow::anyhow!("{e}"))?;
        let t = rep.camera_from_lidar;
        let cov_left = right_to_left_covariance(&t, &rep.covariance);
        let progress = cal.progress();
        let mut reasons: BTreeMap<String, u32> = self.rejected.clone();
        for (k, v) in &progress.rejections {
            *reasons.entry(k.to_string()).or_default() += *v as u32;
        }
        let mut rejection_reasons: Vec<String> = reasons.iter().map(|(k, v)| format!("{k}: {v}")).collect();
        for s in &rep.scenes {
            if let Some(why) = &s.rejected {
                rejection_reasons.push(format!("scene {} removed by the solver: {why}", s.index));
            }
        }
        let scenes = cal.scenes();
        let radius = self.cfg.radius_m;
        let mut notes = vec![
            format!(
                "sphere radius {radius:.4} m (configured); mean LiDAR free-radius fit {:.4} m",
                rep.mean_free_radius_m
            ),
            format!(
                "std translation [{:.4} {:.4} {:.4}] m, std rotation [{:.4} {:.4} {:.4}] deg",
                rep.std_translation_m.x,
                rep.std_translation_m.y,
                rep.std_translation_m.z,
                rep.std_rotation_rad.x.to_degrees(),
                rep.std_rotation_rad.y.to_degrees(),
                rep.std_rotation_rad.z.to_degrees()
            ),
            format!("reduced chi-square {:.3}", rep.chi2_reduced),
            format!("initial pose from {:?} (RANSAC over EPnP and Kabsch hypotheses)", rep.init_method),
        ];
        if let Some(l) = &rep.leave_one_out {
            notes.push(format!(
                "leave-one-scene-out spread: rotation max {:.4} deg rms {:.4} deg, translation max {:.4} m rms {:.4} m",
                l.max_rotation_rad.to_degrees(),
                l.rms_rotation_rad.to_degrees(),
                l.max_translation_m,
                l.rms_translation_m
            ));
        }
        for s in &rep.scenes {
            notes.push(format!(
                "scene {}: residual [{:+.2} {:+.2}] px{}",
                s.index,
                s.residual_px.x,
                s.residual_px.y,
                s.rejected.as_ref().map_or(String::new(), |w| format!(" (removed: {w})"))
            ));
        }
        if !rep.ready {
            notes.push(format!("solved before the ready gate passed: {}", rep.missing.join("; ")));
        }
        let mut warnings = Vec::new();
        if (rep.mean_free_radius_m - radius).abs() > 0.1 * radius {
            warnings.push(format!(
                "LiDAR free-radius fits average {:.3} m, configured sphere_radius_m is {radius:.3} m: check the radius",
                rep.mean_free_radius_m
            ));
        }
        if rep.reprojection_rms_px > 5.0 {
            warnings.push(format!("reprojection RMS {:.2} px is large", rep.reprojection_rms_px));
        }
        let stamp = ctx.stamp;
        let tf = calib_convert::tf::transform_stamped(&self.camera_frame, &self.lidar_frame, stamp, &t);
        let mut covariance = [0.0; 36];
        for i in 0..6 {
            for j in 0..6 {
                covariance[i * 6 + j] = cov_left[(i, j)];
            }
        }
        let result = ExtrinsicCalibration {
            header: Header { stamp, frame_id: self.camera_frame.clone() },
            transform: tf.clone(),
            covariance,
            observable: [true; 6],
            residual_rms: rep.reprojection_rms_px,
            residual_unit: "px".into(),
            observations_used: rep.used as u32,
            observations_rejected: (rep.rejected_by_solver + rep.rejected_in_collection) as u32,
            rejection_reasons,
            method: "sphere-target".into(),
            termination: format!("{:?}", rep.termination),
            notes,
            provenance: ctx.provenance.clone(),
        };
        let tr = t.translation.vector;
        let (roll, pitch, yaw) = rpy(&t);
        let summary = format!(
            "camera_from_lidar t = [{:.4} {:.4} {:.4}] m rpy = [{:.3} {:.3} {:.3}] deg; {} scenes used, {} removed; reprojection RMS {:.2} px",
            tr.x,
            tr.y,
            tr.z,
            roll.to_degrees(),
            pitch.to_degrees(),
            yaw.to_degrees(),
            rep.used,
            rep.rejected_by_solver,
            rep.reprojection_rms_px
        );
        let mut s = Solved::new(result, summary);
        s.warnings = warnings;
        s.transforms.push(tf);
        // Files: URDF joint, per-scene JSON, overlays.
        let urdf = format!(
            "<!-- camera_from_lidar from sphere_calibrator: parent = camera frame, child = LiDAR frame -->\n\
             <joint name=\"{c}_to_{l}\" type=\"fixed\">\n  <parent link=\"{c}\"/>\n  <child link=\"{l}\"/>\n  \
             <origin xyz=\"{:.6} {:.6} {:.6}\" rpy=\"{:.6} {:.6} {:.6}\"/>\n</joint>\n",
            tr.x,
            tr.y,
            tr.z,
            roll,
            pitch,
            yaw,
            c = self.camera_frame,
            l = self.lidar_frame
        );
        s.files.push(("urdf_joint.xml".into(), urdf.into_bytes()));
        let scene_json: Vec<serde_json::Value> = scenes
            .iter()
            .enumerate()
            .map(|(i, sc)| {
                let res = rep.scenes.iter().find(|r| r.index == i);
                serde_json::json!({
                    "index": i,
                    "stamp_s": sc.stamp_s,
                    "image_center_px": [sc.image.center_px.x, sc.image.center_px.y],
                    "image_depth_m": sc.image.center_cam_m.norm(),
                    "image_contour_rms_px": sc.image.rms_px,
                    "image_coverage": sc.image.coverage,
                    "lidar_center_m": [sc.lidar.center_m.x, sc.lidar.center_m.y, sc.lidar.center_m.z],
                    "lidar_free_radius_m": sc.lidar.free_radius_m,
                    "lidar_rms_m": sc.lidar.rms_m,
                    "sweeps": sc.sweeps,
                    "residual_px": res.map(|r| vec![r.residual_px.x, r.residual_px.y]),
                    "removed": res.and_then(|r| r.rejected.clone()),
                })
            })
            .collect();
        let doc = serde_json::json!({
            "camera_frame": self.camera_frame,
            "lidar_frame": self.lidar_frame,
            "reprojection_rms_px": rep.reprojection_rms_px,
            "mean_free_radius_m": rep.mean_free_radius_m,
            "leave_one_out": rep.leave_one_out.as_ref().map(|l| serde_json::json!({
                "max_rotation_deg": l.max_rotation_rad.to_degrees(),
                "rms_rotation_deg": l.rms_rotation_rad.to_degrees(),
                "max_translation_m": l.max_translation_m,
                "rms_translation_m": l.rms_translation_m,
            })),
            "scenes": scene_json,
        });
        s.files.push(("scenes.json".into(), serde_json::to_vec_pretty(&doc)?));
        let max_range = self.cfg.lidar.roi_max_range_m;
        let mut last_overlay = None;
        for (i, (k, sc)) in self.kept.iter().zip(scenes).enumerate() {
            if i >= self.max_overlays {
                break;
            }
            let img = draw_overlay(k, sc, &camera, &t, max_range);
            if let Ok(png) = calib_convert::image::encode_png(&img) {
                s.files.push((format!("overlay_scene_{i:02}.png"), png));
            }
            last_overlay = Some(img);
        }
        if let Some(img) = last_overlay {
            let mut msg = calib_convert::image::pixels_to_image(&img);
            msg.header = Header { stamp, frame_id: self.camera_frame.clone() };
            s.latched.push(Outgoing::latched("~/overlay", &msg)?);
        }
        self.last_report = Some(rep);
        Ok(s)
    }
}
