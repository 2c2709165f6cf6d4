//! Benchmark binary (prints figures; `harness = false`, no criterion: one end-to-end solve takes
//! seconds, so a handful of timed repetitions is the measurement):
//! - end to end (filter, extraction, all registration rounds, solve) for 2 and 3 LiDARs with
//!   200 sweeps per LiDAR on the synthetic U-turn;
//! - the joint registration alone against points per view and the number of mixture components.
//!
//! `cargo bench -p calib-multilidar --bench multilidar` (add `-- quick` for one repetition,
//! `-- registration` for the registration part alone).
use calib_multilidar::registration::{RegistrationConfig, register};
use calib_multilidar::testing::observations;
use calib_multilidar::{Calibrator, Config};
use calib_synth::multilidar::{Scenario, generate};
use nalgebra::Vector3;
use std::time::Instant;

/// Median of the wall times of `reps` runs of `f` (s).
fn time_it(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn end_to_end(reps: usize) {
    println!("end to end, U-turn, 200 sweeps per LiDAR (median of {reps}):");
    for three in [false, true] {
        let mut sc = Scenario::u_turn(three);
        sc.sweep_rate_hz = 200.0 / sc.drive.duration_s();
        let data = generate(&sc, 1);
        let n = sc.vehicle_from_lidar.len();
        let cfg = Config {
            initial_vehicle_from_lidar: data.initial_vehicle_from_lidar.clone(),
            max_sweeps_per_sensor: 200,
            ..Config::default()
        };
        let Ok(mut cal) = Calibrator::new(cfg) else {
            eprintln!("bad bench config");
            continue;
        };
        let t_push = Instant::now();
        for o in observations(&sc, &data) {
            let _ = cal.push(o);
        }
        let push_s = t_push.elapsed().as_secs_f64();
        let sweeps = cal.progress().sweeps_per_sensor;
        let mut views = Vec::new();
        let mut restarted = false;
        let solve_s = time_it(reps, || {
            if let Ok(r) = cal.solve() {
                views = r.usage.views_per_sensor;
                restarted = r.warnings.iter().any(|w| w.contains("run again from its result"));
            }
        });
        println!(
            "  {n} LiDARs, sweeps {sweeps:?}, views with the target {views:?}: push {push_s:.2} s, solve {solve_s:.2} s{}",
            if restarted { " (including a restart of a flagged or suspect first solve)" } else { "" }
        );
    }
}

fn registration(reps: usize) {
    let sc = Scenario::u_turn(false);
    let data = generate(&sc, 2);
    // Sweeps in the world at the true poses and extrinsics (the registration starts there).
    let views: Vec<Vec<Vector3<f64>>> = data
        .sweeps
        .iter()
        .filter(|s| s.points.len() > 800)
        .map(|s| {
            let tf = s.true_world_from_vehicle * data.true_vehicle_from_lidar[s.sensor];
            s.points.iter().map(|p| tf.transform_point(&(*p).into()).coords).collect()
        })
        .collect();
    println!(
        "joint registration alone, {} views (15 isotropic EM + 5 point-to-plane iterations, median of {reps}):",
        views.len()
    );
    println!("  points/view | most components | components | time s");
    for pts in [100usize, 200, 400, 800] {
        for max_centres in [100usize, 300, 800] {
            let cfg = RegistrationConfig {
                max_points_per_view: pts,
                max_centres,
                iterations_isotropic: 15,
                iterations_refine: 5,
                ..RegistrationConfig::default()
            };
            let k = register(
                &views,
                None,
                &RegistrationConfig { iterations_isotropic: 1, iterations_refine: 0, ..cfg.clone() },
            )
            .map(|r| r.centres.len())
            .unwrap_or(0);
            let t = time_it(reps, || {
                let _ = register(&views, None, &cfg);
            });
            println!("  {pts:11} | {max_centres:15} | {k:10} | {t:.3}");
        }
    }
}

fn main() {
    // `cargo bench` passes `--bench`; `quick` asks for one repetition.
    let quick = std::env::args().any(|a| a == "quick");
    let reps = if quick { 1 } else { 3 };
    if !std::env::args().any(|a| a == "registration") {
        end_to_end(reps);
    }
    registration(reps);
}
