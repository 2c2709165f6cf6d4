//! Covariance calibration: Monte Carlo over seeds of the synthetic U-turn. For every seed the
//! calibrator runs end to end; the errors against the truth are compared with the reported
//! standard deviations (per axis: RMS of error / std, 1 for a calibrated covariance). Runs whose
//! report says "not trustworthy" are counted and left out of the ratios (their covariance is
//! inflated to the prior on purpose); the ratios over all runs are printed as well.
//!
//! `cargo run --profile test -p calib-multilidar --example monte_carlo -- [runs] [sensors]`

use calib_multilidar::testing::observations;
use calib_multilidar::{Calibrator, Config};
use calib_synth::multilidar::{Scenario, generate};

fn main() {
    let runs: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    let three = std::env::args().nth(2).is_some_and(|s| s == "3");
    let sc = Scenario::u_turn(three);
    // Per sensor > 0: sensor-to-sensor error (rotation vector, reference frame... vehicle frame)
    // normalised by the relative std; per sensor: S2V rotation error normalised by its std.
    let mut z_rel: Vec<[f64; 6]> = Vec::new();
    let mut z_abs_rot: Vec<[f64; 3]> = Vec::new();
    let mut z_rel_all: Vec<[f64; 6]> = Vec::new();
    let mut z_abs_rot_all: Vec<[f64; 3]> = Vec::new();
    let mut flagged_runs = 0usize;
    let mut err_rel_deg = Vec::new();
    let mut err_rel_cm = Vec::new();
    for seed in 0..runs {
        let data = generate(&sc, 1000 + seed);
        let cfg = Config { initial_vehicle_from_lidar: data.initial_vehicle_from_lidar.clone(), ..Config::default() };
        let Ok(mut cal) = Calibrator::new(cfg) else { continue };
        for o in observations(&sc, &data) {
            let _ = cal.push(o);
        }
        let t0 = std::time::Instant::now();
        let Ok(rep) = cal.solve() else {
            println!("seed {seed}: solve failed");
            continue;
        };
        let e = &rep.estimate;
        let truth = &data.true_vehicle_from_lidar;
        let r = e.reference;
        let flagged = rep.warnings.iter().any(|w| w.contains("not trustworthy"));
        flagged_runs += usize::from(flagged);
        for s in 0..truth.len() {
            // S2V rotation error in the vehicle frame (left perturbation).
            let w = (truth[s].rotation * e.vehicle_from_lidar[s].rotation.inverse()).scaled_axis();
            let sd = e.std(s);
            let za = [w.x / sd[3], w.y / sd[4], w.z / sd[5]];
            z_abs_rot_all.push(za);
            if !flagged {
                z_abs_rot.push(za);
            }
            if s == r {
                continue;
            }
            let est_rel = e.reference_from_lidar[s];
            let true_rel = truth[r].inverse() * truth[s];
            let d = true_rel * est_rel.inverse();
            let (wt, dt) = (d.rotation.scaled_axis(), true_rel.translation.vector - est_rel.translation.vector);
            let c = e.relative_covariance[s];
            let v = [dt.x, dt.y, dt.z, wt.x, wt.y, wt.z];
            let zr: [f64; 6] = std::array::from_fn(|i| v[i] / c[(i, i)].max(1e-30).sqrt());
            z_rel_all.push(zr);
            if !flagged {
                z_rel.push(zr);
            }
            err_rel_deg.push(wt.norm().to_degrees());
            err_rel_cm.push(100.0 * dt.norm());
        }
        println!(
            "seed {seed}: {:.1} s,{} S2S errors {:.3?} deg {:.2?} cm",
            t0.elapsed().as_secs_f64(),
            if flagged { " FLAGGED (not trustworthy)," } else { "" },
            &err_rel_deg[err_rel_deg.len().saturating_sub(truth.len() - 1)..],
            &err_rel_cm[err_rel_cm.len().saturating_sub(truth.len() - 1)..]
        );
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let names = ["x", "y", "z", "rx", "ry", "rz"];
    println!("runs {runs}, sensors {}, flagged not trustworthy: {flagged_runs}", sc.vehicle_from_lidar.len());
    for (i, n) in names.iter().enumerate() {
        let col: Vec<f64> = z_rel.iter().map(|z| z[i]).collect();
        let all: Vec<f64> = z_rel_all.iter().map(|z| z[i]).collect();
        println!("S2S {n}: RMS(error/std) = {:.2} unflagged, {:.2} all", rms(&col), rms(&all));
    }
    for (i, n) in names[3..].iter().enumerate() {
        let col: Vec<f64> = z_abs_rot.iter().map(|z| z[i]).collect();
        let all: Vec<f64> = z_abs_rot_all.iter().map(|z| z[i]).collect();
        println!("S2V {n}: RMS(error/std) = {:.2} unflagged, {:.2} all", rms(&col), rms(&all));
    }
    println!("S2S error RMS {:.3} deg, {:.2} cm", rms(&err_rel_deg), rms(&err_rel_cm));
}
