//! End to end on rendered man-made scenes (`calib_synth::perspective::render_scene`: textured
//! facades, corridor, boxes, with oblique clutter, 2x2 supersampling and 2-grey-level sensor
//! noise): classical extraction, then the joint solve over the views of each scene.
#![allow(clippy::unwrap_used)] // test helpers outside test fns
use calib_core::camera::{Camera, Division, Pinhole};
use calib_perspective::classical::{ClassicalConfig, ClassicalFields, GrayImage, extract_fields};
use calib_perspective::{Calibrator, Config, FieldModel};
use calib_synth::perspective::{RenderSettings, RenderedView, SceneKind, build_scene, render_view};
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
