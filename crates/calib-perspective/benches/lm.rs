//! LM cost: one iteration and a full solve for N = 1, 16, 64 views of 160x120 fields
//! (640x480 image), pinhole and division models.
//!
//! `cargo bench --profile test -p calib-perspective --bench lm -- --warm-up-time 1 --measurement-time 3`
//! (the solver uses as many threads as the affinity mask allows: prefix `taskset -c 0` for
//! one core). `lm_iteration_*` is `Calibrator::lm_iteration_from`: linearisation, damped
//! Schur step and the trial's cost; the solver's own loop needs one pass less per iteration
//! (the trial's linearisation brings its cost), see `examples/timing.rs`.
use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation};
use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn calibrator(kind: FieldCameraKind, model: FieldModel, n: usize) -> Calibrator {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let sc = random_scene(kind, n, 640, 480, &mut rng);
    let noise =
        FieldNoise { up_sigma_rad: 1f64.to_radians(), latitude_sigma_rad: 1f64.to_radians(), outlier_fraction: 0.1 };
    let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap_or_else(|e| panic!("{e}"));
    for f in sc.fields(160, 120, &noise, &mut rng) {
        cal.push(&FieldObservation::new(640, 480, f)).unwrap_or_else(|e| panic!("{e}"));
    }
    cal
}

fn bench(c: &mut Criterion) {
    for (kind, model) in
        [(FieldCameraKind::Pinhole, FieldModel::Pinhole), (FieldCameraKind::Division, FieldModel::Division)]
    {
        let mut g = c.benchmark_group(format!("lm_iteration_{}", model.name()));
        for n in [1usize, 16, 64] {
            let cal = calibrator(kind, model, n);
            g.bench_with_input(BenchmarkId::from_parameter(n), &cal, |b, cal| {
                let start = cal.lm_start().unwrap_or_else(|e| panic!("{e}"));
                b.iter(|| cal.lm_iteration_from(&start))
            });
        }
        g.finish();
        let mut g = c.benchmark_group(format!("full_solve_{}", model.name()));
        g.sample_size(10);
        for n in [1usize, 16, 64] {
            let cal = calibrator(kind, model, n);
            g.bench_with_input(BenchmarkId::from_parameter(n), &cal, |b, cal| b.iter(|| cal.solve()));
        }
        g.finish();
    }
}

fn bench_classical(c: &mut Criterion) {
    use calib_core::camera::{Camera, Pinhole};
    use calib_perspective::classical::{ClassicalConfig, GrayImage, extract_fields};
    use calib_synth::perspective::{camera_from_world, render_manhattan};
    let f = 240.0 / 30f64.to_radians().tan();
    let cam: Camera = Pinhole { fx: f, fy: f, cx: 319.5, cy: 239.5 }.into();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let img = render_manhattan(&cam, &camera_from_world(0.1, 0.2, 0.6), 640, 480, 60, &mut rng);
    let img = GrayImage::from_u8(640, 480, &img).unwrap_or_else(|e| panic!("{e}"));
    let cfg = ClassicalConfig::default();
    let mut g = c.benchmark_group("classical_extraction");
    g.sample_size(10);
    g.bench_function("640x480", |b| b.iter(|| extract_fields(&img, &cfg, &mut ChaCha8Rng::seed_from_u64(1))));
    g.finish();
}

criterion_group!(benches, bench, bench_classical);
criterion_main!(benches);
