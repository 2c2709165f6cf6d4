//! Image-side acceptance tests on synthetic renders with ground truth.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test / bench code: panics are failures
mod common;
use calib_core::camera::{Pinhole, PlumbBob};
use calib_sphere::{DetectorConfig, ImageRejection, Route, detect_sphere};
use calib_synth::sphere::{ImageRenderConfig, scene_centres};
use common::*;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn colour_cfg() -> DetectorConfig {
    DetectorConfig { radius_m: RADIUS, target_hue_deg: Some(ORANGE_HUE), ..DetectorConfig::default() }
}

fn edge_cfg() -> DetectorConfig {
    DetectorConfig { radius_m: RADIUS, target_hue_deg: None, use_edges: true, ..DetectorConfig::default() }
}

/// Clean renders (4x supersampling, blur 0.8 px, noise 3 grey levels): the centre image
/// error must stay below 0.5 px (spec A.9 target); both routes, pinhole and plumb-bob.
#[test]
fn clean_render_centre_error_below_half_pixel() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let pin = camera();
    let pb = PlumbBob::new(Pinhole::new(900.0, 900.0, 640.0, 360.0).unwrap(), [-0.1, 0.02, 0.0, 0.0, 0.0]).unwrap();
    let centres = scene_centres(4, (1.2, 3.0), 28.0, 0.6, &mut rng);
    let mut worst: f64 = 0.0;
    for (i, c) in centres.iter().enumerate() {
        let distorted = i % 2 == 1;
        let cam: &dyn calib_core::camera::CameraModel = if distorted { &pb } else { &pin };
        let (img, truth) = render(cam, &[ball(*c)], &ImageRenderConfig::default(), &mut rng);
        let truth = truth[0].unwrap();
        for (cfg, route) in [(colour_cfg(), Route::Colour), (edge_cfg(), Route::Edges)] {
            let det = detect_sphere(&img, cam, &cfg, &mut rng).unwrap_or_else(|e| panic!("scene {i} {route:?}: {e}"));
            assert_eq!(det.route, route);
            let err = (det.center_px - truth).norm();
            let dep = det.center_cam_m.norm() - c.norm();
            eprintln!(
                "scene {i} {route:?} distorted={distorted}: err {err:.3} px, depth err {:.1} mm, rms {:.3}, comp {:.2} px",
                dep * 1e3,
                det.rms_px,
                det.compensation_px
            );
            worst = worst.max(err);
            assert!(err < 0.5, "scene {i} {route:?}: {err} px");
            // Depth from size: 0.3 px on a ~40 px radius is ~1 % of depth.
            assert!(dep.abs() < 0.02 * c.norm(), "depth err {dep}");
        }
    }
    eprintln!("worst {worst:.3} px");
}

#[test]
fn damaged_and_occluded_targets() {
    use calib_synth::sphere::{Damage, Pole};
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let cam = camera();
    let c = Vector3::new(0.2, -0.1, 1.8);
    let cfg = DetectorConfig { expect_damage: true, ..colour_cfg() };
    let truth_px = nalgebra::Vector2::new(900.0 * c.x / c.z + 640.0, 900.0 * c.y / c.z + 360.0);
    let cases = [
        ImageRenderConfig {
            damage: Some(Damage::Chord { direction_rad: 0.7, depth_fraction: 0.5 }),
            ..ImageRenderConfig::default()
        },
        ImageRenderConfig {
            damage: Some(Damage::Patch { offset: nalgebra::Vector2::new(0.2, 0.1), radius_fraction: 0.4 }),
            ..ImageRenderConfig::default()
        },
        ImageRenderConfig {
            pole: Some(Pole { u_px: truth_px.x + 10.0, half_width_px: 6.0, rgb: [60, 60, 60] }),
            ..ImageRenderConfig::default()
        },
    ];
    for (k, rc) in cases.iter().enumerate() {
        let (img, truth) = render(&cam, &[ball(c)], rc, &mut rng);
        let det = detect_sphere(&img, &cam, &cfg, &mut rng).unwrap_or_else(|e| panic!("case {k}: {e}"));
        let err = (det.center_px - truth[0].unwrap()).norm();
        eprintln!("damage case {k}: err {err:.3} px coverage {:.2}", det.coverage);
        // Partial contours: still sub-pixel, allow 1 px.
        assert!(err < 1.0, "case {k}: {err}");
    }
}

#[test]
fn bad_images_are_rejected_with_reason() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let cam = camera();
    let rc = ImageRenderConfig::default();
    for cfg in [colour_cfg(), edge_cfg()] {
        // No ball.
        let (img, _) = render(&cam, &[], &rc, &mut rng);
        let e = detect_sphere(&img, &cam, &cfg, &mut rng).unwrap_err();
        eprintln!("no ball: {e}");
        // Two balls.
        let (img, _) =
            render(&cam, &[ball(Vector3::new(-0.4, 0.0, 2.0)), ball(Vector3::new(0.4, 0.0, 2.0))], &rc, &mut rng);
        let e = detect_sphere(&img, &cam, &cfg, &mut rng).unwrap_err();
        assert_eq!(e, ImageRejection::MultipleBalls { count: 2 });
        // Half out of the image (centre 10 px from the left border).
        let z = 2.0;
        let x = (10.0 - 640.0) / 900.0 * z;
        let (img, _) = render(&cam, &[ball(Vector3::new(x, 0.0, z))], &rc, &mut rng);
        let e = detect_sphere(&img, &cam, &cfg, &mut rng).unwrap_err();
        eprintln!("half out: {e}");
        // Cut contour: rejected as partly outside, low coverage or too few contour points.
        assert!(
            matches!(&e, ImageRejection::Candidate(b) if matches!(**b, ImageRejection::PartlyOutsideImage | ImageRejection::LowCoverage { .. } | ImageRejection::TooFewEdges { .. })),
            "{e:?}"
        );
        // Far too big for the depth range (a ball at 0.5 m with the 1-5 m prior).
        let (img, _) = render(&cam, &[ball(Vector3::new(0.0, 0.0, 0.5))], &rc, &mut rng);
        let r = detect_sphere(&img, &cam, &cfg, &mut rng);
        assert!(r.is_err(), "{r:?}");
    }
}
