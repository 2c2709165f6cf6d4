//! Accuracy of the classical fields on rendered man-made scenes (street, corridor, room with
//! boxes; `calib_synth::perspective::render_scene`), per frame and through the joint solve,
//! with the render and extraction times.
//!
//! `cargo run --profile test -p calib-perspective --example rendered_study -- \
//!     [street|corridor|boxes|all] [pinhole|division|simple_radial|ucm] [distortion] [views] [seed] [out_dir]`
//!
//! The distortion is the model's parameter (division λ, Brown k1, UCM ξ); the fitted model is the
//! rendering model (pinhole fit for `pinhole`). With `out_dir`, each view is written as a PGM.
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary: abort loudly
use std::time::Instant;

use calib_core::camera::{Camera, Division, Pinhole, SimpleRadial, Ucm};
use calib_perspective::classical::{ClassicalConfig, GrayImage, extract_fields};
use calib_perspective::{Calibrator, Config, FieldModel};
use calib_synth::perspective::{RenderSettings, SceneKind, build_scene, render_view};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let kinds = match a.get(1).map(String::as_str) {
        Some("street") => vec![SceneKind::Street],
        Some("corridor") => vec![SceneKind::Corridor],
        Some("boxes") => vec![SceneKind::Boxes],
        _ => vec![SceneKind::Street, SceneKind::Corridor, SceneKind::Boxes],
    };
    let model_name = a.get(2).cloned().unwrap_or_else(|| "pinhole".into());
    let k: f64 = a.get(3).map_or(0.0, |s| s.parse().unwrap());
    let views: usize = a.get(4).map_or(5, |s| s.parse().unwrap());
    let seed: u64 = a.get(5).map_or(1, |s| s.parse().unwrap());
    let out_dir = a.get(6).cloned();
    let (w, h) = (640usize, 480usize);
    let f = 240.0 / 30f64.to_radians().tan();
    let pin = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 };
    let (camera, model): (Camera, FieldModel) = match model_name.as_str() {
        "division" => (Division { k_matrix: pin, lambda: k }.into(), FieldModel::Division),
        "simple_radial" => (SimpleRadial { k_matrix: pin, k }.into(), FieldModel::SimpleRadial),
        "ucm" => (Ucm { k_matrix: pin, xi: k }.into(), FieldModel::Ucm),
        _ => (pin.into(), FieldModel::Pinhole),
    };
    let cfg =
        ClassicalConfig { model, estimate_distortion: model != FieldModel::Pinhole, ..ClassicalConfig::default() };
    let settings = RenderSettings::default();
    println!("camera {model_name} f {f:.2} k {k}; {views} views per scene, seed {seed}");
    let (mut t_render, mut t_extract, mut frames) = (0.0, 0.0, 0usize);
    for kind in kinds {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = build_scene(kind, &mut rng);
        let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap();
        let mut truth = Vec::new();
        for v in 0..views {
            let roll = rng.random_range(-15f64..15.0).to_radians();
            let pitch = rng.random_range(-25f64..25.0).to_radians();
            let t0 = Instant::now();
            let view = render_view(&scene, &camera, roll, pitch, &settings, &mut rng);
            let tr = t0.elapsed().as_secs_f64() * 1e3;
            if let Some(d) = &out_dir {
                let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
                pgm.extend_from_slice(&view.image);
                std::fs::write(format!("{d}/{kind:?}_{model_name}_{seed}_{v}.pgm"), pgm).unwrap();
            }
            let img = GrayImage::from_u8(w, h, &view.image).unwrap();
            let t1 = Instant::now();
            let r = extract_fields(&img, &cfg, &mut ChaCha8Rng::seed_from_u64(seed + v as u64));
            let te = t1.elapsed().as_secs_f64() * 1e3;
            t_render += tr;
            t_extract += te;
            frames += 1;
            match r {
                Ok(o) => {
                    let g = o.up_in_camera.map_or(f64::NAN, |u| angle_deg(&u, &view.up_in_camera));
                    println!(
                        "{kind:?} view {v}: roll {:6.2} pitch {:6.2} yaw {:7.1}: {} segs, axes {:?}, f {:7.2} ({:+.2} %, own {}, rel σ {:.4}), k {:+.4}, gravity err {g:.3}°, rms {:.2} px; render {tr:.0} ms, extract {te:.1} ms",
                        roll.to_degrees(),
                        pitch.to_degrees(),
                        view.yaw.to_degrees(),
                        o.segments.len(),
                        o.axis_segments,
                        o.focal_px.unwrap_or(f64::NAN),
                        (o.focal_px.unwrap_or(f64::NAN) / f - 1.0) * 100.0,
                        o.focal_from_frame,
                        o.focal_rel_sigma,
                        o.distortion,
                        o.rms_px,
                    );
                    if cal.push(&o.observation).is_ok() {
                        truth.push(view.up_in_camera);
                    }
                }
                Err(e) => println!("{kind:?} view {v}: {e}; render {tr:.0} ms, extract {te:.1} ms"),
            }
        }
        match cal.solve() {
            Ok(rep) => {
                let fe = rep.estimate.focal_px.unwrap_or(f64::NAN);
                let worst = rep
                    .estimate
                    .views
                    .iter()
                    .zip(&truth)
                    .map(|(e, t)| angle_deg(&e.up_in_camera, t))
                    .fold(0.0, f64::max);
                println!(
                    "{kind:?} joint over {} views: f {fe:.2} ({:+.2} %), k {:+.4}, worst gravity {worst:.3}°, {:?}",
                    truth.len(),
                    (fe / f - 1.0) * 100.0,
                    rep.estimate.distortion,
                    rep.termination
                );
            }
            Err(e) => println!("{kind:?} joint: {e}"),
        }
    }
    println!(
        "mean render {:.0} ms, mean extraction {:.1} ms per 640x480 frame over {frames} frames",
        t_render / frames.max(1) as f64,
        t_extract / frames.max(1) as f64
    );
}
