//! Shared helpers of the integration tests: synthetic scenes from calib-synth converted to
//! calib-sphere inputs.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)] // shared test helpers: panics are failures; not every test uses every helper

use calib_core::camera::{CameraModel, Pinhole};
use calib_sphere::{Image, PixelFormat, Sweep};
use calib_synth::sphere::{
    Ball, BeamModel, ImageRenderConfig, LidarErrorModel, LidarSensor, LidarWorld, render_balls, to_lidar, window_around,
};
use nalgebra::{Isometry3, Vector3};
use rand_chacha::ChaCha8Rng;

pub const RADIUS: f64 = 0.10;
pub const ORANGE: [u8; 3] = [230, 120, 30];
pub const ORANGE_HUE: f64 = 27.0;

pub fn camera() -> Pinhole {
    Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap()
}

pub fn to_image(r: &calib_synth::sphere::RenderedImage) -> Image {
    Image::new(r.width, r.height, PixelFormat::Rgb8, r.rgb.clone()).unwrap()
}

pub fn render(
    cam: &dyn CameraModel,
    balls: &[Ball],
    cfg: &ImageRenderConfig,
    rng: &mut ChaCha8Rng,
) -> (Image, Vec<Option<nalgebra::Vector2<f64>>>) {
    let r = render_balls(cam, balls, cfg, rng);
    (to_image(&r), r.centers_px)
}

pub fn ball(center_cam: Vector3<f64>) -> Ball {
    Ball { center_cam, radius_m: RADIUS, rgb: ORANGE }
}

/// `sweeps` static sweeps of one ball over a ground plane 1 m below the LiDAR.
pub fn lidar_sweeps(
    sensor: &LidarSensor,
    world: &LidarWorld,
    center_lidar: &Vector3<f64>,
    sweeps: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Sweep> {
    let win = window_around(center_lidar, RADIUS, 4f64.to_radians());
    (0..sweeps)
        .map(|k| {
            let s = sensor.sweep(world, k, Some(win), rng);
            Sweep { points: s.points, ray_ids: Some(s.ray_ids) }
        })
        .collect()
}

pub fn spinning32(errors: LidarErrorModel, seed: u64) -> LidarSensor {
    LidarSensor::new(BeamModel::spinning(32), errors, seed)
}

pub fn lidar_center(t: &Isometry3<f64>, c: &Vector3<f64>) -> Vector3<f64> {
    to_lidar(t, c)
}
