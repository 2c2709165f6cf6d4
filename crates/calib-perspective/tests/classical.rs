//! Classical extraction end to end on rendered Manhattan scenes, and its bad-input answers.
#![allow(clippy::unwrap_used)] // test helpers outside test fns
use calib_core::camera::{Camera, Division, Equidistant, Pinhole, up_from_roll_pitch};
use calib_perspective::classical::{ClassicalConfig, ExtractionHint, GrayImage, extract_fields, extract_fields_with};
use calib_perspective::{Calibrator, Config, Error, FieldModel};
use calib_synth::perspective::{camera_from_world, render_manhattan};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const F: f64 = 415.692_193_816_530_6; // vfov 60° at 480 px

fn pinhole() -> Pinhole {
    Pinhole { fx: F, fy: F, cx: 319.5, cy: 239.5 }
}

fn render(cam: &Camera, roll_deg: f64, pitch_deg: f64, yaw_deg: f64, seed: u64) -> GrayImage {
    let r = camera_from_world(roll_deg.to_radians(), pitch_deg.to_radians(), yaw_deg.to_radians());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    GrayImage::from_u8(640, 480, &render_manhattan(cam, &r, 640, 480, 60, &mut rng)).unwrap()
}

fn gravity_error_deg(u: &Vector3<f64>, roll_deg: f64, pitch_deg: f64) -> f64 {
    u.dot(&up_from_roll_pitch(roll_deg.to_radians(), pitch_deg.to_radians())).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn recovers_focal_and_gravity_from_rendered_scenes_including_strong_tilts() {
    let cam: Camera = pinhole().into();
    // The last pose has roll 28° and pitch -25°: a horizontal axis is then tilted only ~45°
    // from image-up (the old extractor took such a horizontal VP for the vertical one, 88°
    // off). Beyond about 35°/35° a Manhattan scene alone is ambiguous (another axis can be
    // closer to image-up than the vertical): an IMU hint decides, see the next tests.
    for (i, &(r, p, y)) in [(5.0, 15.0, 35.0), (-12.0, -20.0, 60.0), (28.0, -25.0, 20.0)].iter().enumerate() {
        let img = render(&cam, r, p, y, 4 + i as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let out = extract_fields(&img, &ClassicalConfig::default(), &mut rng).unwrap();
        assert!(out.segments.len() >= 50, "{} segments", out.segments.len());
        // Measured: focal within 0.6 %, gravity within 0.15° on such views (2-px rendered
        // strokes, 60 segments, LSD end points to ~0.2 px). Bounds: 2 % and 0.5° (the issue).
        let fe = out.focal_px.unwrap();
        assert!(out.focal_from_frame && (fe / F - 1.0).abs() < 0.02, "pose {i}: focal {fe} vs {F}");
        let g = gravity_error_deg(&out.up_in_camera.unwrap(), r, p);
        assert!(g < 0.5, "pose {i}: gravity error {g}°");
        let mut cal = Calibrator::new(Config::default()).unwrap();
        cal.push(&out.observation).unwrap();
        let rep = cal.solve().unwrap();
        let fs = rep.estimate.focal_px.unwrap();
        assert!((fs / F - 1.0).abs() < 0.02, "pose {i}: solver focal {fs} vs {F}");
        let g = gravity_error_deg(&rep.estimate.views[0].up_in_camera, r, p);
        assert!(g < 0.5, "pose {i}: solver gravity error {g}°");
    }
}

#[test]
fn division_distortion_is_estimated_by_the_alternation() {
    let cam: Camera = Division { k_matrix: pinhole(), lambda: -0.25 }.into();
    let img = render(&cam, -6.0, 14.0, 50.0, 9);
    let cfg = ClassicalConfig { model: FieldModel::Division, estimate_distortion: true, ..ClassicalConfig::default() };
    let out = extract_fields(&img, &cfg, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    // Measured per frame at lambda -0.25: focal within 0.5 %, lambda within 0.003, gravity
    // within 0.2°. Bounds 3 %, 0.03 and 0.5°.
    let fe = out.focal_px.unwrap();
    assert!((fe / F - 1.0).abs() < 0.03, "focal {fe} vs {F}");
    assert!((out.distortion + 0.25).abs() < 0.03, "lambda {}", out.distortion);
    assert!(gravity_error_deg(&out.up_in_camera.unwrap(), -6.0, 14.0) < 0.5);
    // Without the alternation (pinhole fit of curved lines) the per-frame focal is worse.
    let pin = extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(2));
    if let Ok(p) = pin
        && let Some(fp) = p.focal_px
    {
        assert!((fp / F - 1.0).abs() > (fe / F - 1.0).abs(), "pinhole {fp} vs division {fe}");
    }
}

#[test]
fn an_imu_hint_picks_the_vertical_axis_even_when_the_camera_is_on_its_side() {
    // Roll 90°: the vertical scene lines are horizontal in the image. Without a hint the axis
    // closest to image-up is a horizontal one (a wrong but self-consistent Manhattan frame);
    // with the gravity hint the true vertical is chosen.
    let cam: Camera = pinhole().into();
    let (r, p) = (90.0, 10.0);
    let img = render(&cam, r, p, 30.0, 11);
    let g = -up_from_roll_pitch(r.to_radians(), p.to_radians());
    let hint = ExtractionHint { gravity_in_camera: Some(g), ..ExtractionHint::default() };
    let out = extract_fields_with(&img, &ClassicalConfig::default(), &hint, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
    let e = gravity_error_deg(&out.up_in_camera.unwrap(), r, p);
    assert!(e < 0.5, "gravity error {e}° with the IMU hint");
    match extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(3)) {
        Ok(o) => assert!(gravity_error_deg(&o.up_in_camera.unwrap(), r, p) > 45.0, "without the hint"),
        Err(e) => assert!(matches!(e, Error::VerticalTooTilted { .. }), "{e}"),
    }
}

#[test]
fn images_without_lines_are_refused_with_a_reason() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Blank wall.
    let img = GrayImage::from_u8(64, 48, &[128; 64 * 48]).unwrap();
    assert!(matches!(
        extract_fields(&img, &ClassicalConfig::default(), &mut rng),
        Err(Error::TooFewSegments { found: 0, .. })
    ));
    assert!(GrayImage::from_u8(64, 48, &[0; 10]).is_err());
    // Sky: a smooth vertical gradient with sensor noise (deterministic LCG, ±6 grey levels).
    let mut state = 7u64;
    let sky: Vec<u8> = (0..640 * 480)
        .map(|i| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let y = (i / 640) as f64;
            (120.0 + 80.0 * y / 480.0 + ((state >> 33) % 13) as f64 - 6.0) as u8
        })
        .collect();
    let img = GrayImage::from_u8(640, 480, &sky).unwrap();
    let r = extract_fields(&img, &ClassicalConfig::default(), &mut rng);
    assert!(matches!(r, Err(Error::TooFewSegments { .. })), "sky: {:?}", r.map(|o| o.segments.len()));
}

#[test]
fn a_fisheye_image_fitted_as_pinhole_gives_no_confident_camera() {
    // Equidistant fisheye, 170° diagonal field of view: straight lines are strongly curved.
    let k = Pinhole { fx: 230.0, fy: 230.0, cx: 319.5, cy: 239.5 };
    let cam: Camera = Equidistant::new(k, [0.0; 4]).unwrap().into();
    let img = render(&cam, 5.0, 10.0, 40.0, 21);
    let out = extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(5));
    match out {
        // A refusal (no consistent vanishing points) is the expected answer...
        Err(e) => eprintln!("fisheye: {e}"),
        // ...or fields whose focal length the frame does not vouch for (large relative σ from
        // the segment fit, latitude confidence zero), or whose focal evidence is weak.
        Ok(o) => {
            eprintln!(
                "fisheye: f {:?} rel sigma {} own {} rms {} axes {:?}",
                o.focal_px, o.focal_rel_sigma, o.focal_from_frame, o.rms_px, o.axis_segments
            );
            let lat_conf = o.observation.fields.latitude_confidence.iter().cloned().fold(0.0f32, f32::max);
            assert!(!o.focal_from_frame || o.focal_rel_sigma > 0.01 || lat_conf < 0.05, "{o:?}");
        }
    }
}

#[test]
fn one_line_family_gives_an_up_field_without_focal() {
    // Only vertical strokes: the vertical VP fixes the up field, but nothing fixes f.
    let mut data = vec![200u8; 640 * 480];
    for i in 0..12 {
        let x0 = 40 + i * 48;
        for y in 60..420 {
            // Converging towards a VP far below the image (camera looking down).
            let x = x0 as f64 + (x0 as f64 - 319.5) * (y as f64 - 60.0) / 3000.0;
            for dx in 0..2 {
                data[y * 640 + (x as usize + dx).min(639)] = 40;
            }
        }
    }
    let img = GrayImage::from_u8(640, 480, &data).unwrap();
    let out = extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    assert!(out.focal_px.is_none() && !out.focal_from_frame);
    assert!(out.observation.fields.latitude_confidence.iter().all(|&c| c == 0.0));
    assert!(out.observation.fields.up_confidence.iter().any(|&c| c > 0.5));
    // The solver then reports the focal length as unobservable instead of inventing one.
    let mut cal = Calibrator::new(Config::default()).unwrap();
    cal.push(&out.observation).unwrap();
    let rep = cal.solve().unwrap();
    assert!(rep.estimate.focal_px.is_none(), "{:?}", rep.observability);
}

/// The stripes of a small tilted poster in a corridor side-wall view (scene 3 of
/// `examples/corridor_weak_views`, the same views drawn the same way) are a texture, not a
/// direction of the scene: taken with the vertical as a Manhattan pair they gave f +256 % with a
/// reported 2.6 % and gravity 21 degrees off with a reported 1.4. Every view of that scene must
/// now be right within 1 degree, or unsure (no answer, or an error within 3 reported sigma).
#[test]
fn a_striped_poster_is_not_taken_for_scene_structure() {
    use calib_synth::perspective::{RenderSettings, SceneKind, build_scene, render_scene};
    use rand::Rng;
    let f = 240.0 / 30f64.to_radians().tan();
    let cam: Camera = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let scene = build_scene(SceneKind::Corridor, &mut rng);
    let mut checked = 0;
    for v in 0..4 {
        let (p, _) = scene.random_viewpoint(&mut rng);
        let yaw = rng.random_range(-1.55f64..1.55);
        let roll = rng.random_range(-15f64..15.0).to_radians();
        let pitch = rng.random_range(-25f64..25.0).to_radians();
        let r = camera_from_world(roll, pitch, yaw);
        let img = render_scene(&scene, &cam, &r, &p, &RenderSettings::default(), &mut rng);
        let img = GrayImage::from_u8(640, 480, &img).unwrap();
        let Ok(o) = extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(7)) else {
            continue;
        };
        let Some(u) = o.up_in_camera else { continue };
        let g = gravity_error_deg(&u, roll.to_degrees(), pitch.to_degrees());
        let mut cal = Calibrator::new(Config::default()).unwrap();
        cal.push(&o.observation).unwrap();
        let std = cal.solve().ok().and_then(|r| r.uncertainty.map(|s| s.views[0].gravity_rad.to_degrees()));
        eprintln!("view {v}: yaw {:.1} deg, gravity error {g:.2} deg, std {std:?}", yaw.to_degrees());
        assert!(g < 1.0 || std.is_none_or(|s| g < 3.0 * s), "view {v}: {g} deg off, reported std {std:?}");
        checked += 1;
    }
    assert!(checked >= 2, "only {checked} views gave an answer");
}
