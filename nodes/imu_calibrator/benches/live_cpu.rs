//! CPU of the node at 1 kHz Imu + 100 Hz MagneticField, in-process (no DDS): every message goes
//! through `node_kit::Calibrator::push` as node-kit's live loop does, with `progress()` at
//! 10 Hz (node-kit publishes progress on a timer; 10 Hz is above its default) and one solve
//! per 10 s of data once ready. Prints the CPU time per second of data (= CPU % of one core).
//! `cargo bench -p imu_calibrator --bench live_cpu`
use calib_msgs::arbicalib_msgs::Provenance;
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{Imu, MagneticField};
use calib_synth::imu::{ImuScenario, generate_recording};
use imu_calibrator::{ImuNode, spec};
use node_kit::{Calibrator, Input, Params, RunMode, SolveContext};
use std::time::{Duration, Instant};

fn main() {
    let mut sc = ImuScenario::benign(24, 300);
    sc.accel_rate_hz = 1000.0;
    sc.mag_rate_hz = 100.0;
    let rec = generate_recording(&sc, 3);
    let ns = |t: f64| 1_700_000_000_000_000_000i64 + (t * 1e9).round() as i64;
    let mut inputs: Vec<(f64, Input)> = Vec::new();
    for (k, &(t, a)) in rec.accel.iter().enumerate() {
        let mut m = Imu::default();
        m.header.stamp = Time::from_nanos(ns(t));
        m.header.frame_id = "imu_link".into();
        m.linear_acceleration = calib_convert::imu::to_ros(&a);
        m.angular_velocity = calib_convert::imu::to_ros(&rec.gyro.get(k).map_or(nalgebra::Vector3::zeros(), |g| g.1));
        inputs.push((t, Input::Imu(m)));
    }
    for &(t, v) in &rec.mag {
        let mut m = MagneticField::default();
        m.header.stamp = Time::from_nanos(ns(t));
        m.magnetic_field = calib_convert::imu::to_ros(&v);
        inputs.push((t, Input::MagneticField(m)));
    }
    inputs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let data_s = inputs.last().map_or(0.0, |i| i.0) - inputs.first().map_or(0.0, |i| i.0);
    let params = Params::new("imu_calibrator", spec().params);
    let mut node = ImuNode::from_params(&params).unwrap_or_else(|e| panic!("{e:#}"));
    node.set_mode(RunMode::Live);
    let ctx = SolveContext { provenance: Provenance::default(), stamp: Time::default() };
    let mut out = Vec::new();
    let (mut t_push, mut t_progress, mut t_solve) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let (mut next_progress, mut next_solve, mut solves) = (0.0, 10.0, 0);
    for (t, input) in &inputs {
        let topic = if matches!(input, Input::Imu(_)) { "imu/data_raw" } else { "imu/mag" };
        let s = Instant::now();
        out.clear();
        let _ = node.push(topic, input, &mut out);
        t_push += s.elapsed();
        if *t >= next_progress {
            let s = Instant::now();
            let p = node.progress();
            t_progress += s.elapsed();
            next_progress += 0.1;
            if p.ready && *t >= next_solve {
                let s = Instant::now();
                let r = node.solve(&ctx);
                t_solve += s.elapsed();
                solves += usize::from(r.is_ok());
                next_solve += 10.0;
            }
        }
    }
    let pct = |d: Duration| 100.0 * d.as_secs_f64() / data_s;
    println!(
        "{data_s:.0} s of data, {} Imu + {} MagneticField messages, {solves} solves (PNG report included)",
        rec.accel.len(),
        rec.mag.len()
    );
    println!(
        "CPU of one core: push {:.2} % + progress at 10 Hz {:.2} % + solves {:.2} % = {:.2} %",
        pct(t_push),
        pct(t_progress),
        pct(t_solve),
        pct(t_push + t_progress + t_solve)
    );
    println!("mean solve {:.1} ms", t_solve.as_secs_f64() * 1e3 / solves.max(1) as f64);
}
