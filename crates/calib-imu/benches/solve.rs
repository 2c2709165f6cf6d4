//! Full solve for M = 24 and M = 96 reduced sets (n = 100); a full solve from a streamed
//! recording (24 holds, 100 Hz, detection + every magnetometer sample as a free sample); and
//! static-set detection + reduction of 10^6 raw samples (accelerometer + magnetometer at
//! 100 Hz each). `cargo bench -p calib-imu`
use calib_imu::{Calibrator, Config, DetectionConfig, Observation, SetStats, TimedVector, detect_sets};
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

/// Solve from raw samples: detection, reduction and the fit with the free magnetometer samples
/// (about 2300 between the holds plus those inside them).
fn bench_solve_recording(c: &mut Criterion) {
    let rec = generate_recording(&ImuScenario::benign(24, 300), 4);
    let mut cal = Calibrator::new(Config::default()).unwrap_or_else(|_| unreachable!());
    let mut obs: Vec<Observation> = rec
        .accel
        .iter()
        .map(|&(t, v)| Observation::accel(t, v))
        .chain(rec.mag.iter().map(|&(t, v)| Observation::mag(t, v)))
        .collect();
    obs.sort_by(|a, b| a.sample.t_s.total_cmp(&b.sample.t_s));
    for o in obs {
        let _ = cal.push(o);
    }
    let rep = cal.solve().unwrap_or_else(|_| unreachable!());
    eprintln!("recording bench: {} sets, {} free magnetometer samples", rep.sets_used, rep.free_mag_samples);
    c.bench_function("solve_recording_24_holds_free_mag", |b| b.iter(|| black_box(cal.solve())));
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

/// What the live node does per second of data at 1 kHz Imu (accel + gyro) + 100 Hz
/// MagneticField: push every sample and ask for progress after every message (node-kit's ready
/// check), on top of a recording that already holds 24 sets.
fn bench_live(c: &mut Criterion) {
    let mut sc = ImuScenario::benign(25, 300);
    sc.accel_rate_hz = 1000.0;
    sc.mag_rate_hz = 100.0;
    let rec = generate_recording(&sc, 3);
    let split = rec.truth.holds_s[24].0 - 1.0;
    let mut warm = Calibrator::new(Config::default()).unwrap_or_else(|_| unreachable!());
    let mut obs: Vec<(f64, u8, nalgebra::Vector3<f64>)> = rec
        .accel
        .iter()
        .map(|&(t, v)| (t, 0u8, v))
        .chain(rec.gyro.iter().map(|&(t, v)| (t, 1u8, v)))
        .chain(rec.mag.iter().map(|&(t, v)| (t, 2u8, v)))
        .collect();
    obs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let to_obs = |&(t, k, v): &(f64, u8, nalgebra::Vector3<f64>)| match k {
        0 => Observation::accel(t, v),
        1 => Observation::gyro(t, v),
        _ => Observation::mag(t, v),
    };
    let (before, after): (Vec<_>, Vec<_>) = obs.iter().partition(|o| o.0 < split);
    for o in &before {
        let _ = warm.push(to_obs(o));
    }
    let second: Vec<_> = after.iter().filter(|o| o.0 < split + 1.0).copied().collect();
    eprintln!("live bench: {} sets before, {} samples in the timed second", warm.progress().sets, second.len());
    c.bench_function("live_1s_of_1khz_imu_100hz_mag", |b| {
        b.iter_batched(
            || warm.clone(),
            |mut cal| {
                for o in &second {
                    let _ = cal.push(to_obs(o));
                    if o.1 != 1 {
                        black_box(cal.progress());
                    }
                }
                cal
            },
            criterion::BatchSize::LargeInput,
        )
    });
}

fn config() -> Criterion {
    // a shared 2-core machine: short runs, enough samples for a stable median
    Criterion::default()
        .sample_size(20)
        .measurement_time(std::time::Duration::from_secs(3))
        .warm_up_time(std::time::Duration::from_secs(1))
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_solve, bench_solve_recording, bench_reduce, bench_live
}
criterion_main!(benches);
