//! Classical extraction on rendered Manhattan scenes (pinhole, vfov 60°, 640x480): per-frame
//! VP focal and gravity, then the joint solve over the frames.
//!
//! `cargo run --release -p calib-perspective --example classical_demo -- [frames]`
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on generated data: abort loudly
use calib_core::camera::{Camera, Pinhole, up_from_roll_pitch};
use calib_perspective::classical::{ClassicalConfig, GrayImage, extract_fields};
use calib_perspective::{Calibrator, Config};
use calib_synth::perspective::{camera_from_world, render_manhattan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let frames: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let f = 240.0 / 30f64.to_radians().tan();
    let cam: Camera = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut cal = Calibrator::new(Config::default()).unwrap();
    let mut truth = Vec::new();
    let mut ms = 0.0;
    for i in 0..frames {
        let (roll, pitch, yaw) = (
            rng.random_range(-15f64..15.0).to_radians(),
            rng.random_range(-25f64..25.0).to_radians(),
            rng.random_range(0f64..90.0).to_radians(),
        );
        let img = render_manhattan(&cam, &camera_from_world(roll, pitch, yaw), 640, 480, 60, &mut rng);
        let img = GrayImage::from_u8(640, 480, &img).unwrap();
        let t = std::time::Instant::now();
        let out = match extract_fields(&img, &ClassicalConfig::default(), &mut rng) {
            Ok(o) => o,
            Err(e) => {
                println!("frame {i}: {e}");
                continue;
            }
        };
        ms += t.elapsed().as_secs_f64() * 1e3;
        let u = up_from_roll_pitch(roll, pitch);
        let g = out.up_in_camera.map(|ue| ue.dot(&u).clamp(-1.0, 1.0).acos().to_degrees());
        println!(
            "frame {i}: {} segments, VP focal {:?} (true {f:.1}), gravity error {:?} deg",
            out.segments.len(),
            out.focal_px.map(|v| (v * 10.0).round() / 10.0),
            g
        );
        if cal.push(&out.observation).is_ok() {
            truth.push(u);
        }
    }
    println!("extraction wall time {:.1} ms per 640x480 frame (loaded machine)", ms / frames as f64);
    let r = cal.solve().unwrap();
    let worst = r
        .estimate
        .views
        .iter()
        .zip(&truth)
        .map(|(v, u)| v.up_in_camera.dot(u).clamp(-1.0, 1.0).acos().to_degrees())
        .fold(0.0, f64::max);
    println!(
        "joint: focal {:?} (true {f:.1}) sigma {:?}, worst gravity error {worst:.3} deg, {:?}",
        r.estimate.focal_px,
        r.uncertainty.as_ref().map(|u| u.focal_px),
        r.observability
    );
}
