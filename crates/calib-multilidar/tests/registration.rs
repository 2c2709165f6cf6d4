//! Spec B.9 check 3: the joint registration started at the truth must not drift.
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
    // 0.6-1.3 deg here).
    let views = truth_views(0.0, 3);
    for (a, b) in [(0, 5), (0, 10), (30, 10)] {
        let cfg = RegistrationConfig { iterations_isotropic: a, iterations_refine: b, ..Default::default() };
        let reg = register(&views, None, &cfg).unwrap();
        let worst = reg.model_from_world.iter().map(|t| t.rotation.angle().to_degrees()).fold(0.0, f64::max);
        let med = calib_multilidar_median(reg.model_from_world.iter().map(|t| t.rotation.angle().to_degrees()).collect());
        println!("iso {a} refine {b}: worst {worst:.4} median {med:.4} deg");
        for t in reg.model_from_world.iter().step_by(4) { let w = t.rotation.scaled_axis() * 57.3; print!("[{:.3} {:.3} {:.3}] ", w.x, w.y, w.z); }
        println!();
    }
    let reg = register(&views, None, &RegistrationConfig::default()).unwrap();
    let worst = reg
        .model_from_world
        .iter()
        .map(|t| t.rotation.angle().to_degrees())
        .fold(0.0, f64::max);
    let worst_t = reg.model_from_world.iter().map(|t| t.translation.vector.norm()).fold(0.0, f64::max);
    println!("views {} worst rotation {worst:.4} deg, worst translation {:.2} cm, rms median {:?}", views.len(), worst_t * 100.0, reg.view_rms_m.iter().take(5).collect::<Vec<_>>());
    assert!(worst < 0.05, "a view moved by {worst} deg");
}

fn calib_multilidar_median(mut v: Vec<f64>) -> f64 { v.sort_by(|a, b| a.total_cmp(b)); v[v.len() / 2] }

#[test]
fn experiment_perturbed() {
    use nalgebra::{Isometry3, UnitQuaternion, Translation3};
    let mut sc = Scenario::u_turn(false);
    sc.lidar.range_noise_m = 0.02;
    let data = generate(&sc, 3);
    let c = sc.scene.target_centre();
    let bx = WorldBox { min: c - Vector3::new(2.0, 2.0, 1.3), max: c + Vector3::new(2.0, 2.0, 1.5) };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut views = Vec::new();
    let mut truth = Vec::new();
    // Group perturbation: sensor 1 views are all off by the same world-frame error about the target.
    let off = Isometry3::from_parts(Translation3::new(0.05, -0.04, 0.03), UnitQuaternion::from_euler_angles(0.008, -0.006, 0.01));
    let about = Isometry3::translation(c.x, c.y, c.z);
    let g = about * off * about.inverse();
    for sw in &data.sweeps {
        let tf = sw.true_world_from_vehicle * data.true_vehicle_from_lidar[sw.sensor];
        let pert = if sw.sensor == 1 { g } else { Isometry3::identity() };
        let w: Vec<Vector3<f64>> = sw.points.iter().map(|p| (pert * tf).transform_point(&(*p).into()).coords).collect();
        if let Ok(v) = extract_target(&w, &bx, &ExtractConfig::default(), &mut rng) {
            views.push(v);
            truth.push(pert.inverse());
        }
    }
    for (a, b, sig) in [(0, 8, 0.1), (0, 30, 0.1), (20, 8, 0.15)] {
        let cfg = RegistrationConfig { iterations_isotropic: a, iterations_refine: b, sigma0_m: sig, ..Default::default() };
        let reg = register(&views, None, &cfg).unwrap();
        // Relative error between views: compare T_R,j * truth_j^-1 across views (gauge-free).
        let rel: Vec<Isometry3<f64>> = reg.model_from_world.iter().zip(&truth).map(|(t, tt)| t * tt.inverse()).collect();
        let errs: Vec<f64> = rel.iter().map(|r| (rel[0].inverse() * r).rotation.angle().to_degrees()).collect();
        let terr: Vec<f64> = rel.iter().map(|r| (r.transform_point(&c.into()) - rel[0].transform_point(&c.into())).norm()*100.0).collect();
        println!("iso {a} refine {b}: rot err vs view0 median {:.3} max {:.3} deg; target shift median {:.2} max {:.2} cm", calib_multilidar_median(errs.clone()), errs.iter().cloned().fold(0.0, f64::max), calib_multilidar_median(terr.clone()), terr.iter().cloned().fold(0.0, f64::max));
    }
}
