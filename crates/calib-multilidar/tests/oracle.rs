//! Spec B.9 check 1: with oracle registration the two-stage solve recovers the extrinsics.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // test helpers outside #[test] fns
mod common;

use calib_multilidar::solve::{SolveConfig, ViewInput, solve_two_stage};
use calib_synth::multilidar::{Scenario, generate};
use nalgebra::Vector3;

#[test]
fn oracle_registration_u_turn_recovers_extrinsics() {
    let sc = Scenario::u_turn(false);
    let data = generate(&sc, 7);
    // Oracle: T_R,j = T_e,j T_s* (T_s^0)^-1 T_e,j^-1 with the measured pose nearest the sweep.
    let mut views = Vec::new();
    for sw in &data.sweeps {
        if sw.points.len() < 100 {
            continue;
        }
        let k = data.poses.partition_point(|p| p.time_s < sw.time_s).min(data.poses.len() - 1);
        let te = data.poses[k].world_from_vehicle;
        let s = sw.sensor;
        let tr = te * data.true_vehicle_from_lidar[s] * data.initial_vehicle_from_lidar[s].inverse() * te.inverse();
        views.push(ViewInput { sensor: s, world_from_vehicle: te, model_from_world: tr });
    }
    let c = sc.scene.target_centre();
    let mut corners = [Vector3::zeros(); 8];
    let mut k = 0;
    for dx in [-0.75, 0.75] {
        for dy in [-0.4, 0.4] {
            for dz in [-0.8, 0.8] {
                corners[k] = c + Vector3::new(dx, dy, dz);
                k += 1;
            }
        }
    }
    let out = solve_two_stage(
        &views,
        &data.initial_vehicle_from_lidar,
        &corners,
        (0.2, 3f64.to_radians()),
        &SolveConfig::default(),
    )
    .unwrap();
    let (r, t) = common::s2s_err(&out.vehicle_from_lidar, &data.true_vehicle_from_lidar, 1);
    let (r0, t0) = common::s2s_err(&data.initial_vehicle_from_lidar, &data.true_vehicle_from_lidar, 1);
    println!(
        "views {} S2S init {r0:.3} deg {t0:.2} cm -> {r:.5} deg {t:.4} cm; obs {:?}",
        views.len(),
        out.common_observable
    );
    // Oracle input is noise free: the spec's prototype reaches <= 0.001 deg / 0.03 cm.
    assert!(r < 0.01 && t < 0.1, "S2S {r} deg {t} cm");
    for s in 0..2 {
        let (rv, _) = common::err(&out.vehicle_from_lidar[s], &data.true_vehicle_from_lidar[s]);
        println!(
            "S2V sensor {s}: {rv:.4} deg  {:?}",
            common::rot_err_vec_deg(&out.vehicle_from_lidar[s], &data.true_vehicle_from_lidar[s])
        );
        assert!(rv < 0.3, "S2V rotation sensor {s}: {rv} deg");
    }
    assert!(out.common_observable[3..].iter().all(|&b| b), "U-turn: all rotations observable");
    assert!(!out.common_observable[2], "z translation is never observable from planar motion");
}
