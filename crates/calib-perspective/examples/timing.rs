//! CPU-time (not wall-time) measurement of one LM iteration, for loaded machines where
//! criterion's wall-clock figures are inflated by other processes.
//!
//! `cargo run --release -p calib-perspective --example timing -- [views] [iterations] [pinhole|division|ucm|simple_radial] [solves] [per-view]`
//!
//! Single core: prefix `taskset -c 0` (the solver's thread count follows the affinity mask).
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on generated data: abort loudly
use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation, PerspectiveFields};
use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// User + system CPU seconds of this process (Linux /proc, 100 Hz ticks).
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn main() {
    let mut a = std::env::args().skip(1);
    let n: usize = a.next().and_then(|s| s.parse().ok()).unwrap_or(16);
    let iters: usize = a.next().and_then(|s| s.parse().ok()).unwrap_or(20);
    let which = a.next().unwrap_or_default();
    let solves: usize = a.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    let per_view = a.next().as_deref() == Some("per-view");
    let (kind, model) = match which.as_str() {
        "division" => (FieldCameraKind::Division, FieldModel::Division),
        "ucm" => (FieldCameraKind::Ucm, FieldModel::Ucm),
        "simple_radial" => (FieldCameraKind::SimpleRadial, FieldModel::SimpleRadial),
        _ => (FieldCameraKind::Pinhole, FieldModel::Pinhole),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let sc = random_scene(kind, n, 640, 480, &mut rng);
    let noise =
        FieldNoise { up_sigma_rad: 1f64.to_radians(), latitude_sigma_rad: 1f64.to_radians(), outlier_fraction: 0.1 };
    let mut cal = Calibrator::new(Config { model, ..Config::default() }).unwrap();
    for f in sc.fields(160, 120, &noise, &mut rng) {
        cal.push(&FieldObservation {
            stamp_ns: 0,
            image_width: 640,
            image_height: 480,
            fields: PerspectiveFields {
                width: f.width,
                height: f.height,
                up: f.up,
                latitude: f.latitude,
                up_confidence: f.up_confidence,
                latitude_confidence: f.latitude_confidence,
            },
            gravity_prior: None,
            effective_samples: None,
            intrinsics_sigma_floor: None,
        })
        .unwrap();
    }
    if per_view {
        // The session-3 kernels (one lift per pixel and view), for before/after figures.
        cal.use_per_view_kernels();
        println!("per-view kernels");
    }
    let start = cal.lm_start().unwrap();
    let (c0, t0) = (cpu_seconds(), std::time::Instant::now());
    let mut acc = 0.0;
    let mut best = f64::INFINITY;
    for _ in 0..iters {
        let t = std::time::Instant::now();
        acc += cal.lm_iteration_from(&start).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
    }
    let (cpu, wall) = (cpu_seconds() - c0, t0.elapsed().as_secs_f64());
    let px = (n * 160 * 120) as f64;
    println!(
        "{} N={n}: one LM iteration {:.2} ms CPU ({:.2} ms wall), {:.1} ns CPU per pixel per iteration [{acc:.3e}]",
        model.name(),
        cpu / iters as f64 * 1e3,
        wall / iters as f64 * 1e3,
        cpu / iters as f64 / px * 1e9
    );
    // The fastest iteration is the least disturbed by other processes on a loaded machine.
    println!("  fastest iteration {:.2} ms wall, {:.1} ns per pixel", best * 1e3, best / px * 1e9);
    // The solver's own loop: step + one linearisation of the candidate per iteration.
    let (c0, t0) = (cpu_seconds(), std::time::Instant::now());
    let (_, ran) = cal.lm_iterations_from(&start, iters);
    let (cpu, wall) = (cpu_seconds() - c0, t0.elapsed().as_secs_f64());
    println!(
        "  solver LM loop: {:.2} ms CPU ({:.2} ms wall) per iteration over {ran} iterations",
        cpu / ran.max(1) as f64 * 1e3,
        wall / ran.max(1) as f64 * 1e3
    );
    let solves = solves.max(1);
    let (c0, t0) = (cpu_seconds(), std::time::Instant::now());
    let mut best = f64::INFINITY;
    let mut iterations = 0;
    for _ in 0..solves {
        let t = std::time::Instant::now();
        iterations = cal.solve().unwrap().iterations;
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "full solve: {:.1} ms CPU ({:.1} ms wall), fastest {:.1} ms wall, {iterations} iterations",
        (cpu_seconds() - c0) * 1e3 / solves as f64,
        t0.elapsed().as_secs_f64() * 1e3 / solves as f64,
        best * 1e3,
    );
}
