//! Monte-Carlo accuracy study (bigger than the tests): `N` seeds of 10 synthetic scenes
//! (rendered 1280x720 image + 32-beam LiDAR sweeps) per LiDAR error model, through the
//! Calibrator; prints median / p90 rotation and translation errors against the ground truth,
//! the errors normalised by the reported standard deviations, and the reprojection RMS.
//! `cargo run --release -p calib-sphere --example accuracy_study -- 10`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout, clippy::print_stderr)]
#[path = "../tests/common/mod.rs"]
mod common;
use calib_core::so3;
use calib_sphere::{Calibrator, Config, DetectorConfig, Observation};
use calib_synth::sphere::{ImageRenderConfig, LidarErrorModel, LidarWorld, default_camera_from_lidar, scene_centres};
use common::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let truth = default_camera_from_lidar();
    for (name, errors, sweeps) in [
        ("zero-mean 1.5 cm", LidarErrorModel::zero_mean(0.015), 100usize),
        (
            "realistic (per-beam bias 1 cm / 0.05 deg, dropouts, outliers, mixed pixels)",
            LidarErrorModel::realistic(0.015),
            50,
        ),
    ] {
        let (mut rots, mut trs, mut zr, mut zt, mut rms) = (vec![], vec![], vec![], vec![], vec![]);
        for seed in 0..n {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
            let sensor = spinning32(errors.clone(), 5000 + seed);
            let cfg = Config {
                radius_m: RADIUS,
                detector: DetectorConfig { target_hue_deg: Some(ORANGE_HUE), ..DetectorConfig::default() },
                ..Config::default()
            };
            let mut cal = Calibrator::new(cfg, camera()).unwrap();
            let mut centres = Vec::new();
            while centres.len() < 10 {
                let c = scene_centres(1 + centres.len(), (1.2, 3.0), 28.0, 0.6, &mut rng).pop().unwrap();
                if lidar_center(&truth, &c).x > 0.8 {
                    centres.push(c);
                }
            }
            for (k, c) in centres.iter().enumerate() {
                let (img, _) = render(&camera(), &[ball(*c)], &ImageRenderConfig::default(), &mut rng);
                let cl = lidar_center(&truth, c);
                let world = LidarWorld::ball(cl, RADIUS, Some(1.5));
                let sw = lidar_sweeps(&sensor, &world, &cl, sweeps, &mut rng);
                let _ = cal.push(Observation::Scene { stamp_s: k as f64, image: img, sweeps: sw });
            }
            let Ok(rep) = cal.solve() else {
                eprintln!("seed {seed}: solve refused");
                continue;
            };
            let dr = so3::angle_between(
                &rep.camera_from_lidar.rotation.to_rotation_matrix(),
                &truth.rotation.to_rotation_matrix(),
            );
            let dt = (rep.camera_from_lidar.translation.vector - truth.translation.vector).norm();
            rots.push(dr.to_degrees());
            trs.push(dt * 100.0);
            zr.push(dr / rep.std_rotation_rad.norm());
            zt.push(dt / rep.std_translation_m.norm());
            rms.push(rep.reprojection_rms_px);
        }
        println!("{name}, 10 scenes, {} seeds:", rots.len());
        println!(
            "  rotation    median {:.3} deg  p90 {:.3} deg",
            quantile(&mut rots.clone(), 0.5),
            quantile(&mut rots, 0.9)
        );
        println!(
            "  translation median {:.3} cm   p90 {:.3} cm",
            quantile(&mut trs.clone(), 0.5),
            quantile(&mut trs, 0.9)
        );
        println!(
            "  error / reported sigma: rotation median {:.2} max {:.2}; translation median {:.2} max {:.2}",
            quantile(&mut zr.clone(), 0.5),
            quantile(&mut zr, 1.0),
            quantile(&mut zt.clone(), 0.5),
            quantile(&mut zt, 1.0)
        );
        println!("  reprojection RMS median {:.3} px", quantile(&mut rms, 0.5));
    }
}
