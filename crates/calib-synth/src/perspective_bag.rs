//! `calib synth perspective-*` scenarios written as rosbag2 MCAP bags, with ground truth as JSON in
//! the bag's custom_data (key `ground_truth`).
//!
//! - `perspective-rendered`: 8-bit grey images (640x480) of a rendered street (textured building
//!   facades, ground, clutter; [`crate::perspective::render_scene`], 2x2 supersampling, 2-grey-level
//!   noise) from a random viewpoint and yaw per view through a pinhole camera of vfov 60°, one view every 0.5 s with
//!   known roll and pitch, on `/camera/image_raw`, plus an uncalibrated `/camera/camera_info`
//!   (size only, K zero). Bad input mixed in: a blank frame (no lines), a frame with an
//!   unsupported encoding and a truncated frame. `perspective-rendered-division` and
//!   `-division-strong` render through a division camera (λ = −0.1, −0.25: curved lines);
//!   `perspective-rendered-zoom` multiplies the focal length by 1.3 half-way through (per-view
//!   `focal_px` in the ground truth).
//! - `perspective-fields`: external perspective fields (as a learned network would publish them)
//!   of a division camera (λ = −0.1, vfov 55°, 640x480) at 80x60 (scale 8) with 1° noise and
//!   10 % outliers: `/camera/fields/up` (32FC2), `/camera/fields/latitude` (32FC1, radians),
//!   `/camera/fields/up_confidence` and `/camera/fields/latitude_confidence` (32FC1), plus a
//!   `/camera/camera_info` with the image size. Bad input: one view whose up field has the wrong
//!   resolution and one whose latitude is all NaN.
use std::path::Path;

use calib_bag::{BagError, BagWriter, Qos, WriteOptions};
use calib_core::camera::{Camera, Division, Pinhole, up_from_roll_pitch};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{CameraInfo, Image};
use calib_msgs::std_msgs::Header;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::perspective::{
    FieldGrid, FieldNoise, PerspectiveFields, RenderSettings, SceneKind, build_scene, camera_from_world,
    perspective_fields, render_scene,
};

/// Scenarios this module writes: (name, what it holds).
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "perspective-rendered",
        "rendered 640x480 street-scene images, pinhole vfov 60 deg, 2 Hz, known roll/pitch; plus a blank, a wrongly encoded and a truncated frame",
    ),
    (
        "perspective-rendered-division",
        "as perspective-rendered through a division camera (lambda -0.1, vfov 60 deg): curved lines",
    ),
    (
        "perspective-rendered-division-strong",
        "as perspective-rendered through a division camera (lambda -0.25, vfov 60 deg)",
    ),
    ("perspective-rendered-zoom", "as perspective-rendered, but the camera zooms (focal x1.3) half-way through"),
    (
        "perspective-rendered-corridor",
        "as perspective-rendered in a corridor (tiled floor and ceiling, light panels, doors, striped posters)",
    ),
    ("perspective-rendered-boxes", "as perspective-rendered in a room with printed boxes, half of them at random yaw"),
    (
        "perspective-fields",
        "external up/latitude fields (32FC2/32FC1, 80x60 of 640x480) of a division camera (lambda -0.1), 1 deg noise, 10 % outliers; plus a wrong-resolution and a NaN view",
    ),
];

/// Image size of `perspective-rendered`.
pub const RENDERED_SIZE: (u32, u32) = (640, 480);
/// Vertical field of view of `perspective-rendered`, degrees.
pub const RENDERED_VFOV_DEG: f64 = 60.0;
/// Scene of the rendered scenarios but `-corridor` and `-boxes` (one scene per bag, a random
/// viewpoint and yaw per view).
pub const RENDERED_SCENE: SceneKind = SceneKind::Street;
/// View rate of both scenarios, Hz.
pub const VIEW_RATE_HZ: f64 = 2.0;
/// Division parameter of `perspective-rendered-division`.
pub const RENDERED_DIVISION_LAMBDA: f64 = -0.1;
/// Division parameter of `perspective-rendered-division-strong`.
pub const RENDERED_DIVISION_STRONG_LAMBDA: f64 = -0.25;
/// Focal factor applied half-way through `perspective-rendered-zoom`.
pub const RENDERED_ZOOM_FACTOR: f64 = 1.3;
/// Image size of `perspective-fields`.
pub const FIELDS_IMAGE_SIZE: (u32, u32) = (640, 480);
/// Field size of `perspective-fields` (scale 8).
pub const FIELDS_SIZE: (usize, usize) = (80, 60);
/// Division parameter of `perspective-fields` (normalised coordinates).
pub const FIELDS_LAMBDA: f64 = -0.1;
/// Vertical field of view of `perspective-fields`, degrees.
pub const FIELDS_VFOV_DEG: f64 = 55.0;
/// Noise of `perspective-fields`: 1° on both fields, 10 % outliers (the acceptance noise).
pub const FIELDS_NOISE: FieldNoise =
    FieldNoise { up_sigma_rad: 0.017453292519943295, latitude_sigma_rad: 0.017453292519943295, outlier_fraction: 0.1 };

const START_NS: i64 = 1_700_000_000_000_000_000;
const FRAME: &str = "camera_optical";

/// Write scenario `name` to `path`; `None` when `name` is not one of [`SCENARIOS`].
/// Returns the number of messages written.
pub fn write(name: &str, path: &Path, seed: u64, duration_s: Option<f64>) -> Option<Result<u64, BagError>> {
    match name {
        "perspective-rendered" => {
            Some(write_rendered(path, name, seed, duration_s.unwrap_or(6.0), 0.0, 1.0, RENDERED_SCENE))
        }
        "perspective-rendered-division" => Some(write_rendered(
            path,
            name,
            seed,
            duration_s.unwrap_or(6.0),
            RENDERED_DIVISION_LAMBDA,
            1.0,
            RENDERED_SCENE,
        )),
        "perspective-rendered-division-strong" => Some(write_rendered(
            path,
            name,
            seed,
            duration_s.unwrap_or(6.0),
            RENDERED_DIVISION_STRONG_LAMBDA,
            1.0,
            RENDERED_SCENE,
        )),
        "perspective-rendered-zoom" => {
            Some(write_rendered(path, name, seed, duration_s.unwrap_or(8.0), 0.0, RENDERED_ZOOM_FACTOR, RENDERED_SCENE))
        }
        "perspective-rendered-corridor" => {
            Some(write_rendered(path, name, seed, duration_s.unwrap_or(6.0), 0.0, 1.0, SceneKind::Corridor))
        }
        "perspective-rendered-boxes" => {
            Some(write_rendered(path, name, seed, duration_s.unwrap_or(6.0), 0.0, 1.0, SceneKind::Boxes))
        }
        "perspective-fields" => Some(write_fields(path, seed, duration_s.unwrap_or(4.0))),
        _ => None,
    }
}

fn header(ns: i64) -> Header {
    Header { stamp: Time::from_nanos(ns), frame_id: FRAME.into() }
}

/// CameraInfo with the image size only (K all zero: uncalibrated).
fn size_info(ns: i64, w: u32, h: u32) -> CameraInfo {
    CameraInfo {
        header: header(ns),
        width: w,
        height: h,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        ..Default::default()
    }
}

/// Roll and pitch of view `i` of `n`: pitch sweeps −20°..+20° (pitch diversity makes the focal
/// length observable), roll a seeded ±10°.
fn pose<R: Rng>(i: usize, n: usize, rng: &mut R) -> (f64, f64, f64) {
    let t = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.5 };
    let pitch = (-20.0 + 40.0 * t + rng.random_range(-3.0..3.0)).to_radians();
    let roll = rng.random_range(-10f64..10.0).to_radians();
    let yaw = rng.random_range(10f64..80.0).to_radians();
    (roll, pitch, yaw)
}

fn view_json(ns: i64, roll: f64, pitch: f64) -> serde_json::Value {
    let u = up_from_roll_pitch(roll, pitch);
    serde_json::json!({
        "stamp_ns": ns, "roll_rad": roll, "pitch_rad": pitch,
        "gravity_in_camera": [-u.x, -u.y, -u.z],
    })
}

fn write_rendered(
    path: &Path,
    name: &str,
    seed: u64,
    duration_s: f64,
    lambda: f64,
    zoom: f64,
    kind: SceneKind,
) -> Result<u64, BagError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = RENDERED_SIZE;
    let f = h as f64 / 2.0 / (RENDERED_VFOV_DEG.to_radians() / 2.0).tan();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let camera = |f: f64| -> Camera {
        let pin = Pinhole { fx: f, fy: f, cx, cy };
        if lambda == 0.0 { pin.into() } else { Division { k_matrix: pin, lambda }.into() }
    };
    let mut bw = BagWriter::create(path, WriteOptions::default())?;
    bw.add_topic("/camera/image_raw", "sensor_msgs/msg/Image", Qos::SENSOR)?;
    bw.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo", Qos::SENSOR)?;
    let n = ((duration_s * VIEW_RATE_HZ).round() as usize).max(1);
    let dt_ns = (1e9 / VIEW_RATE_HZ) as i64;
    let mut views = Vec::new();
    let mut bad = Vec::new();
    let scene = build_scene(kind, &mut rng);
    let settings = RenderSettings { width: w as usize, height: h as usize, ..RenderSettings::default() };
    for i in 0..n {
        let ns = START_NS + i as i64 * dt_ns;
        let (roll, pitch, _) = pose(i, n, &mut rng);
        let fi = if i >= n / 2 { f * zoom } else { f };
        let (position, yaw) = scene.random_viewpoint(&mut rng);
        let data =
            render_scene(&scene, &camera(fi), &camera_from_world(roll, pitch, yaw), &position, &settings, &mut rng);
        let img =
            Image { header: header(ns), height: h, width: w, encoding: "mono8".into(), is_bigendian: 0, step: w, data };
        bw.write("/camera/image_raw", ns as u64, &img)?;
        bw.write("/camera/camera_info", ns as u64, &size_info(ns, w, h))?;
        let mut vj = view_json(ns, roll, pitch);
        vj["focal_px"] = serde_json::json!(fi);
        views.push(vj);
        // Bad frames half-way between the good ones (outside the node's default rate limit).
        let bns = ns + dt_ns / 2;
        let bad_img = match i {
            1 => Some(("blank", Image { data: vec![128; (w * h) as usize], ..img.clone() })),
            3 => Some(("unsupported_encoding", Image { encoding: "yuv422_yuy2".into(), ..img.clone() })),
            5 => Some(("truncated", Image { data: img.data[..(w * h / 2) as usize].to_vec(), ..img.clone() })),
            _ => None,
        };
        if let Some((what, mut b)) = bad_img {
            b.header = header(bns);
            bw.write("/camera/image_raw", bns as u64, &b)?;
            bad.push(serde_json::json!({"stamp_ns": bns, "what": what}));
        }
    }
    let gt = serde_json::json!({
        "scenario": name, "seed": seed,
        "camera": { "model": if lambda == 0.0 { "pinhole" } else { "division" }, "focal_px": f,
                    "distortion": lambda, "cx_px": cx, "cy_px": cy,
                    "width": w, "height": h, "vfov_rad": RENDERED_VFOV_DEG.to_radians(),
                    "zoom_factor_after_half": zoom },
        "scene": format!("{kind:?}"),
        "views": views, "bad_frames": bad,
        "topics": { "image": "/camera/image_raw", "camera_info": "/camera/camera_info" },
    });
    bw.set_custom_data("ground_truth", &gt.to_string());
    let count = bw.message_count();
    bw.finish()?;
    Ok(count)
}

/// A float image: `channels` f32 per pixel, little-endian.
pub fn float_image(ns: i64, width: usize, height: usize, channels: usize, values: &[f32]) -> Image {
    let mut data = Vec::with_capacity(values.len() * 4);
    for v in values {
        data.extend_from_slice(&v.to_le_bytes());
    }
    Image {
        header: header(ns),
        height: height as u32,
        width: width as u32,
        encoding: if channels == 2 { "32FC2".into() } else { "32FC1".into() },
        is_bigendian: 0,
        step: (width * channels * 4) as u32,
        data,
    }
}

fn write_field_topics(bw: &mut BagWriter, ns: i64, f: &PerspectiveFields) -> Result<(), BagError> {
    let up: Vec<f32> = f.up.iter().flat_map(|u| [u[0], u[1]]).collect();
    bw.write("/camera/fields/up", ns as u64, &float_image(ns, f.width, f.height, 2, &up))?;
    bw.write("/camera/fields/latitude", ns as u64, &float_image(ns, f.width, f.height, 1, &f.latitude))?;
    bw.write("/camera/fields/up_confidence", ns as u64, &float_image(ns, f.width, f.height, 1, &f.up_confidence))?;
    bw.write(
        "/camera/fields/latitude_confidence",
        ns as u64,
        &float_image(ns, f.width, f.height, 1, &f.latitude_confidence),
    )?;
    Ok(())
}

fn write_fields(path: &Path, seed: u64, duration_s: f64) -> Result<u64, BagError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = FIELDS_IMAGE_SIZE;
    let f = h as f64 / 2.0 / (FIELDS_VFOV_DEG.to_radians() / 2.0).tan();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let cam: Camera = Division { k_matrix: Pinhole { fx: f, fy: f, cx, cy }, lambda: FIELDS_LAMBDA }.into();
    let grid = FieldGrid { image_width: w, image_height: h, field_width: FIELDS_SIZE.0, field_height: FIELDS_SIZE.1 };
    let mut bw = BagWriter::create(path, WriteOptions::default())?;
    for t in [
        "/camera/fields/up",
        "/camera/fields/latitude",
        "/camera/fields/up_confidence",
        "/camera/fields/latitude_confidence",
    ] {
        bw.add_topic(t, "sensor_msgs/msg/Image", Qos::SENSOR)?;
    }
    bw.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo", Qos::SENSOR)?;
    let n = ((duration_s * VIEW_RATE_HZ).round() as usize).max(1);
    let dt_ns = (1e9 / VIEW_RATE_HZ) as i64;
    let mut views = Vec::new();
    let mut bad = Vec::new();
    for i in 0..n {
        let ns = START_NS + i as i64 * dt_ns;
        let (roll, pitch, _) = pose(i, n, &mut rng);
        let fields = perspective_fields(&cam, &up_from_roll_pitch(roll, pitch), &grid, &FIELDS_NOISE, &mut rng);
        bw.write("/camera/camera_info", ns as u64, &size_info(ns, w, h))?;
        write_field_topics(&mut bw, ns, &fields)?;
        views.push(view_json(ns, roll, pitch));
        let bns = ns + dt_ns / 4;
        if i == 1 {
            // Up field at 40x30 while the stated scale says 80x60.
            let (fw, fh) = (FIELDS_SIZE.0 / 2, FIELDS_SIZE.1 / 2);
            let g2 = FieldGrid { field_width: fw, field_height: fh, ..grid };
            let small = perspective_fields(&cam, &up_from_roll_pitch(roll, pitch), &g2, &FIELDS_NOISE, &mut rng);
            write_field_topics(&mut bw, bns, &small)?;
            bad.push(serde_json::json!({"stamp_ns": bns, "what": "wrong_resolution"}));
        }
        if i == 2 {
            let nan = PerspectiveFields { latitude: vec![f32::NAN; fields.latitude.len()], ..fields.clone() };
            write_field_topics(&mut bw, bns, &nan)?;
            bad.push(serde_json::json!({"stamp_ns": bns, "what": "nan_latitude"}));
        }
    }
    let gt = serde_json::json!({
        "scenario": "perspective-fields", "seed": seed,
        "camera": { "model": "division", "focal_px": f, "distortion": FIELDS_LAMBDA, "cx_px": cx, "cy_px": cy,
                    "width": w, "height": h, "vfov_rad": FIELDS_VFOV_DEG.to_radians() },
        "field": { "width": FIELDS_SIZE.0, "height": FIELDS_SIZE.1, "scale": w as f64 / FIELDS_SIZE.0 as f64,
                   "up_sigma_rad": FIELDS_NOISE.up_sigma_rad, "latitude_sigma_rad": FIELDS_NOISE.latitude_sigma_rad,
                   "outlier_fraction": FIELDS_NOISE.outlier_fraction },
        "views": views, "bad_frames": bad,
    });
    bw.set_custom_data("ground_truth", &gt.to_string());
    let count = bw.message_count();
    bw.finish()?;
    Ok(count)
}
