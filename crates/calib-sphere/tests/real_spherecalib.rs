//! Real data: SphereCalib example 3 (Toth et al., ICRA 2020; MIT licence), 8 scenes of a
//! ~0.3 m ball seen by camera C1 (1280x1024) and a LiDAR (~19k points per scan).
//! Data: ../shared/data/spherecalib beside the repository (see its SOURCE.txt).
//!
//! No ground truth: the checks are the ones suggested by the data README: the LiDAR free
//! radius is ~0.3 m, every projected LiDAR centre lands on the ball (small reprojection
//! error), and the leave-one-scene-out spread is small.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test / bench code: panics are failures
use std::path::Path;

use calib_sphere::{Calibrator, Image, Observation, PixelFormat, Report};
use nalgebra::Vector3;

#[path = "common/spherecalib.rs"]
mod spherecalib;
use spherecalib::{camera, config, lidar_config};

/// `../shared/data/spherecalib/examples/example3` beside the repository (CI lays shared/ there).
fn data_dir() -> std::path::PathBuf {
    spherecalib::example3(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"))
}

fn load_png(path: &Path) -> Image {
    let img = image::open(path).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    Image::new(w as usize, h as usize, PixelFormat::Rgb8, img.into_raw()).unwrap()
}

/// Per accepted scene: stamp, camera-frame centre from the image (depth from the apparent
/// size), LiDAR centre.
type Centres = Vec<(f64, Vector3<f64>, Vector3<f64>)>;

fn calibrate(cam: usize) -> (Report, usize, Centres) {
    let dir = data_dir();
    assert!(dir.exists(), "real data missing at {}", dir.display());
    let mut cal = Calibrator::new(config(), camera(cam)).unwrap();
    for s in 1..=8 {
        let img = load_png(&spherecalib::image_path(&dir, cam, s));
        let sweep = spherecalib::sweep(&dir, s);
        let r = cal.push(Observation::Scene { stamp_s: s as f64, image: img, sweeps: vec![sweep] });
        eprintln!("C{cam} scene {s}: {r:?}");
        if let (Ok(_), Some(sc)) = (&r, cal.scenes().last()) {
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
    let rejected: usize = p.rejections.values().sum();
    // Every scene gets a decision: accepted or rejected with a counted reason.
    assert_eq!(p.scenes_accepted + rejected, 8, "{p:?}");
    let rep = cal.solve().unwrap();
    let centres: Centres = cal.scenes().iter().map(|s| (s.stamp_s, s.image.center_cam_m, s.lidar.center_m)).collect();
    eprintln!(
        "C{cam}: camera_from_lidar t = {:.4?} m, q = {:.5?}; reprojection RMS {:.2} px; std t {:.4?} m, std rot {:.4?} deg; LOO {:?}; mean free radius {:.3} m; used {} rejected {}; init {:?}; residuals {:?}",
        rep.camera_from_lidar.translation.vector,
        rep.camera_from_lidar.rotation.coords,
        rep.reprojection_rms_px,
        rep.std_translation_m,
        rep.std_rotation_rad.map(f64::to_degrees),
        rep.leave_one_out,
        rep.mean_free_radius_m,
        rep.used,
        rep.rejected_by_solver,
        rep.init_method,
        rep.scenes.iter().map(|s| (s.residual_px.x * 10.0).round() / 10.0).collect::<Vec<_>>(),
    );
    (rep, p.scenes_accepted, centres)
}

/// RMS of `b - (T a)` after the best rigid fit of `a` onto `b`.
fn rigid_rms(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    calib_core::geometry::kabsch_rms(a, b).unwrap()
}

/// 1-D grid search of the scale `s` in [0.85, 1.25] minimising `rigid_rms(map(a, s), b)`.
fn best_scale(a: &[Vector3<f64>], b: &[Vector3<f64>], map: impl Fn(&Vector3<f64>, f64) -> Vector3<f64>) -> (f64, f64) {
    let mut best = (1.0, f64::INFINITY);
    for k in 0..=400 {
        let s = 0.85 + 0.001 * k as f64;
        let m: Vec<Vector3<f64>> = a.iter().map(|p| map(p, s)).collect();
        let r = rigid_rms(&m, b);
        if r < best.1 {
            best = (s, r);
        }
    }
    best
}

/// Question (a): the camera-frame centres from the apparent size against the LiDAR centres,
/// without the extrinsic. Two hypotheses for a depth-from-size error: a wrong radius (every
/// camera coordinate scales: C * s) or a wrong focal length (only the depth scales, the lateral
/// offsets X = R (u - cx) / rho do not: (X, Y, s Z)). Returns (uniform scale, its RMS,
/// depth-only scale, its RMS, RMS at scale 1).
fn scale_study(c: &Centres, skip_stamp: Option<f64>) -> (f64, f64, f64, f64, f64) {
    let sel: Vec<&(f64, Vector3<f64>, Vector3<f64>)> = c.iter().filter(|x| Some(x.0) != skip_stamp).collect();
    let cam: Vec<Vector3<f64>> = sel.iter().map(|x| x.1).collect();
    let lid: Vec<Vector3<f64>> = sel.iter().map(|x| x.2).collect();
    let (su, ru) = best_scale(&cam, &lid, |p, s| p * s);
    let (sz, rz) = best_scale(&cam, &lid, |p, s| Vector3::new(p.x, p.y, p.z * s));
    (su, ru, sz, rz, rigid_rms(&cam, &lid))
}

/// Both cameras against the LiDAR, and the C1-C2 relative pose from the two results.
/// Figures measured 2026-12-14 (see the tolerances): all 8 scenes accepted per camera.
/// Also prints the evidence on two questions about the data (the input3C*.mat files hold
/// only fu, fv, u0, v0 and file names: no image size, distortion, radius or stereo pose):
/// (a) the depth from the apparent size is ~6 % shorter than the LiDAR geometry says;
/// (b) the C1-C2 baseline is ~0.3-0.35 m, also without the LiDAR.
#[test]
fn spherecalib_example3_both_cameras() {
    let (r1, n1, c1) = calibrate(1);
    let (r2, n2, c2) = calibrate(2);
    for (rep, n) in [(&r1, n1), (&r2, n2)] {
        // The ball is found in all eight images of each camera (edge route, seeds ranked by
        // circle evidence against the brick wall).
        assert_eq!(n, 8);
        // "Around 0.3 m": free-radius fits of ~200-650 points with ~9 mm RMS each.
        assert!((rep.mean_free_radius_m - 0.3).abs() < 0.015, "{}", rep.mean_free_radius_m);
        // Measured 3.3 px (C1) / 2.4 px (C2) on a 200-265 px ball radius over the 7 scenes
        // kept (scene 6, the farthest scan with ~100 sphere points, is removed at ~+10 px in
        // v in both cameras); 1 px is ~1.3 mm at 6 m, so ~4 mm of LiDAR centre error (a
        // 16-beam-like scan, 2 deg rings, 9 mm range RMS). Guard at 6 px.
        assert!(rep.used >= 7, "{}", rep.used);
        assert!(rep.reprojection_rms_px < 6.0, "{}", rep.reprojection_rms_px);
        let loo = rep.leave_one_out.as_ref().unwrap();
        // Measured max 0.22 / 0.44 deg and 0.050 / 0.054 m (the reported std is 0.49 deg
        // and 0.047 m on the worst axis: the pose is weakly fixed by 7 centre rays 5-7 m
        // away in a 16 deg field of view).
        assert!(loo.max_rotation_rad.to_degrees() < 1.5, "{loo:?}");
        assert!(loo.max_translation_m < 0.15, "{loo:?}");
    }
    // C2 from C1: T_c2_l * T_c1_l^-1.
    let c2_from_c1 = r2.camera_from_lidar * r1.camera_from_lidar.inverse();
    let baseline = c2_from_c1.translation.vector.norm();
    let angle = c2_from_c1.rotation.angle().to_degrees();
    eprintln!(
        "C2 from C1: t = {:.4?} m (baseline {baseline:.3} m), rotation {angle:.2} deg",
        c2_from_c1.translation.vector
    );
    // Measured 0.35 m, mostly along the camera x axis, and a 4.5 deg vergence. The issue
    // quotes "about 0.19 m"; the disparities of the ball between the two cameras (-6 px at
    // 6.7 m to +66 px at 5.2 m) give f * b = 1.6e3 px m, i.e. b = 0.35 m, independently of the
    // LiDAR. Tolerance: the two LiDAR-based poses each carry ~0.1 m along the viewing
    // direction, mostly common to both (same LiDAR centres).
    assert!((0.25..0.45).contains(&baseline), "{baseline}");
    assert!(c2_from_c1.translation.vector.x.abs() > 0.8 * baseline, "{:?}", c2_from_c1.translation.vector);
    assert!(angle < 10.0, "{angle}");

    // --- Question (a): is the depth from the apparent size consistent with the LiDAR? ---
    for (cam, rep, c) in [(1, &r1, &c1), (2, &r2, &c2)] {
        // Depth from size vs the depth of the LiDAR centre under the fitted pose.
        let ratios: Vec<f64> = c
            .iter()
            .map(|(_, ci, li)| (rep.camera_from_lidar * nalgebra::Point3::from(*li)).coords.norm() / ci.norm())
            .collect();
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        eprintln!("(a) C{cam}: |T L| / depth-from-size per scene {ratios:.3?}, mean {mean:.3}");
        let all = scale_study(c, None);
        let no6 = scale_study(c, Some(6.0));
        eprintln!(
            "(a) C{cam}: pose-free fit of image centres to LiDAR centres: rigid RMS {:.3} m; uniform scale \
             (radius hypothesis) {:.3} -> RMS {:.3} m; depth-only scale (focal hypothesis) {:.3} -> RMS {:.3} m \
             [without scene 6: rigid {:.3}, uniform {:.3} -> {:.3}, depth-only {:.3} -> {:.3}]",
            all.4, all.0, all.1, all.2, all.3, no6.4, no6.0, no6.1, no6.2, no6.3
        );
        // The depth from size is shorter than the LiDAR geometry says in both cameras, with or
        // without the extrinsic: measured 1.054-1.073 per scene (mean 1.060 in both cameras)
        // under the pose; pose-free scale fits 1.06-1.09 (RMS 0.06 m rigid -> 0.02 m scaled).
        // A radius error (0.3 -> ~0.32 m) and a focal error (f ~6 % short) fit about equally
        // well (uniform 0.018-0.033 m vs depth-only 0.023-0.034 m RMS): 8 centres spanning
        // ~1.5 m in depth and ~1 m across cannot tell them apart. The LiDAR's own free radius
        // (0.295 m) does not support a bigger ball.
        assert!((1.02..1.10).contains(&mean), "{mean}");
    }
    // --- Question (b): the C1-C2 baseline without the LiDAR ---
    // Kabsch of the C1-frame centres onto the C2-frame centres (each from its own image's
    // apparent size): a pose-free stereo estimate of C2 from C1.
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> =
        c1.iter().filter_map(|(st, a, _)| c2.iter().find(|(s2, ..)| s2 == st).map(|(_, b, _)| (*a, *b))).collect();
    let a: Vec<Vector3<f64>> = pairs.iter().map(|p| p.0).collect();
    let b: Vec<Vector3<f64>> = pairs.iter().map(|p| p.1).collect();
    let stereo = calib_core::geometry::kabsch(&a, &b).unwrap();
    let sb = stereo.translation.vector.norm();
    eprintln!(
        "(b) C2 from C1 from the image centres alone ({} scenes): t = {:.3?} m (baseline {sb:.3} m), rotation {:.2} deg, RMS {:.3} m",
        pairs.len(),
        stereo.translation.vector,
        stereo.rotation.angle().to_degrees(),
        rigid_rms(&a, &b)
    );
    // Independent of the LiDAR, the two cameras' own ball centres put them ~0.3 m apart
    // (measured 0.305 m, 0.287 m of it along x, RMS 0.024 m; x1.06-1.08 for the depth-scale
    // question above gives ~0.33 m), not 0.19 m.
    assert!((0.25..0.45).contains(&sb), "{sb}");
}

/// LiDAR side alone on the real scans: prints the centre and free radius per scan.
#[test]
fn spherecalib_example3_lidar_only() {
    use rand::SeedableRng;
    let dir = data_dir();
    assert!(dir.exists(), "real data missing at {}", dir.display());
    let cfg = lidar_config();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut found = 0;
    for s in 1..=8 {
        let sweep = spherecalib::sweep(&dir, s);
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
