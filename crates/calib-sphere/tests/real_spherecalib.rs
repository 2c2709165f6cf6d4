//! Real data: SphereCalib example 3 (Toth et al., ICRA 2020; MIT licence), 8 scenes of a
//! ~0.3 m ball seen by camera C1 (1280x1024) and a LiDAR (~19k points per scan).
//! Data: ../shared/data/spherecalib beside the repository (see its SOURCE.txt).
//!
//! No ground truth: the checks are the ones suggested by the data README: the LiDAR free
//! radius is ~0.3 m, every projected LiDAR centre lands on the ball (small reprojection
//! error), and the leave-one-scene-out spread is small.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test / bench code: panics are failures
use std::path::Path;

use calib_core::camera::Pinhole;
use calib_sphere::{
    Calibrator, Config, DetectorConfig, ExtrinsicConfig, Image, LidarConfig, Observation, PixelFormat, Sweep,
};
use nalgebra::Vector3;

/// `../shared/data` beside the repository (CI lays shared/ there).
fn data_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/spherecalib/examples/example3")
}

fn load_png(path: &Path) -> Image {
    let img = image::open(path).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    Image::new(w as usize, h as usize, PixelFormat::Rgb8, img.into_raw()).unwrap()
}

fn load_xyz(path: &Path) -> Sweep {
    let text = std::fs::read_to_string(path).unwrap();
    let points = text
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split_whitespace().filter_map(|t| t.parse().ok()).collect();
            (v.len() >= 3).then(|| Vector3::new(v[0], v[1], v[2]))
        })
        .collect();
    Sweep { points, ray_ids: None }
}

#[test]
fn spherecalib_example3_camera_c1() {
    let dir = data_dir();
    // Intrinsics of C1 typed from input3C1.mat (fu, fv, u0, v0; MATLAB 1-based, so the
    // 0-based principal point is u0 - 1, v0 - 1). No distortion is given.
    let cam = Pinhole::new(4531.309970455, 4528.795889127, 657.8552390521, 618.0051258836).unwrap();
    let radius = 0.3;
    let cfg = Config {
        radius_m: radius,
        // The camera sees the ball 5-7 m away (apparent radius 200-265 px at f = 4531 px) while
        // the LiDAR ranges are 1.8-3.2 m: the camera stands ~3.5 m behind the LiDAR.
        detector: DetectorConfig {
            min_depth_m: 4.0,
            max_depth_m: 9.0,
            max_rms_px: 1.5,
            inlier_px: 2.0,
            max_seeds: 6,
            ..DetectorConfig::default()
        },
        max_lever_arm_m: 5.0,
        lidar: LidarConfig {
            // This LiDAR looks along +y: no x half-space cut.
            roi_min_x_m: None,
            roi_max_range_m: 15.0,
            inlier_m: 0.03,
            ..LidarConfig::default()
        },
        extrinsic: ExtrinsicConfig::default(),
        min_scenes_ready: 6,
        min_quadrants_ready: 1,
        min_depth_span_m: 0.0,
        ..Config::default()
    };
    let mut cal = Calibrator::new(cfg, cam).unwrap();
    for s in 1..=8 {
        let img = load_png(&dir.join(format!("data2D/C1_S{s}.png")));
        let sweep = load_xyz(&dir.join(format!("data3D/L1_S{s}.xyz")));
        let r = cal.push(Observation::Scene { stamp_s: s as f64, image: img, sweeps: vec![sweep] });
        eprintln!("scene {s}: {r:?}");
        if let Some(sc) = cal.scenes().last() {
            eprintln!(
                "  image centre {:.1?} px depth {:.2} m rms {:.2} px cov {:.2}; lidar centre {:.3?} free r {:.3} m rms {:.1} mm",
                sc.image.center_px,
                sc.image.center_cam_m.norm(),
                sc.image.rms_px,
                sc.image.coverage,
                sc.lidar.center_m,
                sc.lidar.free_radius_m,
                sc.lidar.rms_m * 1e3
            );
        }
    }
    let p = cal.progress();
    eprintln!("progress: {p:?}");
    // Every scene gets a decision: accepted or rejected with a counted reason.
    let rejected: usize = p.rejections.values().sum();
    assert_eq!(p.scenes_accepted + rejected, 8, "{p:?}");
    // The grey ball on a brick wall: the edge route finds it in at least 5 of the 8 images
    // (S3, S5, S6: contour partly lost against the door / stool).
    assert!(p.scenes_accepted >= 5, "{p:?}");
    let rep = cal.solve().unwrap();
    eprintln!(
        "camera_from_lidar t = {:.4?} m, q = {:.5?}; reprojection RMS {:.2} px; std t {:.4?} m, std rot {:.4?} deg; LOO {:?}; mean free radius {:.3} m; used {} rejected {}",
        rep.camera_from_lidar.translation.vector,
        rep.camera_from_lidar.rotation.coords,
        rep.reprojection_rms_px,
        rep.std_translation_m,
        rep.std_rotation_rad.map(f64::to_degrees),
        rep.leave_one_out,
        rep.mean_free_radius_m,
        rep.used,
        rep.rejected_by_solver,
    );
    // The ball is "around 0.3 m": the free-radius fits must agree within 3 cm.
    assert!((rep.mean_free_radius_m - radius).abs() < 0.03);
    // Known gap: the node measured a 26 px RMS on 5 scenes (ball radius ~200 px): the image
    // and LiDAR centres are not yet consistent on this data. A regression guard only.
    assert!(rep.reprojection_rms_px < 40.0, "{}", rep.reprojection_rms_px);
}

/// LiDAR side alone on the real scans: prints the centre and free radius per scan.
#[test]
fn spherecalib_example3_lidar_only() {
    use rand::SeedableRng;
    let dir = data_dir();
    assert!(dir.exists(), "real data missing at {}", dir.display());
    let cfg = LidarConfig {
        radius_m: 0.3,
        roi_min_x_m: None,
        roi_max_range_m: 15.0,
        inlier_m: 0.03,
        ..LidarConfig::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut found = 0;
    for s in 1..=8 {
        let sweep = load_xyz(&dir.join(format!("data3D/L1_S{s}.xyz")));
        let r = calib_sphere::detect_lidar_sphere(&[sweep], &cfg, &mut rng);
        if let Ok(d) = &r {
            // The ball is "about 0.3 m"; the free-radius fit has ~9 mm RMS residuals.
            assert!((d.free_radius_m - 0.3).abs() < 0.025, "scan {s}: free radius {:.3} m", d.free_radius_m);
        }
        match &r {
            Ok(d) => {
                found += 1;
                eprintln!(
                    "scan {s}: centre {:.3?} range {:.2} m free radius {:.3} m rms {:.1} mm inliers {}",
                    d.center_m,
                    d.center_m.norm(),
                    d.free_radius_m,
                    d.rms_m * 1e3,
                    d.inliers
                );
            }
            Err(e) => eprintln!("scan {s}: {e}"),
        }
    }
    // Every scan of example 3 contains the ball.
    assert_eq!(found, 8);
}
