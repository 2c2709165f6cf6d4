//! Spec B.9 check 3: the joint registration started at the truth must not drift.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // test helpers outside #[test] fns
mod common;

use calib_multilidar::extract::{ExtractConfig, WorldBox, extract_target};
use calib_multilidar::registration::{RegistrationConfig, register};
use calib_synth::multilidar::{Scenario, generate};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn truth_views(noise_m: f64, seed: u64) -> Vec<Vec<Vector3<f64>>> {
    let mut sc = Scenario::u_turn(false);
    sc.lidar.range_noise_m = noise_m;
    let data = generate(&sc, seed);
    let c = sc.scene.target_centre();
    let bx = WorldBox { min: c - Vector3::new(2.0, 2.0, 1.3), max: c + Vector3::new(2.0, 2.0, 1.5) };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut views = Vec::new();
    for sw in &data.sweeps {
        let tf = sw.true_world_from_vehicle * data.true_vehicle_from_lidar[sw.sensor];
        let w: Vec<Vector3<f64>> = sw.points.iter().map(|p| tf.transform_point(&(*p).into()).coords).collect();
        if let Ok(v) = extract_target(&w, &bx, &ExtractConfig::default(), &mut rng) {
            views.push(v);
        }
    }
    views
}

#[test]
fn registration_started_at_truth_does_not_drift() {
    // Zero range noise: any motion is bias of the method (the spec's isotropic JRMPC moves
    // 0.6-1.3 deg here, which the first check below reproduces).
    let views = truth_views(0.0, 3);
    let worst_of = |cfg: &RegistrationConfig| {
        let reg = register(&views, None, cfg).unwrap();
        reg.model_from_world.iter().map(|t| t.rotation.angle().to_degrees()).fold(0.0, f64::max)
    };
    let iso_only = RegistrationConfig {
        iterations_isotropic: 30,
        iterations_refine: 0,
        max_points_per_view: 300,
        ..Default::default()
    };
    let refine = RegistrationConfig { iterations_isotropic: 0, iterations_refine: 10, ..Default::default() };
    let (w_iso, w_ref) = (worst_of(&iso_only), worst_of(&refine));
    println!(
        "views {}: worst rotation isotropic EM {w_iso:.3} deg, point-to-plane refinement {w_ref:.4} deg",
        views.len()
    );
    assert!(w_iso > 0.1, "the isotropic EM was expected to drift (spec B.10), got {w_iso} deg");
    assert!(w_ref < 0.05, "a view moved by {w_ref} deg");
}
