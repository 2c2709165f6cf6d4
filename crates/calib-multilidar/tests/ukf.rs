//! Vehicle-pose filter: accuracy on the synthetic drive and NEES consistency.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // test helpers outside #[test] fns
mod common;

use calib_multilidar::ukf::{self, InitialState, Measurement, State, StateCov, UkfConfig};
use calib_synth::multilidar::{Scenario, generate};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

#[test]
fn smoothed_poses_track_the_synthetic_u_turn() {
    let sc = Scenario::u_turn(false);
    let data = generate(&sc, 5);
    let pn = sc.pose_noise;
    let mut meas = Vec::new();
    for p in &data.poses {
        let (r, pi, y) = p.world_from_vehicle.rotation.euler_angles();
        let t = p.world_from_vehicle.translation.vector;
        let v = [
            pn.position_m.powi(2),
            pn.position_m.powi(2),
            pn.position_m.powi(2),
            pn.roll_pitch_rad.powi(2),
            pn.roll_pitch_rad.powi(2),
            pn.yaw_rad.powi(2),
        ];
        meas.push(Measurement {
            time_s: p.time_s,
            rows: vec![ukf::PX, ukf::PY, ukf::PZ, ukf::PHI, ukf::THETA, ukf::PSI],
            z: DVector::from_vec(vec![t.x, t.y, t.z, r, pi, y]),
            r: DMatrix::from_diagonal(&DVector::from_vec(v.to_vec())),
            source: 0,
        });
    }
    let mut x0 = State::zeros();
    for k in 0..6 {
        x0[meas[0].rows[k]] = meas[0].z[k];
    }
    let init = InitialState { mean: x0, cov: StateCov::identity(), time_s: meas[0].time_s };
    let traj = ukf::filter_and_smooth(&init, &meas[1..], 1, &UkfConfig::default()).unwrap();
    let mut worst: f64 = 0.0;
    let mut worst_yaw: f64 = 0.0;
    for p in data.poses.iter().step_by(7) {
        let t = p.time_s + 0.013;
        let est = traj.pose_at(t, 0.5).unwrap().world_from_vehicle;
        let truth = sc.drive.world_from_vehicle(t);
        worst = worst.max((est.translation.vector - truth.translation.vector).norm());
        worst_yaw = worst_yaw.max(est.rotation.angle_to(&truth.rotation).to_degrees());
    }
    println!("worst position error {:.4} m, rotation {:.4} deg, gated {:?}", worst, worst_yaw, traj.gated_per_source);
    // Measurements have 1 cm / 0.05 deg noise; the smoother averages them, except at the
    // curvature steps of the path (CTRV assumes a smooth yaw rate).
    assert!(worst < 0.02 && worst_yaw < 0.2, "{worst} m {worst_yaw} deg");
}

/// Monte Carlo NEES of filter and smoother on data drawn from the filter's own process model:
/// a consistent filter has mean NEES equal to the state dimension (8).
#[test]
fn filter_and_smoother_are_consistent() {
    let cfg = UkfConfig::default();
    let dt = cfg.max_step_s;
    let steps_per_meas = 5;
    let n_meas = 60;
    let runs = 25;
    let sig = [0.05, 0.05, 0.05, 0.01, 0.01, 0.02];
    let mut nees_f = Vec::new();
    let mut nees_s = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let gauss = |rng: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(rng) };
    for _ in 0..runs {
        let mut x = State::zeros();
        x[ukf::V] = 2.0;
        x[ukf::W] = 0.1;
        let p0 = StateCov::from_diagonal(&nalgebra::SVector::<f64, 8>::from_column_slice(&[
            0.01, 0.01, 1e-4, 0.01, 1e-4, 0.01, 1e-4, 1e-4,
        ]));
        // Initial estimate drawn from the initial covariance around the truth.
        let l0 = p0.cholesky().unwrap().l();
        let e0 = l0 * State::from_fn(|_, _| gauss(&mut rng));
        let init = InitialState { mean: x + e0, cov: p0, time_s: 0.0 };
        let mut truth = Vec::new();
        let mut meas = Vec::new();
        let mut t = 0.0;
        for _ in 0..n_meas {
            for _ in 0..steps_per_meas {
                let q = ukf::process_noise(&x, dt, &cfg);
                let e = nalgebra::SymmetricEigen::new(q);
                let mut w = State::zeros();
                for i in 0..8 {
                    w += e.eigenvectors.column(i) * e.eigenvalues[i].max(0.0).sqrt() * gauss(&mut rng);
                }
                x = ukf::propagate(&x, dt) + w;
                t += dt;
            }
            truth.push(x);
            let rows = vec![ukf::PX, ukf::PY, ukf::PZ, ukf::PHI, ukf::THETA, ukf::PSI];
            let z = DVector::from_iterator(6, rows.iter().zip(&sig).map(|(&r, s)| x[r] + s * gauss(&mut rng)));
            let r = DMatrix::from_diagonal(&DVector::from_iterator(6, sig.iter().map(|s| s * s)));
            meas.push(Measurement { time_s: t, rows, z, r, source: 0 });
        }
        let traj = ukf::filter_and_smooth(&init, &meas, 1, &cfg).unwrap();
        // Node 0 is the initial state; node k+1 is measurement k.
        for (k, xt) in truth.iter().enumerate().skip(5) {
            let mut ef = xt - traj.filtered_means[k + 1];
            let mut es = xt - traj.means[k + 1];
            for a in [ukf::PSI, ukf::PHI, ukf::THETA] {
                ef[a] = (ef[a] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                es[a] = (es[a] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            }
            nees_f.push((ef.transpose() * traj.filtered_covs[k + 1].try_inverse().unwrap() * ef)[(0, 0)]);
            nees_s.push((es.transpose() * traj.covs[k + 1].try_inverse().unwrap() * es)[(0, 0)]);
        }
    }
    let mf = nees_f.iter().sum::<f64>() / nees_f.len() as f64;
    let ms = nees_s.iter().sum::<f64>() / nees_s.len() as f64;
    println!("mean NEES filter {mf:.2} smoother {ms:.2} (n = 8, {} samples)", nees_f.len());
    // 25 independent runs: the run means of a chi2(8) have std ~ sqrt(16/25) = 0.8 even with
    // the time correlation inside a run, so +-2.5 around 8 is a ~3-sigma band.
    assert!((5.5..10.5).contains(&mf), "filter NEES {mf}");
    assert!((5.5..10.5).contains(&ms), "smoother NEES {ms}");
}
