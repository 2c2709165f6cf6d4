//! Classical extraction end to end on a rendered Manhattan scene (pinhole).
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
use calib_core::camera::{Camera, Pinhole, up_from_roll_pitch};
use calib_perspective::classical::{ClassicalConfig, GrayImage, extract_fields};
use calib_perspective::{Calibrator, Config, Error};
use calib_synth::perspective::{camera_from_world, render_manhattan};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn recovers_focal_and_gravity_from_a_rendered_scene() {
    let f = 240.0 / 30f64.to_radians().tan(); // vfov 60°
    let cam: Camera = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into();
    let (roll, pitch) = (5f64.to_radians(), 15f64.to_radians());
    let r = camera_from_world(roll, pitch, 35f64.to_radians());
    assert!((r * nalgebra::Vector3::new(0.0, -1.0, 0.0) - up_from_roll_pitch(roll, pitch)).norm() < 1e-12);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let img = render_manhattan(&cam, &r, 640, 480, 60, &mut rng);
    let img = GrayImage::from_u8(640, 480, &img).unwrap();
    let out = extract_fields(&img, &ClassicalConfig::default(), &mut rng).unwrap();
    assert!(out.segments.len() >= 20, "{} segments", out.segments.len());
    // Rendered 2-px strokes: VP-based focal within 5 %, gravity within 1° (prototype: 512–524
    // px for f = 520 and 0.01–0.11° gravity).
    let fe = out.focal_px.unwrap();
    assert!((fe / f - 1.0).abs() < 0.05, "focal {fe} vs {f}");
    let ue = out.up_in_camera.unwrap();
    assert!(ue.dot(&up_from_roll_pitch(roll, pitch)).acos().to_degrees() < 1.0);
    let mut cal = Calibrator::new(Config::default()).unwrap();
    cal.push(&out.observation).unwrap();
    let rep = cal.solve().unwrap();
    let fs = rep.estimate.focal_px.unwrap();
    assert!((fs / f - 1.0).abs() < 0.05, "solver focal {fs} vs {f}");
    let g = rep.estimate.views[0].up_in_camera.dot(&up_from_roll_pitch(roll, pitch)).acos().to_degrees();
    assert!(g < 1.0, "gravity error {g}°");
}

#[test]
fn blank_image_reports_no_lines() {
    let img = GrayImage::from_u8(64, 48, &[128; 64 * 48]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    assert!(matches!(
        extract_fields(&img, &ClassicalConfig::default(), &mut rng),
        Err(Error::TooFewSegments { found: 0, .. })
    ));
    assert!(GrayImage::from_u8(64, 48, &[0; 10]).is_err());
}
