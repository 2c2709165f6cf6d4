//! Bad input is counted and rejected with a reason; nothing panics.
mod common;

use calib_imu::{Calibrator, Config, Error, Observation, Refusal, SampleRejection, Sensor};
use calib_synth::imu::{ImuScenario, generate_recording};
use nalgebra::Vector3;

#[test]
fn bad_samples_are_counted_and_rejected() {
    let mut sc = ImuScenario::benign(12, 250);
    sc.mag_rate_hz = 75.0;
    let rec = generate_recording(&sc, 11);
    let cfg = Config { accel_saturation_m_s2: 2.0 * 9.80665, ..Config::default() };
    let mut c = Calibrator::new(cfg).unwrap();
    common::feed(&mut c, &rec);
    let good = c.progress().samples;
    let t_last = rec.accel.last().unwrap().0;
    let v = Vector3::new(0.1, 0.2, 9.8);
    let cases = [
        (Observation::accel(f64::NAN, v), SampleRejection::NonFinite),
        (Observation::mag(t_last + 1.0, Vector3::new(f64::NAN, 0.0, 1e-5)), SampleRejection::NonFinite),
        (Observation::accel(t_last + 1.0, Vector3::zeros()), SampleRejection::Zero),
        (Observation::mag(t_last + 1.0, Vector3::zeros()), SampleRejection::Zero),
        (Observation::accel(t_last + 1.0, Vector3::new(0.0, 0.0, 19.62)), SampleRejection::Saturated),
        (Observation::accel(t_last - 5.0, v), SampleRejection::OutOfOrder),
        (Observation::accel(t_last, v), SampleRejection::Duplicate),
        (Observation::gyro(f64::INFINITY, v), SampleRejection::NonFinite),
    ];
    for (o, reason) in cases {
        let r = c.push(o).unwrap_err();
        assert_eq!(r.reason, reason, "{o:?}");
        assert_eq!(r.sensor, o.sensor);
        assert!(!r.reason.to_string().is_empty());
    }
    let p = c.progress();
    assert_eq!(p.samples.accel, good.accel);
    assert_eq!(
        (p.samples.non_finite, p.samples.zero, p.samples.saturated, p.samples.out_of_order, p.samples.duplicate),
        (3, 2, 1, 1, 1)
    );
    assert_eq!(p.samples.rejected(), 8);
    // a zero gyro reading is a valid still sample
    assert_eq!(c.push(Observation::gyro(t_last + 2.0, Vector3::zeros())).unwrap().sensor, Sensor::Gyro);
    // the good data still solves
    let rep = c.solve().unwrap();
    assert_eq!(rep.sets_used, 12);
    assert_eq!(rep.samples.rejected(), 8);
}

#[test]
fn saturated_axis_during_holds_loses_those_samples_only() {
    // every other accelerometer sample of the recording saturated on x: dropped, sets survive
    let rec = generate_recording(&ImuScenario::benign(12, 300), 12);
    let mut c = Calibrator::new(Config::default()).unwrap();
    let mut n_sat = 0;
    for (k, &(t, v)) in rec.accel.iter().enumerate() {
        let v = if k % 2 == 0 {
            n_sat += 1;
            Vector3::new(1e9, v.y, v.z)
        } else {
            v
        };
        let _ = c.push(Observation::accel(t, v));
    }
    for &(t, v) in &rec.mag {
        c.push(Observation::mag(t, v)).unwrap();
    }
    let rep = c.solve().unwrap();
    assert_eq!(rep.samples.saturated, n_sat);
    assert_eq!(rep.sets_used, 12, "{:?}", rep.refusals);
}

#[test]
fn duplicated_stream_is_rejected_sample_by_sample() {
    let rec = generate_recording(&ImuScenario::benign(10, 300), 13);
    let mut c = Calibrator::new(Config::default()).unwrap();
    for &(t, v) in &rec.accel {
        c.push(Observation::accel(t, v)).unwrap();
        assert_eq!(c.push(Observation::accel(t, v)).unwrap_err().reason, SampleRejection::Duplicate);
    }
    for &(t, v) in &rec.mag {
        c.push(Observation::mag(t, v)).unwrap();
    }
    let rep = c.solve().unwrap();
    assert_eq!(rep.samples.duplicate, rec.accel.len());
    assert_eq!(rep.sets_used, 10);
}

#[test]
fn magnetometer_that_never_moves_is_refused() {
    let rec = generate_recording(&ImuScenario::benign(14, 300), 14);
    let mut c = Calibrator::new(Config::default()).unwrap();
    for &(t, v) in &rec.accel {
        c.push(Observation::accel(t, v)).unwrap();
    }
    let frozen = rec.mag[0].1;
    for &(t, _) in &rec.mag {
        c.push(Observation::mag(t, frozen)).unwrap();
    }
    let rep = c.solve().unwrap();
    assert!(rep.estimate.is_none());
    let r = rep.refusals.iter().find(|r| matches!(r, Refusal::FieldNotMoving { .. }));
    assert!(r.is_some(), "{:?}", rep.refusals);
    assert!(r.unwrap().to_string().contains("magnetometer"));
    assert!(!c.progress().ready);
}

#[test]
fn empty_and_tiny_inputs_do_not_panic() {
    let c = Calibrator::new(Config::default()).unwrap();
    let rep = c.solve().unwrap();
    assert!(rep.estimate.is_none());
    assert_eq!(rep.refusals, vec![Refusal::TooFewSets { found: 0, required: 9 }]);
    let p = c.progress();
    assert!(!p.ready && p.sets == 0);
    // a handful of samples, all at one instant-ish
    let mut c = Calibrator::new(Config::default()).unwrap();
    for k in 0..5 {
        let _ = c.push(Observation::accel(k as f64 * 0.01, Vector3::new(0.0, 0.0, 9.8)));
        let _ = c.push(Observation::mag(k as f64 * 0.01, Vector3::new(2e-5, 0.0, -4e-5)));
    }
    assert!(c.solve().unwrap().estimate.is_none());
    // pushed sets with too few samples are refused with a reason
    let mut c = Calibrator::new(Config::default()).unwrap();
    let s = calib_imu::SetStats {
        t_start_s: 0.0,
        t_end_s: 1.0,
        accel_n: 3,
        accel_mean: Vector3::z(),
        accel_scatter: nalgebra::Matrix3::identity(),
        mag_n: 3,
        mag_mean: Vector3::x(),
        mag_scatter: nalgebra::Matrix3::identity(),
    };
    assert!(c.push_set(s).is_err());
}

#[test]
fn invalid_config_is_an_error_naming_the_field() {
    let e = Calibrator::new(Config { min_sets: 5, ..Config::default() }).unwrap_err();
    assert!(matches!(e, Error::InvalidConfig { field: "min_sets", .. }));
    assert!(e.to_string().contains("min_sets"));
    let mut cfg = Config::default();
    cfg.detection.window_s = f64::NAN;
    assert!(Calibrator::new(cfg).is_err());
}
