//! End-to-end acceptance: synthetic scenes (rendered image + accumulated LiDAR sweeps) through
//! the Calibrator, against the ground-truth camera_from_lidar.
mod common;
use calib_core::so3;
use calib_sphere::{Accepted, Calibrator, Config, DetectorConfig, Observation, Report};
use calib_synth::sphere::{
    ImageRenderConfig, LidarErrorModel, LidarWorld, default_camera_from_lidar, scene_centres,
};
use common::*;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn config() -> Config {
    Config {
        radius_m: RADIUS,
        detector: DetectorConfig {
            target_hue_deg: Some(ORANGE_HUE),
            ..DetectorConfig::default()
        },
        min_scenes_ready: 8,
        ..Config::default()
    }
}

/// Runs `n` scenes with the given LiDAR error model; returns the report and the errors
/// (rotation deg, translation m).
fn run(n: usize, errors: LidarErrorModel, seed: u64, sweeps: usize) -> (Report, f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let truth: Isometry3<f64> = default_camera_from_lidar();
    let cam = camera();
    let sensor = spinning32(errors, seed + 1000);
    let mut cal = Calibrator::new(config(), camera()).unwrap();
    let mut centres = Vec::new();
    while centres.len() < n {
        let c = scene_centres(1 + centres.len(), (1.2, 3.0), 28.0, 0.6, &mut rng)
            .pop()
            .unwrap();
        if lidar_center(&truth, &c).x > 0.8 {
            centres.push(c);
        }
    }
    for (k, c) in centres.iter().enumerate() {
        let (img, _) = render(&cam, &[ball(*c)], &ImageRenderConfig::default(), &mut rng);
        let cl = lidar_center(&truth, c);
        let world = LidarWorld::ball(cl, RADIUS, Some(1.5));
        let sw = lidar_sweeps(&sensor, &world, &cl, sweeps, &mut rng);
        let r = cal.push(Observation::Scene {
            stamp_s: k as f64,
            image: img,
            sweeps: sw,
        });
        assert!(matches!(r, Ok(Accepted::Scene { .. })), "scene {k}: {r:?}");
    }
    let rep = cal.solve().unwrap();
    let dr = so3::angle_between(
        &rep.camera_from_lidar.rotation.to_rotation_matrix(),
        &truth.rotation.to_rotation_matrix(),
    )
    .to_degrees();
    let dt = (rep.camera_from_lidar.translation.vector - truth.translation.vector).norm();
    eprintln!(
        "seed {seed}: rot {dr:.4} deg, trans {:.3} cm, rms {:.3} px, std rot {:.4} deg, std t {:.3} cm, loo {:?}, used {} rej {}",
        dt * 100.0,
        rep.reprojection_rms_px,
        rep.std_rotation_rad.norm().to_degrees(),
        rep.std_translation_m.norm() * 100.0,
        rep.leave_one_out,
        rep.used,
        rep.rejected_by_solver
    );
    (rep, dr, dt)
}

/// Zero-mean LiDAR noise (1.5 cm per return, 200 sweeps), 10 scenes: <= 0.05 deg, <= 0.2 cm
/// (spec A.9 target; the prototype median was 0.029 deg / 0.06 cm).
#[test]
fn zero_mean_lidar_ten_scenes() {
    let (rep, dr, dt) = run(10, LidarErrorModel::zero_mean(0.015), 21, 200);
    assert!(dr <= 0.05, "{dr} deg");
    assert!(dt <= 0.002, "{dt} m");
    // Image centres are good to ~0.3 px: the reprojection RMS must be of that order.
    assert!(rep.reprojection_rms_px < 1.0, "{}", rep.reprojection_rms_px);
    assert!(rep.ready, "{:?}", rep.missing);
}

/// Realistic LiDAR errors (per-beam bias 1 cm / 0.05 deg, dropouts, outliers, mixed pixels),
/// 10 scenes, 3 seeds: median <= 0.6 deg and <= 1.5 cm (spec A.9 target; prototype median
/// 0.38 deg / 0.85 cm). The reported covariance must be consistent with the errors: each
/// error within 4 of its reported sigma and the sigma not more than 10x the error spread.
#[test]
fn realistic_lidar_ten_scenes() {
    let mut rots = Vec::new();
    let mut trs = Vec::new();
    let mut zr = Vec::new();
    let mut zt = Vec::new();
    for seed in [31, 32, 33] {
        let (rep, dr, dt) = run(10, LidarErrorModel::realistic(0.015), seed, 100);
        rots.push(dr);
        trs.push(dt);
        zr.push(dr.to_radians() / rep.std_rotation_rad.norm());
        zt.push(dt / rep.std_translation_m.norm());
    }
    rots.sort_by(f64::total_cmp);
    trs.sort_by(f64::total_cmp);
    eprintln!("median rot {:.3} deg, trans {:.3} cm, z rot {zr:?}, z trans {zt:?}", rots[1], trs[1] * 100.0);
    assert!(rots[1] <= 0.6, "{rots:?}");
    assert!(trs[1] <= 0.015, "{trs:?}");
    for z in zr.iter().chain(&zt) {
        assert!(*z < 4.0 && *z > 0.02, "normalised error {z}");
    }
}
