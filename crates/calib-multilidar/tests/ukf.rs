//! Vehicle-pose filter: accuracy on the synthetic drive and NEES consistency.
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
        let v = [pn.position_m.powi(2), pn.position_m.powi(2), pn.position_m.powi(2), pn.roll_pitch_rad.powi(2), pn.roll_pitch_rad.powi(2), pn.yaw_rad.powi(2)];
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
