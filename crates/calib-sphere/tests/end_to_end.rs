//! End-to-end acceptance: synthetic scenes (rendered image + accumulated LiDAR sweeps) through
//! the Calibrator, against the ground-truth camera_from_lidar.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test / bench code: panics are failures
mod common;
use calib_core::so3;
use calib_sphere::{Accepted, Calibrator, Config, DetectorConfig, Observation, Report};
use calib_synth::sphere::{ImageRenderConfig, LidarErrorModel, LidarWorld, default_camera_from_lidar, scene_centres};
use common::*;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn config() -> Config {
    Config {
        radius_m: RADIUS,
        detector: DetectorConfig { target_hue_deg: Some(ORANGE_HUE), ..DetectorConfig::default() },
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
        let c = scene_centres(1 + centres.len(), (1.2, 3.0), 28.0, 0.6, &mut rng).pop().unwrap();
        if lidar_center(&truth, &c).x > 0.8 {
            centres.push(c);
        }
    }
    for (k, c) in centres.iter().enumerate() {
        let (img, _) = render(&cam, &[ball(*c)], &ImageRenderConfig::default(), &mut rng);
        let cl = lidar_center(&truth, c);
        let world = LidarWorld::ball(cl, RADIUS, Some(1.5));
        let sw = lidar_sweeps(&sensor, &world, &cl, sweeps, &mut rng);
        let r = cal.push(Observation::Scene { stamp_s: k as f64, image: img, sweeps: sw });
        assert!(matches!(r, Ok(Accepted::Scene { .. })), "scene {k}: {r:?}");
    }
    let rep = cal.solve().unwrap();
    let dr =
        so3::angle_between(&rep.camera_from_lidar.rotation.to_rotation_matrix(), &truth.rotation.to_rotation_matrix())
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

/// Zero-mean LiDAR noise (1.5 cm per return, 100 sweeps), 10 scenes: <= 0.05 deg, <= 0.2 cm
/// (spec A.9 target; the prototype median was 0.029 deg / 0.06 cm).
#[test]
fn zero_mean_lidar_ten_scenes() {
    let (rep, dr, dt) = run(10, LidarErrorModel::zero_mean(0.015), 21, 100);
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
        let (rep, dr, dt) = run(10, LidarErrorModel::realistic(0.015), seed, 50);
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

/// Bad scenes through the Calibrator: each is rejected with a counted reason; the streamed
/// API (image, sweeps, end of scene) accepts a good scene and closes it when the ball moves.
#[test]
fn bad_scenes_are_rejected_and_counted() {
    use calib_sphere::{RejectReason, Sweep};
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let truth = default_camera_from_lidar();
    let cam = camera();
    let sensor = spinning32(LidarErrorModel::zero_mean(0.015), 7);
    let mut cal = Calibrator::new(Config { min_sweeps_per_scene: 10, ..config() }, camera()).unwrap();
    let c = nalgebra::Vector3::new(0.2, 0.1, 2.0);
    let cl = lidar_center(&truth, &c);
    let rc = ImageRenderConfig::default();
    let (img, _) = render(&cam, &[ball(c)], &rc, &mut rng);
    let scene = |sweeps: Vec<Sweep>| Observation::Scene { stamp_s: 0.0, image: img.clone(), sweeps };
    // Only ground returns (no ball in the LiDAR world).
    let mut ground_only = LidarWorld::ball(cl, RADIUS, Some(1.5));
    ground_only.balls.clear();
    let sw = lidar_sweeps(&sensor, &ground_only, &cl, 20, &mut rng);
    let r = cal.push(scene(sw)).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Lidar(_)), "{r:?}");
    // Empty and NaN clouds.
    let r = cal.push(scene(vec![Sweep::default()])).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Lidar(calib_sphere::LidarRejection::EmptyCloud)));
    let nan = Sweep { points: vec![nalgebra::Vector3::new(f64::NAN, 1.0, 0.0); 50], ray_ids: None };
    let r = cal.push(scene(vec![nan])).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Lidar(calib_sphere::LidarRejection::EmptyCloud)));
    // Two balls in the LiDAR.
    let mut two = LidarWorld::ball(cl, RADIUS, Some(1.5));
    two.balls.push((cl + nalgebra::Vector3::new(0.0, 0.5, 0.0), RADIUS));
    let mut sw = lidar_sweeps(&sensor, &two, &cl, 20, &mut rng);
    let sw2 = lidar_sweeps(&sensor, &two, &(cl + nalgebra::Vector3::new(0.0, 0.5, 0.0)), 20, &mut rng);
    for (a, b) in sw.iter_mut().zip(sw2) {
        a.points.extend(b.points);
        a.ray_ids.as_mut().unwrap().extend(b.ray_ids.unwrap());
    }
    let r = cal.push(scene(sw)).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Lidar(calib_sphere::LidarRejection::MultipleSpheres { .. })), "{r:?}");
    // Wrong size ball: 0.2 m radius at twice the distance looks the same in the image.
    let big = LidarWorld::ball(cl * 2.0, 0.2, Some(1.5));
    let sw = lidar_sweeps(&sensor, &big, &(cl * 2.0), 20, &mut rng);
    let r = cal.push(scene(sw)).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Lidar(_) | RejectReason::DepthMismatch { .. }), "{r:?}");
    // No ball in the image.
    let (empty_img, _) = render(&cam, &[], &rc, &mut rng);
    let world = LidarWorld::ball(cl, RADIUS, Some(1.5));
    let sw = lidar_sweeps(&sensor, &world, &cl, 20, &mut rng);
    let r = cal.push(Observation::Scene { stamp_s: 1.0, image: empty_img, sweeps: sw.clone() }).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Image(_)));
    let p = cal.progress();
    assert_eq!(p.scenes_accepted, 0);
    assert_eq!(p.rejections.values().sum::<usize>(), 6, "{:?}", p.rejections);
    // Streamed: image, 12 sweeps, end of scene -> accepted.
    assert!(matches!(
        cal.push(Observation::Image { stamp_s: 2.0, image: img.clone() }),
        Ok(Accepted::Buffered { sweeps: 0 })
    ));
    for (k, s) in sw.iter().take(12).enumerate() {
        cal.push(Observation::Sweep { stamp_s: 2.1 + k as f64 * 0.1, sweep: s.clone() }).unwrap();
    }
    let r = cal.push(Observation::EndScene { stamp_s: 4.0 });
    assert!(matches!(r, Ok(Accepted::Scene { index: 0, .. })), "{r:?}");
    // The same position again is a duplicate.
    let r = cal.push(scene(sw)).unwrap_err();
    assert!(matches!(r.reason, RejectReason::Duplicate { of: 0, .. }), "{r:?}");
    // Solving with one scene is refused with a reason.
    assert!(matches!(cal.solve(), Err(calib_sphere::SphereError::NotEnoughScenes { min: 4, got: 1 })));
}

/// The ball must be still in the LiDAR too: a scene whose image stays put while the ball
/// moves 5 cm between the first and second half of the sweeps is rejected with the motion;
/// the same scene without the motion, and a one-scan scene, are accepted.
#[test]
fn lidar_motion_within_a_scene_is_rejected() {
    use calib_sphere::RejectReason;
    let mut rng = ChaCha8Rng::seed_from_u64(51);
    let truth = default_camera_from_lidar();
    let cam = camera();
    let sensor = spinning32(LidarErrorModel::zero_mean(0.01), 8);
    let mut cal = Calibrator::new(Config { min_sweeps_per_scene: 1, ..config() }, camera()).unwrap();
    let c = nalgebra::Vector3::new(0.1, 0.05, 2.0);
    let cl = lidar_center(&truth, &c);
    let (img, _) = render(&cam, &[ball(c)], &ImageRenderConfig::default(), &mut rng);
    let moved = cl + nalgebra::Vector3::new(0.0, 0.05, 0.0);
    let mut sw = lidar_sweeps(&sensor, &LidarWorld::ball(cl, RADIUS, Some(1.5)), &cl, 6, &mut rng);
    sw.extend(lidar_sweeps(&sensor, &LidarWorld::ball(moved, RADIUS, Some(1.5)), &moved, 6, &mut rng));
    let r = cal.push(Observation::Scene { stamp_s: 0.0, image: img.clone(), sweeps: sw }).unwrap_err();
    // Halves 5 cm apart (1 cm noise, ~100 returns per half: centres good to ~1 mm) > 2 cm.
    assert!(
        matches!(r.reason, RejectReason::LidarNotStill { moved_m, .. } if (0.03..0.07).contains(&moved_m)),
        "{r:?}"
    );
    let still = lidar_sweeps(&sensor, &LidarWorld::ball(cl, RADIUS, Some(1.5)), &cl, 12, &mut rng);
    let r = cal.push(Observation::Scene { stamp_s: 1.0, image: img.clone(), sweeps: still.clone() });
    assert!(matches!(r, Ok(Accepted::Scene { .. })), "{r:?}");
    // One scan per pose (datasets like SphereCalib): no stillness test possible, accepted.
    let mut cal1 = Calibrator::new(Config { min_sweeps_per_scene: 1, ..config() }, camera()).unwrap();
    let r = cal1.push(Observation::Scene { stamp_s: 2.0, image: img, sweeps: vec![still[0].clone()] });
    assert!(matches!(r, Ok(Accepted::Scene { .. })), "{r:?}");
}
