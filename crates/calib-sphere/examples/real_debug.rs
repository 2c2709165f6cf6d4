//! Diagnostics on the real SphereCalib example 3 images: every image candidate with its
//! outcome, for a focal scale given as the first argument (default 1).
//! `cargo run -p calib-sphere --example real_debug -- 0.4 C1`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr, clippy::print_stdout)]
use std::path::Path;

use calib_sphere::detect_sphere_candidates;
use rand::SeedableRng;

#[path = "../tests/common/spherecalib.rs"]
mod spherecalib;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scale: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let camname = args.get(2).cloned().unwrap_or_else(|| "C1".into());
    let dir = spherecalib::example3(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let cam_no = if camname == "C1" { 1 } else { 2 };
    let cam = spherecalib::camera_scaled(cam_no, scale);
    let base = spherecalib::detector_config();
    let env = |k: &str| std::env::var(k).ok().and_then(|s| s.parse::<f64>().ok());
    let cfg = calib_sphere::DetectorConfig {
        min_depth_m: env("DMIN").unwrap_or(base.min_depth_m),
        max_depth_m: env("DMAX").unwrap_or(base.max_depth_m),
        max_seeds: env("SEEDS").map_or(base.max_seeds, |v| v as usize),
        expect_damage: std::env::var("DAMAGE").is_ok(),
        search_window: std::env::var("WIN").ok().map(|w| {
            let v: Vec<f64> = w.split(',').filter_map(|t| t.parse().ok()).collect();
            (nalgebra::Vector2::new(v[0], v[1]), v[2])
        }),
        ..base
    };
    let lcfg = spherecalib::lidar_config();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let only: Option<usize> = std::env::var("SCENE").ok().and_then(|s| s.parse().ok());
    for s in 1..=8 {
        if only.is_some_and(|o| o != s) {
            continue;
        }
        let img = image::open(spherecalib::image_path(&dir, cam_no, s)).unwrap().to_rgb8();
        let (w, h) = img.dimensions();
        let img =
            calib_sphere::Image::new(w as usize, h as usize, calib_sphere::PixelFormat::Rgb8, img.into_raw()).unwrap();
        let t0 = std::time::Instant::now();
        let res = detect_sphere_candidates(&img, &cam, &cfg, &mut rng);
        let dt = t0.elapsed().as_secs_f64();
        let lid = calib_sphere::detect_lidar_sphere(&[spherecalib::sweep(&dir, s)], &lcfg, &mut rng);
        let lr = lid.as_ref().map(|d| d.center_m.norm()).unwrap_or(f64::NAN);
        println!("scene {s}: {} candidates in {dt:.2} s; lidar range {lr:.3} m", res.len());
        for r in res {
            match r {
                Ok(d) => println!(
                    "  ok: centre px {:.1?} depth {:.3} (lidar/image {:.3}) rms {:.2} cov {:.2} a/b {:.3} semi-minor {:.1} inl {} edges {}",
                    d.center_px,
                    d.center_cam_m.norm(),
                    lr / d.center_cam_m.norm(),
                    d.rms_px,
                    d.coverage,
                    d.ellipse_undistorted.axis_ratio(),
                    d.ellipse_undistorted.semi_minor,
                    d.inliers,
                    d.edge_points
                ),
                Err(e) => println!("  rejected: {e}"),
            }
        }
    }
}
