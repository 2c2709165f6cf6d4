//! `calib synth sphere-*` scenarios written as rosbag2 MCAP bags, with ground truth as JSON in
//! the bag's custom_data (key `ground_truth`).
//!
//! Topics (the sphere_calibrator's defaults): `/image` (sensor_msgs/Image rgb8, plus one
//! image with an unsupported encoding), `/camera_info` (plumb_bob), `/points` (PointCloud2
//! x, y, z, intensity float32; plus one empty and one all-NaN cloud). Each scene: the ball
//! still for 0.5 s, one image and `sweeps` LiDAR sweeps at 10 Hz; after every fourth
//! scene one image without the ball (the ball was carried away).
use std::path::Path;

use calib_bag::{BagError, BagWriter, Qos, WriteOptions};
use calib_core::camera::{CameraModel, Pinhole, PlumbBob};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::sphere::{
    Ball, BeamModel, ImageRenderConfig, LidarErrorModel, LidarSensor, LidarWorld, default_camera_from_lidar,
    render_balls, scene_centres, to_lidar, window_around,
};

/// Scenarios this module writes: (name, what it holds).
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "sphere-basic",
        "ball r=0.2 m, 10 still scenes (1 image 320x240 + 5 sweeps of a 32-beam LiDAR, 1 cm zero-mean noise), bad inputs; truth camera_from_lidar",
    ),
    (
        "sphere-realistic",
        "as sphere-basic with the realistic LiDAR errors (per-beam range/elevation bias, dropouts, outliers, mixed pixels), 12 scenes",
    ),
];

/// Settings of a sphere scenario.
#[derive(Clone, Debug)]
pub struct SphereBagConfig {
    /// Seed.
    pub seed: u64,
    /// Scenes.
    pub scenes: usize,
    /// Sweeps per scene.
    pub sweeps: usize,
    /// LiDAR errors.
    pub errors: LidarErrorModel,
    /// Ball radius, m.
    pub radius_m: f64,
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Focal length, px.
    pub focal_px: f64,
    /// Radial distortion k1, k2 (plumb_bob).
    pub k12: (f64, f64),
    /// Start, ns since the epoch.
    pub start_ns: u64,
}

impl SphereBagConfig {
    /// The `sphere-basic` settings.
    pub fn basic(seed: u64) -> Self {
        Self {
            seed,
            scenes: 10,
            sweeps: 5,
            errors: LidarErrorModel::zero_mean(0.01),
            radius_m: 0.2,
            width: 320,
            height: 240,
            focal_px: 300.0,
            k12: (-0.05, 0.01),
            start_ns: 1_700_000_000_000_000_000,
        }
    }
}

/// Hue of the rendered ball, degrees (RGB 230, 120, 30).
pub const BALL_HUE_DEG: f64 = 27.0;
const BALL_RGB: [u8; 3] = [230, 120, 30];

fn stamp(ns: u64) -> Time {
    Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
}

fn cloud(ns: u64, points: &[Vector3<f64>]) -> PointCloud2 {
    let mut data = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in [p.x as f32, p.y as f32, p.z as f32, 50.0f32] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let f = |name: &str, offset, datatype| PointField { name: name.into(), offset, datatype, count: 1 };
    PointCloud2 {
        header: Header { stamp: stamp(ns), frame_id: "lidar".into() },
        height: 1,
        width: points.len() as u32,
        fields: vec![
            f("x", 0, PointField::FLOAT32),
            f("y", 4, PointField::FLOAT32),
            f("z", 8, PointField::FLOAT32),
            f("intensity", 12, PointField::FLOAT32),
        ],
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * points.len() as u32,
        data,
        is_dense: false,
    }
}

fn map_err(e: impl std::fmt::Display) -> BagError {
    BagError::UnknownType(format!("sphere scenario: {e}"))
}

/// Writes a sphere scenario; returns the number of messages.
pub fn write_config(path: &Path, cfg: &SphereBagConfig) -> Result<u64, BagError> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let truth = default_camera_from_lidar();
    let (w, h) = (cfg.width, cfg.height);
    let (cx, cy) = (w as f64 / 2.0 - 0.5, h as f64 / 2.0 - 0.5);
    let pin = Pinhole::new(cfg.focal_px, cfg.focal_px, cx, cy).map_err(map_err)?;
    let cam = PlumbBob::new(pin, [cfg.k12.0, cfg.k12.1, 0.0, 0.0, 0.0]).map_err(map_err)?;
    let sensor = LidarSensor::new(BeamModel::spinning(32), cfg.errors.clone(), cfg.seed.wrapping_add(1000));
    let rcfg = ImageRenderConfig { width: w, height: h, noise_sigma: 2.0, ..ImageRenderConfig::default() };
    // Scene centres: in both fields of view, LiDAR x > 0.8 m.
    let mut centres = Vec::new();
    let mut tries = 0;
    while centres.len() < cfg.scenes && tries < 10_000 {
        tries += 1;
        let Some(c) = scene_centres(1 + centres.len(), (1.2, 3.0), 24.0, 0.75, &mut rng).pop() else { continue };
        let cl = to_lidar(&truth, &c);
        let px = cam.project(&c);
        let rho = cfg.focal_px * cfg.radius_m / c.norm();
        let inside = px.is_some_and(|p| {
            p.x > 1.3 * rho + 6.0
                && p.y > 1.3 * rho + 6.0
                && p.x < w as f64 - 1.3 * rho - 6.0
                && p.y < h as f64 - 1.3 * rho - 6.0
        });
        if cl.x > 0.8 && inside {
            centres.push(c);
        }
    }
    let mut wr = BagWriter::create(path, WriteOptions::default())?;
    wr.add_topic("/image", "sensor_msgs/msg/Image", Qos::SENSOR)?;
    wr.add_topic("/camera_info", "sensor_msgs/msg/CameraInfo", Qos::SENSOR)?;
    wr.add_topic("/points", "sensor_msgs/msg/PointCloud2", Qos::SENSOR)?;
    let info = |ns: u64| CameraInfo {
        header: Header { stamp: stamp(ns), frame_id: "camera_optical".into() },
        height: h as u32,
        width: w as u32,
        distortion_model: "plumb_bob".into(),
        d: vec![cfg.k12.0, cfg.k12.1, 0.0, 0.0, 0.0],
        k: [cfg.focal_px, 0.0, cx, 0.0, cfg.focal_px, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [cfg.focal_px, 0.0, cx, 0.0, 0.0, cfg.focal_px, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    };
    let image = |ns: u64, rgb: Vec<u8>, encoding: &str| Image {
        header: Header { stamp: stamp(ns), frame_id: "camera_optical".into() },
        height: h as u32,
        width: w as u32,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: (w * 3) as u32,
        data: rgb,
    };
    let mut t = cfg.start_ns;
    let mut truth_px = Vec::new();
    for (k, c) in centres.iter().enumerate() {
        wr.write("/camera_info", t, &info(t))?;
        let ball = Ball { center_cam: *c, radius_m: cfg.radius_m, rgb: BALL_RGB };
        let cl = to_lidar(&truth, c);
        let world = LidarWorld::ball(cl, cfg.radius_m, Some(1.5));
        let win = window_around(&cl, cfg.radius_m, 6f64.to_radians());
        for i in 0..1u64 {
            let ti = t + i * 250_000_000;
            let r = render_balls(&cam, std::slice::from_ref(&ball), &rcfg, &mut rng);
            if i == 0 {
                truth_px.push(r.centers_px.first().copied().flatten().map(|p| [p.x, p.y]));
            }
            wr.write("/image", ti, &image(ti, r.rgb, "rgb8"))?;
        }
        for s in 0..cfg.sweeps {
            let ts = t + 20_000_000 + s as u64 * 100_000_000;
            let sw = sensor.sweep(&world, s, Some(win), &mut rng);
            wr.write("/points", ts, &cloud(ts, &sw.points))?;
        }
        // Bad inputs, each once: an empty cloud, an all-NaN cloud, an unsupported encoding.
        let tb = t + 600_000_000;
        match k {
            2 => wr.write("/points", tb, &cloud(tb, &[]))?,
            4 => wr.write("/points", tb, &cloud(tb, &[Vector3::new(f64::NAN, 0.0, 0.0); 10]))?,
            6 => {
                let mut m = image(tb, vec![0; w * h * 2], "bayer_rggb16");
                m.step = (w * 2) as u32;
                wr.write("/image", tb, &m)?
            }
            _ => {}
        }
        // The ball is carried away: now and then an image without it.
        if k % 4 == 1 {
            let te = t + 800_000_000;
            let r = render_balls(&cam, &[], &rcfg, &mut rng);
            wr.write("/image", te, &image(te, r.rgb, "rgb8"))?;
        }
        t += 1_000_000_000;
    }
    let q = truth.rotation.coords;
    let tr = truth.translation.vector;
    let gt = serde_json::json!({
        "scenario": "sphere",
        "camera_frame": "camera_optical",
        "lidar_frame": "lidar",
        "camera_from_lidar": {"translation": [tr.x, tr.y, tr.z], "quaternion_xyzw": [q.x, q.y, q.z, q.w]},
        "radius_m": cfg.radius_m,
        "scenes": centres.len(),
        "sweeps_per_scene": cfg.sweeps,
        "lidar_range_sigma_m": cfg.errors.range_sigma_m,
        "lidar_beam_range_bias_sigma_m": cfg.errors.beam_range_bias_sigma_m,
        "image_noise_sigma": rcfg.noise_sigma,
        "ball_hue_deg": BALL_HUE_DEG,
        "ball_centres_camera_m": centres.iter().map(|c| [c.x, c.y, c.z]).collect::<Vec<_>>(),
        "ball_centres_px": truth_px,
        "bad_inputs": {"cloud_empty": 2, "image_unsupported_encoding": 1, "no_ball_images": centres.len().div_ceil(4)},
    });
    wr.set_custom_data("ground_truth", &gt.to_string());
    let n = wr.message_count();
    wr.finish()?;
    Ok(n)
}

/// Write scenario `name` to `path`; `None` when `name` is not one of [`SCENARIOS`].
/// Returns the number of messages written.
pub fn write(name: &str, path: &Path, seed: u64, duration_s: Option<f64>) -> Option<Result<u64, BagError>> {
    // One scene per second: a duration sets the number of scenes.
    let scenes = |default: usize| duration_s.map_or(default, |d| (d.round() as usize).clamp(4, 200));
    match name {
        "sphere-basic" => {
            let cfg = SphereBagConfig { scenes: scenes(10), ..SphereBagConfig::basic(seed) };
            Some(write_config(path, &cfg))
        }
        "sphere-realistic" => {
            let cfg = SphereBagConfig {
                scenes: scenes(12),
                errors: LidarErrorModel::realistic(0.01),
                ..SphereBagConfig::basic(seed)
            };
            Some(write_config(path, &cfg))
        }
        _ => None,
    }
}
