//! Full solve for M = 24 and M = 96 reduced sets (n = 100), and static-set detection +
//! reduction of 10^6 raw samples (accelerometer + magnetometer at 100 Hz each).
use calib_imu::{Calibrator, Config, DetectionConfig, SetStats, TimedVector, detect_sets};
use calib_synth::imu::{ImuScenario, generate_recording, generate_sets};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn set_stats(m: usize, seed: u64) -> Vec<SetStats> {
    let data = generate_sets(&ImuScenario::benign(m, 100), 100, seed);
    data.sets
        .iter()
        .map(|(a, mm)| {
            let tv = |v: &[nalgebra::Vector3<f64>]| {
                v.iter().enumerate().map(|(k, v)| TimedVector { t_s: k as f64 * 0.01, v: *v }).collect::<Vec<_>>()
            };
            SetStats::from_samples(&tv(a), &tv(mm), 0.0, 1.0).unwrap_or_else(|| unreachable!())
        })
        .collect()
}

fn bench_solve(c: &mut Criterion) {
    for m in [24usize, 96] {
        let mut cal = Calibrator::new(Config::default()).unwrap_or_else(|_| unreachable!());
        for s in set_stats(m, 1) {
            let _ = cal.push_set(s);
        }
        c.bench_function(&format!("solve_m{m}_n100"), |b| b.iter(|| black_box(cal.solve())));
    }
}

fn bench_reduce(c: &mut Criterion) {
    // 24 holds of 200 s at 100 Hz: ~0.5e6 samples per sensor, 1e6 in total
    let mut sc = ImuScenario::benign(24, 100);
    sc.hold_s = 207.0;
    let rec = generate_recording(&sc, 2);
    let tv = |v: &[(f64, nalgebra::Vector3<f64>)]| v.iter().map(|&(t_s, v)| TimedVector { t_s, v }).collect::<Vec<_>>();
    let (a, m) = (tv(&rec.accel), tv(&rec.mag));
    eprintln!("detection bench: {} accel + {} mag samples", a.len(), m.len());
    let cfg = DetectionConfig::default();
    c.bench_function("detect_reduce_1e6_samples", |b| b.iter(|| black_box(detect_sets(&a, &m, &[], &cfg))));
}

criterion_group!(benches, bench_solve, bench_reduce);
criterion_main!(benches);
