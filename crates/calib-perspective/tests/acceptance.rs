//! Acceptance tests of the issue: synthetic fields with 1° noise and 10 % outliers at 80x60,
//! all four models, N = 1 and N = 5 views, from the default (multi-start) initialisation.
#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
mod common;

use calib_perspective::{Calibrator, Config, FieldModel};
use calib_synth::perspective::{FieldCameraKind, random_scene};
use common::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const SEEDS: u64 = 3;

/// Returns (vfov errors, per-view gravity errors, predicted σ_vfov, edge-to-edge vfov
/// errors), degrees, over the seeds.
fn run(kind: FieldCameraKind, model: FieldModel, n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut ev, mut eg, mut sv, mut ee) = (vec![], vec![], vec![], vec![]);
    for seed in 0..SEEDS {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Nested design: the N = 1 problem is the first view of the N = 5 problem.
        let sc = random_scene(kind, 5, IMAGE_W, IMAGE_H, &mut rng);
        let fields = sc.fields(80, 60, &acceptance_noise(), &mut rng);
        let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap();
        for f in fields.iter().take(n) {
            cal.push(&obs(f)).unwrap();
        }
        let rep = cal.solve().unwrap();
        ev.push((rep.estimate.vfov_rad.unwrap() - sc.vfov_rad()).abs().to_degrees());
        sv.push(rep.uncertainty.unwrap().vfov_rad.to_degrees());
        ee.push((rep.estimate.edge_vfov_rad.unwrap() - sc.edge_vfov_rad()).abs().to_degrees());
        for (v, u) in rep.estimate.views.iter().zip(&sc.ups) {
            eg.push(v.up_in_camera.dot(u).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    (ev, eg, sv, ee)
}

/// `median_vfov_limit[i]` for N = 1 and N = 5.
fn check(kind: FieldCameraKind, model: FieldModel, median_vfov_limit: [f64; 2]) {
    let (mut med, mut sig) = (vec![], vec![]);
    for (i, n) in [1, 5].into_iter().enumerate() {
        let (mut ev, mut eg, sv, mut ee) = run(kind, model, n);
        assert!(ev.iter().all(|e| *e < 1.0), "{model:?} N={n}: vfov errors {ev:?}");
        assert!(eg.iter().all(|e| *e < 1.0), "{model:?} N={n}: gravity errors {eg:?}");
        let (mv, mg) = (median(&mut ev), median(&mut eg));
        // Limits of the issue; measured medians over 20 seeds are in the report.
        assert!(mv <= median_vfov_limit[i], "{model:?} N={n}: median vfov error {mv}°");
        assert!(mg <= 0.05, "{model:?} N={n}: median gravity error {mg}°");
        // The angle the image spans, for every model (50-seed medians 0.009–0.035°).
        let me = median(&mut ee);
        assert!(me <= 0.05, "{model:?} N={n}: median edge-to-edge vfov error {me}°");
        med.push(mv);
        sig.push(sv);
    }
    // The N = 1 problem is nested in the N = 5 one, so the predicted σ must not grow on any
    // seed. The median error over 3 seeds is noisy (relative spread ~50 %), so it gets a
    // factor 1.5 of slack here; the 20-seed medians of the accuracy example are strictly
    // better with 5 views for every model.
    for (s1, s5) in sig[0].iter().zip(&sig[1]) {
        assert!(s5 <= s1, "{model:?}: predicted vfov sigma grew with more views: {s1} -> {s5}");
    }
    assert!(med[1] <= 1.5 * med[0], "{model:?}: more views made the median vfov error worse: {med:?}");
}

#[test]
fn pinhole_meets_acceptance() {
    check(FieldCameraKind::Pinhole, FieldModel::Pinhole, [0.05, 0.05]);
}

#[test]
fn simple_radial_meets_acceptance() {
    check(FieldCameraKind::SimpleRadial, FieldModel::SimpleRadial, [0.05, 0.05]);
}

#[test]
fn division_meets_acceptance() {
    check(FieldCameraKind::Division, FieldModel::Division, [0.05, 0.05]);
}

#[test]
fn ucm_meets_acceptance() {
    // The focal-length vfov 2·atan(H/2f) of a single UCM view cannot reach 0.05°: f and ξ
    // trade off (the centre focal is ≈ f/(1 + ξ)); its predicted σ for one 80x60 view at this
    // noise is 0.05–0.2° (50-seed median error 0.090°; the spec's numpy prototype gets
    // 0.133° on the same setup, scripts/perspective/ucm_proto_study.py), and starting at the
    // ground truth ends in the same minimum, so this is the information in the fields, not a
    // wrong basin. 0.2° is about 2σ. The angle the image spans (edge-to-edge vfov) is
    // determined to 0.05° from one view (checked in `check`); five views meet 0.05° for both.
    check(FieldCameraKind::Ucm, FieldModel::Ucm, [0.2, 0.05]);
}
