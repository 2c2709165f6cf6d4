//! Diagnostics on the real SphereCalib example 3 images: every image candidate with its
//! outcome, for a focal scale given as the first argument (default 1).
//! `cargo run -p calib-sphere --example real_debug -- 0.4 C1`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr, clippy::print_stdout)]
use std::path::Path;

use calib_core::camera::Pinhole;
use calib_sphere::{DetectorConfig, Image, LidarConfig, PixelFormat, Sweep, detect_sphere_candidates};
use nalgebra::Vector3;
use rand::SeedableRng;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scale: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let camname = args.get(2).cloned().unwrap_or_else(|| "C1".into());
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/spherecalib/examples/example3");
    let (fx, fy, u0, v0) = if camname == "C1" {
        (4531.309970455, 4528.795889127, 657.8552390521, 618.0051258836)
    } else {
        (4548.395994170, 4544.407819680, 704.2156663100, 610.2315252000)
    };
    let cam = Pinhole::new(fx * scale, fy * scale, u0 - 1.0, v0 - 1.0).unwrap();
    let cfg = DetectorConfig {
        radius_m: 0.3,
        min_depth_m: std::env::var("DMIN").ok().and_then(|s| s.parse().ok()).unwrap_or(1.5),
        max_depth_m: std::env::var("DMAX").ok().and_then(|s| s.parse().ok()).unwrap_or(4.5),
        max_rms_px: 1.5,
        inlier_px: 2.0,
        max_seeds: std::env::var("SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(6),
        expect_damage: std::env::var("DAMAGE").is_ok(),
        search_window: std::env::var("WIN").ok().map(|w| {
            let v: Vec<f64> = w.split(',').filter_map(|t| t.parse().ok()).collect();
            (nalgebra::Vector2::new(v[0], v[1]), v[2])
        }),
        ..DetectorConfig::default()
    };
    let lcfg = LidarConfig {
        radius_m: 0.3,
        roi_min_x_m: None,
        roi_max_range_m: 15.0,
        inlier_m: 0.03,
        ..LidarConfig::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let only: Option<usize> = std::env::var("SCENE").ok().and_then(|s| s.parse().ok());
    for s in 1..=8 {
        if only.is_some_and(|o| o != s) {
            continue;
        }
        let img = image::open(dir.join(format!("data2D/{camname}_S{s}.png"))).unwrap().to_rgb8();
        let (w, h) = img.dimensions();
        let img = Image::new(w as usize, h as usize, PixelFormat::Rgb8, img.into_raw()).unwrap();
        let t0 = std::time::Instant::now();
        let res = detect_sphere_candidates(&img, &cam, &cfg, &mut rng);
        let dt = t0.elapsed().as_secs_f64();
        let text = std::fs::read_to_string(dir.join(format!("data3D/L1_S{s}.xyz"))).unwrap();
        let points: Vec<Vector3<f64>> = text
            .lines()
            .filter_map(|l| {
                let v: Vec<f64> = l.split_whitespace().filter_map(|t| t.parse().ok()).collect();
                (v.len() >= 3).then(|| Vector3::new(v[0], v[1], v[2]))
            })
            .collect();
        let lid = calib_sphere::detect_lidar_sphere(&[Sweep { points, ray_ids: None }], &lcfg, &mut rng);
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
