//! End to end on synthetic drives: UKF poses, target extraction, joint registration, solve.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)] // test helpers outside #[test] fns
mod common;

use calib_multilidar::testing::PoseSource;
use calib_multilidar::{Calibrator, Config, Report, TargetRegion};
use calib_synth::multilidar::{Scenario, generate};

fn run(sc: &Scenario, seed: u64) -> (Report, calib_synth::multilidar::Data) {
    run_with(sc, seed, PoseSource::PoseAndImu, |o| vec![o])
}

/// Runs the calibrator; `edit` may drop, change or add observations (bad-input tests).
fn run_with(
    sc: &Scenario,
    seed: u64,
    source: PoseSource,
    edit: impl FnMut(calib_multilidar::Observation) -> Vec<calib_multilidar::Observation>,
) -> (Report, calib_synth::multilidar::Data) {
    run_configured(sc, seed, source, |_| {}, edit)
}

/// [`run_with`] with a change of the default configuration.
fn run_configured(
    sc: &Scenario,
    seed: u64,
    source: PoseSource,
    configure: impl FnOnce(&mut Config),
    mut edit: impl FnMut(calib_multilidar::Observation) -> Vec<calib_multilidar::Observation>,
) -> (Report, calib_synth::multilidar::Data) {
    let data = generate(sc, seed);
    let mut cfg = Config {
        initial_vehicle_from_lidar: data.initial_vehicle_from_lidar.clone(),
        target: TargetRegion::Automatic { max_extent_m: 4.0, margin_m: 0.5 },
        ..Config::default()
    };
    configure(&mut cfg);
    let mut cal = Calibrator::new(cfg).unwrap();
    for o in calib_multilidar::testing::observations_with(sc, &data, source).into_iter().flat_map(&mut edit) {
        // The simulator casts rays only near the target, so sweeps without it are empty; the
        // bad-input test checks the other refusals through the counts.
        let _ = cal.push(o);
    }
    let p = cal.progress();
    println!("progress: heading {:.0} deg ready {} {:?}", p.heading_change_rad.to_degrees(), p.ready, p.reasons);
    let rep = cal.solve().unwrap();
    println!(
        "views {:?} pair rms {:.3} -> {:.4} m, reg rms {:.4}, {:?}, held {:?}",
        rep.usage.views_per_sensor,
        rep.residuals.pair_rms_initial_m,
        rep.residuals.pair_rms_final_m,
        rep.residuals.registration_rms_m,
        rep.termination,
        rep.estimate.observability.held_at_prior
    );
    let est = &rep.estimate.vehicle_from_lidar;
    for s in 0..est.len() {
        let (r0, t0) = common::err(&data.initial_vehicle_from_lidar[s], &data.true_vehicle_from_lidar[s]);
        let (r, t) = common::err(&est[s], &data.true_vehicle_from_lidar[s]);
        println!(
            "sensor {s}: S2V init {r0:.2} deg {t0:.1} cm -> {r:.3} deg {t:.1} cm rot err {:?} std {:?}",
            common::rot_err_vec_deg(&est[s], &data.true_vehicle_from_lidar[s]),
            rep.estimate.std(s).map(|v| (v * 1e4).round() / 1e4)
        );
        if s > 0 {
            let (rr, tt) = common::s2s_err(est, &data.true_vehicle_from_lidar, s);
            let rel_e = est[0].inverse() * est[s];
            let rel_t = data.true_vehicle_from_lidar[0].inverse() * data.true_vehicle_from_lidar[s];
            println!(
                "   S2S 0-{s}: {rr:.3} deg {tt:.2} cm  dt(sensor-0 frame) {:.3?}",
                (rel_e.translation.vector - rel_t.translation.vector).map(|v| v * 100.0)
            );
        }
    }
    (rep, data)
}

fn check_uturn(rep: &Report, data: &calib_synth::multilidar::Data) {
    let est = &rep.estimate.vehicle_from_lidar;
    for s in 1..est.len() {
        let (r, t) = common::s2s_err(est, &data.true_vehicle_from_lidar, s);
        assert!(r < 0.2 && t < 2.0, "S2S 0-{s}: {r} deg {t} cm");
    }
    for s in 0..est.len() {
        let (r, _) = common::err(
            &nalgebra::Isometry3::from_parts(Default::default(), est[s].rotation),
            &nalgebra::Isometry3::from_parts(Default::default(), data.true_vehicle_from_lidar[s].rotation),
        );
        assert!(r < 0.3, "S2V rotation sensor {s}: {r} deg");
    }
}

/// U-turn, 2 cm range noise, initial errors up to 3 deg / 20 cm per axis, two sensors whose
/// fields of view never overlap (front and rear, 120 deg each). The pose source is GNSS
/// (NavSatFix-like position fixes, 1 cm) and the IMU yaw rate: the filter has no heading
/// measurement and must infer it from the track.
#[test]
fn u_turn_two_sensors_gnss_pose_source() {
    let sc = Scenario::u_turn(false);
    let (rep, data) = run_with(&sc, 15, PoseSource::GnssAndImu, |o| vec![o]);
    check_uturn(&rep, &data);
}

/// S-curve (two 60 degree arcs): 120 degrees of heading change in two directions determine
/// every sensor-to-vehicle rotation; the front LiDAR sees the target in only ~15 sweeps, so the
/// sensor-to-sensor translation is looser than on the U-turn (0.02-0.05 m over seeds 15-16 in
/// `examples/seed_sweep.rs`): bounded at 6 cm, rotations at the U-turn's 0.3 deg.
#[test]
fn s_curve_two_sensors() {
    let sc = Scenario::s_curve(false);
    let (rep, data) = run(&sc, 15);
    let obs = &rep.estimate.observability;
    assert!(obs.sensor_to_vehicle[3..].iter().all(|&b| b), "{:?}", obs.held_at_prior);
    let est = &rep.estimate.vehicle_from_lidar;
    let (r, t) = common::s2s_err(est, &data.true_vehicle_from_lidar, 1);
    assert!(r < 0.3 && t < 6.0, "S2S {r} deg {t} cm");
    for s in 0..2 {
        let r = est[s].rotation.angle_to(&data.true_vehicle_from_lidar[s].rotation).to_degrees();
        assert!(r < 0.3, "S2V rotation sensor {s}: {r} deg");
    }
}

/// Straight drive: roll about the travel direction and every sensor-to-vehicle translation are
/// undetermined; they are reported and held at the initial value instead of estimated.
#[test]
fn straight_drive_reports_unobservable_directions() {
    let sc = Scenario::straight(false);
    let (rep, data) = run(&sc, 13);
    let obs = &rep.estimate.observability;
    assert_eq!(obs.sensor_to_vehicle, [false, false, false, false, true, true], "{:?}", obs.held_at_prior);
    for axis in ["x", "y", "z", "roll"] {
        assert!(
            obs.held_at_prior.iter().any(|h| h.contains(&format!("sensor-to-vehicle {axis}:"))),
            "{axis} not reported: {:?}",
            obs.held_at_prior
        );
    }
    // Held, not estimated: the common correction of the reference sensor has no roll and no
    // translation, and its reported std is the prior's.
    let r = rep.estimate.reference;
    let d = data.initial_vehicle_from_lidar[r] * rep.estimate.vehicle_from_lidar[r].inverse();
    let w = d.rotation.scaled_axis();
    // Each round's observable basis mixes axes slightly, so "held" is held to 0.1 deg (the
    // initial roll error is up to 3 deg).
    assert!(w.x.abs().to_degrees() < 0.1, "roll correction {} deg", w.x.to_degrees());
    let dt =
        data.initial_vehicle_from_lidar[r].translation.vector - rep.estimate.vehicle_from_lidar[r].translation.vector;
    assert!(dt.norm() < 1e-9, "held translation moved by {dt}");
    let std = rep.estimate.std(r);
    assert!((std[0] - 0.2).abs() < 1e-12 && (std[3] - 3f64.to_radians()).abs() < 1e-12, "{std:?}");
    assert!(rep.warnings.iter().any(|w| w.contains("drive a curve")), "{:?}", rep.warnings);
    // Sensor-to-sensor is determined in theory on a straight drive (spec B.6) but weakly; its
    // error is printed by `run`, not asserted.
}

/// Bad input is counted and reported, and the result survives it: a sensor that never sees the
/// target, a pose source that jumps and stops, NaN points, empty sweeps, out-of-order stamps.
#[test]
fn bad_input_is_counted_and_reported() {
    use calib_multilidar::Observation;
    let sc = Scenario::u_turn(true);
    let mut nan_sweeps = 0usize;
    let mut jumps = 0usize;
    let mut last_sweep: Option<Observation> = None;
    let (rep, data) = run_with(&sc, 14, PoseSource::PoseAndImu, |o| match o {
        // Sensor 2 never sees the target.
        Observation::Sweep(s) if s.sensor == 2 => vec![Observation::Sweep(calib_multilidar::Sweep {
            points: vec![nalgebra::Vector3::new(1.0, 0.0, 0.0); 20],
            ..s
        })],
        Observation::Sweep(mut s) if s.sensor == 0 => {
            let mut out = Vec::new();
            if !s.points.is_empty() && nan_sweeps < 5 {
                nan_sweeps += 1;
                s.points.push(nalgebra::Vector3::new(f64::NAN, 0.0, 1.0));
            }
            // Replay the previous sweep after this one: out of order.
            if let Some(prev) = last_sweep.take() {
                out.push(Observation::Sweep(s.clone()));
                out.push(prev);
            } else {
                out.push(Observation::Sweep(s.clone()));
            }
            if s.time_s > 10.0 && s.time_s < 11.0 {
                last_sweep = Some(Observation::Sweep(s));
            }
            out
        }
        // The pose source jumps by 5 m three times and stops for 3 s.
        Observation::Pose(mut p) => {
            if (p.time_s - 6.0).abs() < 0.03 || (p.time_s - 9.0).abs() < 0.03 || (p.time_s - 14.0).abs() < 0.03 {
                jumps += 1;
                p.world_from_vehicle.translation.vector.x += 5.0;
            }
            if p.time_s > 20.0 && p.time_s < 23.0 { vec![] } else { vec![Observation::Pose(p)] }
        }
        Observation::Imu(i) if i.time_s > 20.0 && i.time_s < 23.0 => vec![],
        o => vec![o],
    });
    let u = &rep.usage;
    println!("usage {u:?}\nwarnings {:?}", rep.warnings);
    assert_eq!(u.input.non_finite_points, nan_sweeps);
    assert!(u.input.out_of_order >= 1);
    assert!(u.input.empty_sweeps > 0);
    assert!(u.motion_gated >= jumps, "gated {} of {jumps} jumps", u.motion_gated);
    assert!(u.longest_pose_gap_s > 2.9);
    assert!(u.no_pose.iter().sum::<usize>() > 0, "sweeps in the pose gap must go unused");
    assert_eq!(u.views_per_sensor[2], 0);
    assert!(rep.warnings.iter().any(|w| w.contains("sensor 2")), "{:?}", rep.warnings);
    assert!(rep.estimate.observability.held_at_prior.iter().any(|h| h.contains("sensor 2")));
    assert_eq!(rep.estimate.vehicle_from_lidar[2], data.initial_vehicle_from_lidar[2]);
    let (r, t) = common::s2s_err(&rep.estimate.vehicle_from_lidar, &data.true_vehicle_from_lidar, 1);
    // Fewer usable sweeps (a 3 s gap, the jumps gated): 1.5x the clean tolerance.
    assert!(r < 0.3 && t < 3.0, "S2S {r} deg {t} cm with bad input");
}

/// Largest error of the result in standard deviations of its own covariances, per axis: each
/// sensor's rotation to the vehicle against `covariance`, and (with `relative`) each sensor's
/// relative pose against `relative_covariance` (chart `est = P(x) * truth`, reference frame).
fn max_error_in_sigmas(rep: &Report, data: &calib_synth::multilidar::Data, relative: bool) -> f64 {
    let e = &rep.estimate;
    let truth = &data.true_vehicle_from_lidar;
    let r = e.reference;
    let mut worst: f64 = 0.0;
    for s in 0..truth.len() {
        let w = (truth[s].rotation * e.vehicle_from_lidar[s].rotation.inverse()).scaled_axis();
        for k in 0..3 {
            worst = worst.max(w[k].abs() / e.covariance[s][(k + 3, k + 3)].sqrt());
        }
        if s == r || !relative {
            continue;
        }
        let d =
            (e.vehicle_from_lidar[r].inverse() * e.vehicle_from_lidar[s]) * (truth[r].inverse() * truth[s]).inverse();
        let (t, w) = (d.translation.vector, d.rotation.scaled_axis());
        let c = e.relative_covariance[s];
        for k in 0..3 {
            worst = worst.max(t[k].abs() / c[(k, k)].sqrt()).max(w[k].abs() / c[(k + 3, k + 3)].sqrt());
        }
    }
    worst
}

/// The warning path: three sensors, seed 13 (see `examples/seed_sweep.rs`), one pass only
/// (`max_restarts = 0`): the early coarse rounds leave the whole rig with a common roll error
/// of about 0.7 degree that the later rounds do not remove, and the left sensor 0.8 degree off.
/// The result must not be a confident wrong answer: it is reported as not trustworthy (the
/// ground-tilt check fires on the rear sensor, the cross-check on the left one), and the
/// rotations to the vehicle lie within 3 standard deviations of the reported covariances (the
/// tilt gives every sensor the prior's roll and pitch variance). The rear sensor's relative
/// height (6-7 cm off) is covered only by the warning.
#[test]
fn u_turn_three_sensors_wrong_result_is_flagged_not_confident() {
    let sc = Scenario::u_turn(true);
    let (rep, data) = run_configured(&sc, 13, PoseSource::PoseAndImu, |c| c.max_restarts = 0, |o| vec![o]);
    let est = &rep.estimate.vehicle_from_lidar;
    let worst_s2s = (1..3).map(|s| common::s2s_err(est, &data.true_vehicle_from_lidar, s).0).fold(0.0, f64::max);
    println!("warnings {:?}", rep.warnings);
    // The case must stay a failing one, or the test no longer exercises the warning path.
    assert!(worst_s2s > 0.2, "seed 13 now meets the target ({worst_s2s} deg): pick another flagged seed");
    assert!(rep.warnings.iter().any(|w| w.contains("not trustworthy")), "{:?}", rep.warnings);
    let nsig = max_error_in_sigmas(&rep, &data, false);
    assert!(nsig <= 3.0, "a rotation error of {nsig:.1} sigma: a confident wrong answer");
}

/// The same seed with the default restarts: the flagged first solve is run again from its own
/// result, which meets the targets; the first solve's flags and the restart stay in
/// the report, and every error is within 3 reported sigma.
#[test]
fn u_turn_three_sensors_flagged_first_solve_is_restarted() {
    let sc = Scenario::u_turn(true);
    let (rep, data) = run(&sc, 13);
    println!("warnings {:?}", rep.warnings);
    check_uturn(&rep, &data);
    assert!(rep.warnings.iter().any(|w| w.starts_with("first solve: ") && w.contains("not trustworthy")));
    assert!(rep.warnings.iter().any(|w| w.contains("run again from its result")), "{:?}", rep.warnings);
    let nsig = max_error_in_sigmas(&rep, &data, true);
    assert!(nsig <= 3.0, "an error of {nsig:.1} sigma");
}

/// The same with three sensors (front, rear, left), none overlapping another; the reported
/// covariances cover the errors (3 sigma).
#[test]
fn u_turn_three_sensors() {
    let sc = Scenario::u_turn(true);
    let (rep, data) = run(&sc, 12);
    check_uturn(&rep, &data);
    let nsig = max_error_in_sigmas(&rep, &data, true);
    assert!(nsig <= 3.0, "an error of {nsig:.1} sigma");
}

/// Too many restarts are refused by name.
#[test]
fn too_many_restarts_are_refused() {
    let err = Calibrator::new(Config { max_restarts: 6, ..Config::default() }).unwrap_err();
    assert!(matches!(err, calib_multilidar::Error::BadConfig { key: "max_restarts", .. }), "{err:?}");
    assert!(Calibrator::new(Config { max_restarts: 0, ..Config::default() }).is_ok());
}

/// A suspect first solve: two sensors, seed 1006, where one pass ends with the rig's common
/// roll error traded against the rear sensor's height (0.77 degree and 15 cm off) and the only
/// sign is a ground tilt of 0.5 degree, below the significance that flags a result. One pass
/// only, the suspicion is a warning; with the default restarts the solve is run again from its
/// result, which is within 0.2 degree and within its reported 3 sigma, with no flag.
#[test]
fn u_turn_two_sensors_suspect_first_solve_is_restarted() {
    let sc = Scenario::u_turn(false);
    let (once, data) = run_configured(&sc, 1006, PoseSource::PoseAndImu, |c| c.max_restarts = 0, |o| vec![o]);
    println!("one pass: warnings {:?}", once.warnings);
    let (r0, _) = common::s2s_err(&once.estimate.vehicle_from_lidar, &data.true_vehicle_from_lidar, 1);
    assert!(r0 > 0.2, "seed 1006 now meets the target in one pass ({r0} deg): pick another suspect seed");
    assert!(once.warnings.iter().any(|w| w.contains("tilted")), "{:?}", once.warnings);
    let (rep, data) = run(&sc, 1006);
    println!("restarted: warnings {:?}", rep.warnings);
    assert!(rep.warnings.iter().any(|w| w.contains("found it suspect")), "{:?}", rep.warnings);
    assert!(!rep.warnings.iter().any(|w| w.contains("not trustworthy")), "{:?}", rep.warnings);
    let est = &rep.estimate.vehicle_from_lidar;
    let (r, t) = common::s2s_err(est, &data.true_vehicle_from_lidar, 1);
    assert!(r < 0.2, "S2S {r} deg {t} cm");
    for s in 0..2 {
        let (rs, _) = common::err(
            &nalgebra::Isometry3::from_parts(Default::default(), est[s].rotation),
            &nalgebra::Isometry3::from_parts(Default::default(), data.true_vehicle_from_lidar[s].rotation),
        );
        assert!(rs < 0.3, "S2V rotation sensor {s}: {rs} deg");
    }
    let nsig = max_error_in_sigmas(&rep, &data, true);
    assert!(nsig <= 3.0, "an error of {nsig:.1} sigma");
}
