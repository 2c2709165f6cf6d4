//! CPU-time (not only wall-time) measurement of LM iterations and full solves, for loaded
//! machines where criterion's wall-clock figures are inflated by other processes.
//!
//! `cargo run --release -p calib-perspective --example timing -- [views] [iterations] [pinhole|division|ucm|simple_radial] [solves] [per-view|iter-only]`
//!
//! Single core: prefix `taskset -c 0` (the solver's thread count follows the affinity mask).
//! Wall figures are the fastest of the repeats; CPU figures are the mean of the main thread's
//! scheduler run time (`/proc/thread-self/sched`) over the repeats: on one core they include
//! what other processes cost it (caches), with worker threads they are only the main thread's
//! share (use the wall figures there).
#![allow(clippy::unwrap_used, clippy::expect_used)] // study binary on generated data: abort loudly
use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation};
use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Run time of this thread in seconds and its involuntary context switches (Linux
/// `/proc/thread-self/sched`; zeros elsewhere).
fn thread_cpu() -> (f64, u64) {
    let s = std::fs::read_to_string("/proc/thread-self/sched").unwrap_or_default();
    let field = |name: &str| {
        s.lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .and_then(|l| l.rsplit(':').next())
            .map(|v| v.trim().to_string())
    };
    let ms: f64 = field("se.sum_exec_runtime").and_then(|v| v.parse().ok()).unwrap_or(0.0);
    let inv: u64 = field("nr_involuntary_switches").and_then(|v| v.parse().ok()).unwrap_or(0);
    (ms * 1e-3, inv)
}

/// Mean CPU time and fastest wall time of `f` over `reps` runs, and how many ran without
/// an involuntary context switch. (The scheduler's run time is brought up to date only at
/// ticks and switches, so the CPU figure is the mean over all runs, not the fastest.)
fn fastest<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64, usize, T) {
    let reps = reps.max(1);
    let (mut wall, mut clean) = (f64::INFINITY, 0);
    let mut last = None;
    let (c_start, _) = thread_cpu();
    for _ in 0..reps {
        let (_, s0) = thread_cpu();
        let t = std::time::Instant::now();
        last = Some(f());
        let w = t.elapsed().as_secs_f64();
        let (_, s1) = thread_cpu();
        wall = wall.min(w);
        clean += usize::from(s1 == s0);
    }
    let cpu = (thread_cpu().0 - c_start) / reps as f64;
    (cpu, wall, clean, last.expect("at least one run"))
}

fn main() {
    let mut a = std::env::args().skip(1);
    let n: usize = a.next().and_then(|s| s.parse().ok()).unwrap_or(16);
    let iters: usize = a.next().and_then(|s| s.parse().ok()).unwrap_or(20);
    let which = a.next().unwrap_or_default();
    let solves: usize = a.next().and_then(|s| s.parse().ok()).unwrap_or(1);
    let last = a.next().unwrap_or_default();
    let per_view = last == "per-view";
    // `iter-only`: only the `iterations` linearise+step+trial-cost runs (for `perf stat`).
    let iter_only = last == "iter-only";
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
        cal.push(&FieldObservation::new(640, 480, f)).unwrap();
    }
    if per_view {
        // The session-3 kernels (one lift per pixel and view), for before/after figures.
        cal.use_per_view_kernels();
        println!("per-view kernels");
    }
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    let px = (n * 160 * 120) as f64;
    let start = cal.lm_start().unwrap();
    // Linearisation + damped step + cost of the candidate (`Calibrator::lm_iteration_from`).
    let (cpu, wall, clean, cost) = fastest(iters, || cal.lm_iteration_from(&start).unwrap());
    println!(
        "{} N={n} ({threads} thread(s)): linearise+step+trial cost {:.2} ms wall, {:.2} ms CPU, \
         {:.1} ns wall per pixel [{clean}/{iters} runs undisturbed, cost {cost:.6e}]",
        model.name(),
        wall * 1e3,
        cpu * 1e3,
        wall / px * 1e9
    );
    if iter_only {
        return;
    }
    // The solver's own loop: a damped step and one linearisation of the candidate, which
    // brings its cost along, per iteration: (time of k + 1 iterations − time of 1) / k
    // (a difference of two fastest / mean runs: noisier than the line above).
    let k = 5;
    let reps = iters.div_ceil(k).max(3);
    let (c1, w1, _, _) = fastest(reps, || cal.lm_iterations_from(&start, 1));
    let (ck, wk, _, (_, ran)) = fastest(reps, || cal.lm_iterations_from(&start, k + 1));
    let per = |t1: f64, tk: f64| (tk - t1) / (ran.saturating_sub(1).max(1)) as f64;
    println!(
        "  solver LM loop iteration (step + linearisation with cost): {:.2} ms wall, {:.2} ms CPU, \
         {:.1} ns wall per pixel",
        per(w1, wk) * 1e3,
        per(c1, ck) * 1e3,
        per(w1, wk) / px * 1e9
    );
    let (cpu, wall, _, rep) = fastest(solves, || cal.solve().unwrap());
    println!(
        "  full solve: {:.1} ms wall, {:.1} ms CPU, {} iterations ({:?}), f = {:.9} px, k = {:.3e}, \
         final cost {:.9e}",
        wall * 1e3,
        cpu * 1e3,
        rep.iterations,
        rep.termination,
        rep.estimate.focal_px.unwrap_or(f64::NAN),
        rep.estimate.distortion,
        rep.final_cost
    );
}
