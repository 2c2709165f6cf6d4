//! End to end on rendered man-made scenes (`calib_synth::perspective::render_scene`: textured
//! facades, corridor, boxes, with oblique clutter, 2x2 supersampling and 2-grey-level sensor
//! noise): classical extraction, then the joint solve over the views of each scene.
#![allow(clippy::unwrap_used)] // test helpers outside test fns
use calib_core::camera::{Camera, Division, Pinhole, SimpleRadial, Ucm};
use calib_perspective::classical::{ClassicalConfig, ClassicalFields, GrayImage, extract_fields};
use calib_perspective::{Calibrator, Config, FieldModel};
use calib_synth::perspective::{RenderSettings, RenderedView, SceneKind, any_yaw_views, build_scene, render_view};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// vfov 60° at 480 px.
const F: f64 = 415.692_193_816_530_6;

fn pinhole() -> Pinhole {
    Pinhole { fx: F, fy: F, cx: 319.5, cy: 239.5 }
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// `views` renders of one scene of `kind` (roll ±10°, |pitch| 8–22°: a level camera looking
/// along a wall has its vertical and one horizontal vanishing point at infinity, which leaves
/// f undetermined) and their extractions.
fn scene_views(
    kind: SceneKind,
    camera: &Camera,
    cfg: &ClassicalConfig,
    views: usize,
    seed: u64,
) -> Vec<(RenderedView, ClassicalFields)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let scene = build_scene(kind, &mut rng);
    assert!(scene.oblique_surfaces > 0, "{kind:?}: the scene has clutter");
    (0..views)
        .map(|v| {
            let roll = rng.random_range(-10f64..10.0).to_radians();
            let sign = if v % 2 == 0 { 1.0 } else { -1.0 };
            let pitch = sign * rng.random_range(8f64..22.0).to_radians();
            let view = render_view(&scene, camera, roll, pitch, &RenderSettings::default(), &mut rng);
            let img = GrayImage::from_u8(640, 480, &view.image).unwrap();
            let out = extract_fields(&img, cfg, &mut ChaCha8Rng::seed_from_u64(seed * 31 + v as u64))
                .unwrap_or_else(|e| panic!("{kind:?} seed {seed} view {v}: {e}"));
            (view, out)
        })
        .collect()
}

/// Joint solve over the views: (focal, distortion, worst gravity error in degrees).
fn joint(model: FieldModel, views: &[(RenderedView, ClassicalFields)]) -> (f64, f64, f64) {
    let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap();
    for (_, o) in views {
        cal.push(&o.observation).unwrap();
    }
    let rep = cal.solve().unwrap();
    let worst = rep
        .estimate
        .views
        .iter()
        .zip(views)
        .map(|(e, (v, _))| angle_deg(&e.up_in_camera, &v.up_in_camera))
        .fold(0.0, f64::max);
    (rep.estimate.focal_px.unwrap(), rep.estimate.distortion, worst)
}

#[test]
fn pinhole_focal_and_gravity_from_rendered_street_corridor_and_boxes() {
    let cam: Camera = pinhole().into();
    let cfg = ClassicalConfig::default();
    for (kind, seed) in [(SceneKind::Street, 1), (SceneKind::Corridor, 2), (SceneKind::Boxes, 3)] {
        let views = scene_views(kind, &cam, &cfg, 3, seed);
        for (i, (v, o)) in views.iter().enumerate() {
            let g = angle_deg(&o.up_in_camera.unwrap(), &v.up_in_camera);
            eprintln!(
                "{kind:?} seed {seed} view {i}: {} segments, axes {:?}, f {:.1} (own {}), gravity {g:.3}°",
                o.segments.len(),
                o.axis_segments,
                o.focal_px.unwrap_or(f64::NAN),
                o.focal_from_frame
            );
            // Per frame (before the joint solve): measured 0.03-0.52° over these 9 views; bound 1°.
            assert!(g < 1.0, "{kind:?} view {i}: per-frame gravity error {g}°");
        }
        let (f, _, worst) = joint(FieldModel::Pinhole, &views);
        eprintln!("{kind:?} joint: f {f:.2} ({:+.2} %), worst gravity {worst:.3}°", (f / F - 1.0) * 100.0);
        // Issue bounds: focal within 2 %, gravity within 0.5°. Measured (seeds 1-3): street
        // -0.04 % / 0.08°, corridor +0.51 % / 0.33°, boxes +0.57 % / 0.48° (the boxes view 2,
        // 0.52° alone, is close to the bound: 110 segments, many on randomly yawed boxes).
        assert!((f / F - 1.0).abs() < 0.02, "{kind:?}: focal {f} vs {F}");
        assert!(worst < 0.5, "{kind:?}: gravity error {worst}°");
    }
}

#[test]
fn division_minus_0_1_focal_from_rendered_scenes() {
    let cam: Camera = Division { k_matrix: pinhole(), lambda: -0.1 }.into();
    let cfg = ClassicalConfig { model: FieldModel::Division, estimate_distortion: true, ..ClassicalConfig::default() };
    for (kind, seed) in [(SceneKind::Street, 4), (SceneKind::Corridor, 5), (SceneKind::Boxes, 6)] {
        let views = scene_views(kind, &cam, &cfg, 3, seed);
        let (f, k, worst) = joint(FieldModel::Division, &views);
        eprintln!(
            "{kind:?} division -0.1 joint: f {f:.2} ({:+.2} %), lambda {k:.4}, worst gravity {worst:.3}°",
            (f / F - 1.0) * 100.0
        );
        // Issue bound: focal within 3 %. Measured (seeds 4-6): street +0.14 %, corridor
        // +0.31 %, boxes -0.09 %; lambda -0.092..-0.100; gravity <= 0.34°. Bounds on lambda
        // 0.05 and gravity 1° (the issue sets none for the division camera).
        assert!((f / F - 1.0).abs() < 0.03, "{kind:?}: focal {f} vs {F}");
        assert!((k + 0.1).abs() < 0.05, "{kind:?}: lambda {k}");
        assert!(worst < 1.0, "{kind:?}: gravity error {worst}°");
    }
}

/// The other two distortion models of the spec, rendered and fitted with their own model.
#[test]
fn simple_radial_and_ucm_focal_from_rendered_scenes() {
    let cases: [(&str, Camera, FieldModel, f64, [u64; 3]); 2] = [
        (
            "simple_radial",
            SimpleRadial { k_matrix: pinhole(), k: -0.1 }.into(),
            FieldModel::SimpleRadial,
            -0.1,
            [7, 8, 9],
        ),
        ("ucm", Ucm { k_matrix: pinhole(), xi: 0.5 }.into(), FieldModel::Ucm, 0.5, [10, 11, 12]),
    ];
    for (name, cam, model, k_true, seeds) in cases {
        let cfg = ClassicalConfig { model, estimate_distortion: true, ..ClassicalConfig::default() };
        for (kind, seed) in [SceneKind::Street, SceneKind::Corridor, SceneKind::Boxes].into_iter().zip(seeds) {
            let views = scene_views(kind, &cam, &cfg, 3, seed);
            let (f, k, worst) = joint(model, &views);
            eprintln!(
                "{kind:?} {name} {k_true} joint: f {f:.2} ({:+.2} %), k {k:.4}, worst gravity {worst:.3}°",
                (f / F - 1.0) * 100.0
            );
            // Bounds as for the division camera (focal 3 %, gravity 1°; distortion 0.05 for
            // the Brown k1, 0.1 for ξ, whose effect at the corner is about half as large).
            // Measured (seeds 7-12): simple radial f -0.06..+0.32 %, k -0.0995..-0.1001, gravity
            // <= 0.15°; UCM f -1.01..-0.29 %, ξ 0.483..0.489, gravity <= 0.38°.
            assert!((f / F - 1.0).abs() < 0.03, "{kind:?} {name}: focal {f} vs {F}");
            let k_tol = if model == FieldModel::Ucm { 0.1 } else { 0.05 };
            assert!((k - k_true).abs() < k_tol, "{kind:?} {name}: distortion {k} vs {k_true}");
            assert!(worst < 1.0, "{kind:?} {name}: gravity error {worst}°");
        }
    }
}

/// Single corridor views at any yaw (`examples/corridor_weak_views` runs the same on more
/// scenes): a view dominated by a striped poster whose stripes are slanted a few degrees
/// against its edges, or mixed into a door's verticals, reads the stripes as vertical. Such a
/// view must not be confidently wrong: its gravity and focal length stay within 3 reported σ
/// (or the solver reports the focal length unobservable). Among these 40 frames are the three
/// that were 2.4-5.6° off with a reported 0.3-0.7° (one with f +58 % at a reported 0.4 %)
/// before the extractor widened its covariance by its competing readings and a jackknife over
/// image regions.
#[test]
fn single_corridor_views_at_any_yaw_are_never_confidently_wrong() {
    let cam: Camera = pinhole().into();
    let (mut frames, mut within_1deg, mut competing) = (0, 0, 0);
    for (seed, v) in any_yaw_views(SceneKind::Corridor, 0..10, 4, &cam, 15f64.to_radians(), 25f64.to_radians()) {
        let img = GrayImage::from_u8(640, 480, &v.image).unwrap();
        let Ok(o) = extract_fields(&img, &ClassicalConfig::default(), &mut ChaCha8Rng::seed_from_u64(7)) else {
            continue; // refused with a reason (too few lines, too tilted)
        };
        frames += 1;
        competing += usize::from(o.up_ambiguity_rad > 0.0);
        let truth = v.up_in_camera;
        let mut cal = Calibrator::new(Config::default()).unwrap();
        cal.push(&o.observation).unwrap();
        let Ok(rep) = cal.solve() else { continue };
        let g = angle_deg(&rep.estimate.views[0].up_in_camera, &truth);
        within_1deg += usize::from(g <= 1.0);
        let Some(u) = rep.uncertainty.as_ref() else { continue }; // "not observable"
        let sg = u.views[0].gravity_rad.to_degrees();
        assert!(g <= 3.0 * sg, "scene {seed}: gravity {g:.2}° off with a reported {sg:.2}°");
        if let Some(fe) = rep.estimate.focal_px {
            let (e, sf) = ((fe / F).ln().abs(), u.focal_px / fe);
            assert!(e <= 3.0 * sf, "scene {seed}: focal {:+.1} % with a reported {:.1} %", e * 100.0, sf * 100.0);
        }
    }
    eprintln!("{frames} frames, {within_1deg} within 1° of gravity, {competing} with competing readings");
    // Measured: 34 of 38 frames within 1°, 2 with competing readings, none beyond 3 σ. The
    // test keeps the weak views honest; most views must still be right (80 %).
    assert!(frames >= 30 && within_1deg * 5 >= frames * 4, "{within_1deg} of {frames} within 1°");
    assert!(competing >= 1, "no frame with competing readings: the test no longer exercises them");
}
