//! End to end on synthetic drives: UKF poses, target extraction, joint registration, solve.
mod common;

use calib_multilidar::{Calibrator, Config, Report, TargetRegion};
use calib_synth::multilidar::{Scenario, generate};

fn run(sc: &Scenario, seed: u64) -> (Report, calib_synth::multilidar::Data) {
    let data = generate(sc, seed);
    let cfg = Config {
        initial_vehicle_from_lidar: data.initial_vehicle_from_lidar.clone(),
        target: TargetRegion::Automatic { max_extent_m: 4.0, margin_m: 0.5 },
        ..Config::default()
    };
    let mut cal = Calibrator::new(cfg).unwrap();
    for o in common::observations(sc, &data) {
        // The simulator casts rays only near the target, so sweeps without it are empty.
        match cal.push(o) {
            Ok(_) | Err(calib_multilidar::Rejected::EmptySweep { .. }) => {}
            Err(e) => panic!("{e}"),
        }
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
            println!("   S2S 0-{s}: {rr:.3} deg {tt:.2} cm");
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
/// fields of view never overlap (front and rear, 120 deg each).
#[test]
fn u_turn_two_sensors() {
    let sc = Scenario::u_turn(false);
    let (rep, data) = run(&sc, 11);
    check_uturn(&rep, &data);
}
