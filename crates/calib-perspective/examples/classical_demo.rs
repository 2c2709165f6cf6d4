//! Classical extraction on rendered Manhattan scenes (640x480, vfov 60°): per-frame focal,
//! distortion and gravity, then the joint solve over the frames.
//!
//! `cargo run --profile test -p calib-perspective --example classical_demo -- [frames] [lambda] [segments|model] [seed] [alternation_tolerance]`
//! (lambda: division parameter of the rendering camera; 0 renders and fits a pinhole).
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on generated data: abort loudly
use calib_core::camera::{Camera, Division, Pinhole, up_from_roll_pitch};
use calib_perspective::classical::{ClassicalConfig, ExtractionHint, GrayImage, UpFieldMode, extract_fields_with};
use calib_perspective::{Calibrator, Config, FieldModel};
use calib_synth::perspective::{camera_from_world, render_manhattan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// User + system CPU seconds of this process (Linux /proc, 100 Hz ticks).
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let frames: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    let lambda: f64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let mode = if a.get(3).is_some_and(|s| s == "segments") { UpFieldMode::Segments } else { UpFieldMode::Model };
    let seed: u64 = a.get(4).and_then(|s| s.parse().ok()).unwrap_or(7);
    let f = 240.0 / 30f64.to_radians().tan();
    let pin = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 };
    let (cam, model): (Camera, FieldModel) = if lambda == 0.0 {
        (pin.into(), FieldModel::Pinhole)
    } else {
        (Division { k_matrix: pin, lambda }.into(), FieldModel::Division)
    };
    // Optional 5th argument: the alternation tolerance (0 runs every alternation round).
    let tol: f64 = a.get(5).and_then(|s| s.parse().ok()).unwrap_or(ClassicalConfig::default().alternation_tolerance);
    let cfg = ClassicalConfig {
        model,
        estimate_distortion: lambda != 0.0,
        up_field: mode,
        alternation_tolerance: tol,
        ..ClassicalConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap();
    let mut truth = Vec::new();
    let mut ms = Vec::new();
    let mut cpu = 0.0;
    for i in 0..frames {
        let (roll, pitch, yaw) = (
            rng.random_range(-15f64..15.0).to_radians(),
            rng.random_range(-25f64..25.0).to_radians(),
            rng.random_range(10f64..80.0).to_radians(),
        );
        let img = render_manhattan(&cam, &camera_from_world(roll, pitch, yaw), 640, 480, 60, &mut rng);
        let img = GrayImage::from_u8(640, 480, &img).unwrap();
        let t = std::time::Instant::now();
        let c0 = cpu_seconds();
        let out = match extract_fields_with(&img, &cfg, &ExtractionHint::default(), &mut rng) {
            Ok(o) => o,
            Err(e) => {
                println!("frame {i}: {e}");
                continue;
            }
        };
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        cpu += cpu_seconds() - c0;
        let u = up_from_roll_pitch(roll, pitch);
        let g = out.up_in_camera.map(|ue| ue.dot(&u).clamp(-1.0, 1.0).acos().to_degrees());
        println!(
            "frame {i}: r {:.1} p {:.1}: {} segments, axes {:?}, rms {:.2} px, f {:.1} (rel sigma {:.4}) (true {f:.1}, own {}), k {:.3} (true {lambda}), gravity error {:.3} deg",
            roll.to_degrees(),
            pitch.to_degrees(),
            out.segments.len(),
            out.axis_segments,
            out.rms_px,
            out.focal_px.unwrap_or(f64::NAN),
            out.focal_rel_sigma,
            out.focal_from_frame,
            out.distortion,
            g.unwrap_or(f64::NAN)
        );
        let mut one = Calibrator::new(Config { model, ..Config::default() }).unwrap();
        if one.push(&out.observation).is_ok()
            && let Ok(r1) = one.solve()
        {
            println!(
                "    single-view solve: f {:.1} sigma {:.2} px, gravity sigma {:.3} deg",
                r1.estimate.focal_px.unwrap_or(f64::NAN),
                r1.uncertainty.as_ref().map_or(f64::NAN, |u| u.focal_px),
                r1.uncertainty.as_ref().map_or(f64::NAN, |u| u.views[0].gravity_rad.to_degrees())
            );
        }
        if cal.push(&out.observation).is_ok() {
            truth.push(u);
        }
    }
    println!("extraction CPU time {:.1} ms per frame (mean, 10 ms ticks)", cpu * 1e3 / ms.len().max(1) as f64);
    ms.sort_by(f64::total_cmp);
    println!(
        "extraction wall time median {:.1} ms per 640x480 frame (max {:.1})",
        ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN),
        ms.last().copied().unwrap_or(f64::NAN)
    );
    let r = cal.solve().unwrap();
    let errs: Vec<f64> = r
        .estimate
        .views
        .iter()
        .zip(&truth)
        .map(|(v, u)| v.up_in_camera.dot(u).clamp(-1.0, 1.0).acos().to_degrees())
        .collect();
    println!(
        "joint ({} views): focal {:.2} (true {f:.2}, {:+.2} %) sigma {:?}, k {:.4} (true {lambda}), gravity errors {:?} deg, {:?}",
        truth.len(),
        r.estimate.focal_px.unwrap_or(f64::NAN),
        (r.estimate.focal_px.unwrap_or(f64::NAN) / f - 1.0) * 100.0,
        r.uncertainty.as_ref().map(|u| u.focal_px),
        r.estimate.distortion,
        errs.iter().map(|e| (e * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
        r.observability
    );
}
