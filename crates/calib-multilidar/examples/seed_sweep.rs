//! Robustness over seeds: the synthetic U-turn (or S-curve) end to end for two sensors with
//! non-overlapping views and for three sensors, one line per seed against the targets
//! (sensor-to-sensor within 0.2 deg and 2 cm, sensor-to-vehicle rotation within 0.3 deg).
//! A seed passes when it meets them or when the calibrator refuses (an error, or the sensor
//! held at its prior with a reason) instead of returning a confident wrong answer; a seed that
//! misses the target with every error within 3 standard deviations of its reported covariances
//! (per axis) is counted apart ("miss, within its 3 sigma"), one beyond that is a FAIL.
//!
//! `cargo run --profile test -p calib-multilidar --features testing --example seed_sweep -- [first] [last] [2|3|both] [uturn|scurve] [pose|gnss]`

use calib_multilidar::testing::{PoseSource, observations_with, rot_err_deg, s2s_err_ref};
use calib_multilidar::{Calibrator, Config};
use calib_synth::multilidar::{Scenario, generate};

fn main() {
    let arg = |i: usize| std::env::args().nth(i);
    let first: u64 = arg(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let last: u64 = arg(2).and_then(|s| s.parse().ok()).unwrap_or(30);
    let rigs: Vec<bool> = match arg(3).as_deref() {
        Some("2") => vec![false],
        Some("3") => vec![true],
        _ => vec![false, true],
    };
    let scurve = arg(4).is_some_and(|s| s == "scurve");
    let verbose = std::env::var_os("VERBOSE").is_some();
    let source = if arg(5).is_some_and(|s| s == "gnss") { PoseSource::GnssAndImu } else { PoseSource::PoseAndImu };
    let mut bad = 0;
    let mut uncertain = 0;
    let mut total = 0;
    for three in rigs {
        let sc = if scurve { Scenario::s_curve(three) } else { Scenario::u_turn(three) };
        let n = sc.vehicle_from_lidar.len();
        println!("== {} sensors, {}, {source:?} ==", n, if scurve { "S-curve" } else { "U-turn" });
        println!(
            "seed | views/sensor | S2S max deg cm | S2V rot max deg | max std deg | max err/sigma | time s | verdict"
        );
        for seed in first..=last {
            total += 1;
            let mut data = generate(&sc, seed);
            if std::env::var_os("TRUTH_INIT").is_some() {
                data.initial_vehicle_from_lidar = data.true_vehicle_from_lidar.clone();
            }
            if verbose {
                for (s, (t, i)) in data.true_vehicle_from_lidar.iter().zip(&data.initial_vehicle_from_lidar).enumerate()
                {
                    println!(
                        "      truth s{s} t {:.4?} r {:.4?} | init t {:.4?} r {:.4?}",
                        t.translation.vector,
                        t.rotation.scaled_axis(),
                        i.translation.vector,
                        i.rotation.scaled_axis()
                    );
                }
            }
            let cfg =
                Config { initial_vehicle_from_lidar: data.initial_vehicle_from_lidar.clone(), ..Config::default() };
            let Ok(mut cal) = Calibrator::new(cfg) else {
                println!("{seed}: bad config");
                bad += 1;
                continue;
            };
            for o in observations_with(&sc, &data, source) {
                let _ = cal.push(o);
            }
            let t0 = std::time::Instant::now();
            let rep = match cal.solve() {
                Ok(r) => r,
                Err(e) => {
                    println!("{seed:4} | refused: {e} | {:.1} s | REFUSED", t0.elapsed().as_secs_f64());
                    continue;
                }
            };
            let dt = t0.elapsed().as_secs_f64();
            let e = &rep.estimate;
            let truth = &data.true_vehicle_from_lidar;
            let held: Vec<usize> =
                (0..n).filter(|&s| e.vehicle_from_lidar[s] == data.initial_vehicle_from_lidar[s]).collect();
            let est_sensors: Vec<usize> = (0..n).filter(|s| !held.contains(s)).collect();
            let r = e.reference;
            let (mut s2s_deg, mut s2s_cm, mut s2v) = (0f64, 0f64, 0f64);
            let mut detail = String::new();
            // Largest error in standard deviations of the reported covariances (per axis): the
            // relative pose against `relative_covariance`, the rotation against `covariance`.
            let mut nsig: f64 = 0.0;
            for &s in &est_sensors {
                let v = rot_err_deg(&e.vehicle_from_lidar[s], &truth[s]);
                s2v = s2v.max(v);
                if s != r {
                    let (a, b) = s2s_err_ref(&e.vehicle_from_lidar, truth, r, s);
                    s2s_deg = s2s_deg.max(a);
                    s2s_cm = s2s_cm.max(b);
                    let rel = (e.vehicle_from_lidar[r].inverse() * e.vehicle_from_lidar[s]).translation.vector
                        - (truth[r].inverse() * truth[s]).translation.vector;
                    let rrel = ((e.vehicle_from_lidar[r].inverse() * e.vehicle_from_lidar[s])
                        * (truth[r].inverse() * truth[s]).inverse())
                    .rotation
                    .scaled_axis()
                        * 180.0
                        / std::f64::consts::PI;
                    let rc = e.relative_covariance[s];
                    // In the covariance's chart: `est = P(x) * truth`.
                    let chart = ((e.vehicle_from_lidar[r].inverse() * e.vehicle_from_lidar[s])
                        * (truth[r].inverse() * truth[s]).inverse())
                    .translation
                    .vector;
                    for k in 0..3 {
                        nsig = nsig.max(chart[k].abs() / rc[(k, k)].max(1e-30).sqrt());
                        nsig = nsig.max(rrel[k].to_radians().abs() / rc[(k + 3, k + 3)].max(1e-30).sqrt());
                        if verbose {
                            println!(
                                "      s{s} rel axis {k}: t {:.2} sig, r {:.2} sig",
                                chart[k].abs() / rc[(k, k)].max(1e-30).sqrt(),
                                rrel[k].to_radians().abs() / rc[(k + 3, k + 3)].max(1e-30).sqrt()
                            );
                        }
                    }
                    detail += &format!(" s{s}: {a:.2}deg {:.1?}cm rotvec(ref frame) {:.2?}deg", rel * 100.0, rrel);
                }
            }
            if verbose {
                println!("     {detail}");
                for (s, (est, tru)) in e.vehicle_from_lidar.iter().zip(truth).enumerate() {
                    let d = (est * tru.inverse()).rotation.scaled_axis() * 180.0 / std::f64::consts::PI;
                    let dt = (est.translation.vector - tru.translation.vector) * 100.0;
                    println!("      s{s} S2V err rotvec(vehicle) {:.3?} deg, t {:.1?} cm", d, dt);
                }
                println!("      held: {:?}", e.observability.held_at_prior);
                for s in 0..n {
                    let sd = e.std(s);
                    let rc = e.relative_covariance[s];
                    println!(
                        "      s{s} std t {:.1?} cm r {:.3?} deg; rel std t {:.1?} cm r {:.3?} deg",
                        [sd[0] * 100.0, sd[1] * 100.0, sd[2] * 100.0],
                        [sd[3].to_degrees(), sd[4].to_degrees(), sd[5].to_degrees()],
                        [rc[(0, 0)].sqrt() * 100.0, rc[(1, 1)].sqrt() * 100.0, rc[(2, 2)].sqrt() * 100.0],
                        [
                            rc[(3, 3)].sqrt().to_degrees(),
                            rc[(4, 4)].sqrt().to_degrees(),
                            rc[(5, 5)].sqrt().to_degrees()
                        ]
                    );
                }
            }
            for &s in &est_sensors {
                let w = (truth[s].rotation * e.vehicle_from_lidar[s].rotation.inverse()).scaled_axis();
                let c = e.covariance[s];
                for k in 0..3 {
                    nsig = nsig.max(w[k].abs() / c[(k + 3, k + 3)].max(1e-30).sqrt());
                    if verbose {
                        println!(
                            "      s{s} S2V rot axis {k}: {:.2} sig",
                            w[k].abs() / c[(k + 3, k + 3)].max(1e-30).sqrt()
                        );
                    }
                }
            }
            let max_std = est_sensors.iter().flat_map(|&s| e.std(s)[3..].to_vec()).fold(0.0, f64::max).to_degrees();
            let ok = s2s_deg < 0.2 && s2s_cm < 2.0 && s2v < 0.3;
            let flagged = rep.warnings.iter().any(|w| w.contains("not trustworthy"));
            let verdict = if ok && held.is_empty() && !flagged {
                "ok"
            } else if ok {
                "ok (but flagged/held)"
            } else if flagged {
                "flagged (not trustworthy)"
            } else if nsig <= 3.0 {
                uncertain += 1;
                "miss, within its 3 sigma"
            } else {
                bad += 1;
                "FAIL"
            };
            println!(
                "{seed:4} | {:?} | {s2s_deg:.3} {s2s_cm:.2} | {s2v:.3} | {max_std:.3} | {nsig:.1} | {dt:.1} | {verdict}{}",
                rep.usage.views_per_sensor,
                if held.is_empty() && !flagged { String::new() } else { format!(" held {held:?}: {:?}", rep.warnings) }
            );
        }
    }
    println!(
        "{bad} of {total} seeds fail (wrong answer without a refusal, error beyond 3 sigma); {uncertain} miss the target within their reported 3 sigma"
    );
}
