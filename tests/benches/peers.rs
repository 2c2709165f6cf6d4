//! Speed against peer tools, in the same run on the same inputs (a bench binary printing
//! figures; nothing is asserted):
//!
//! - perspective LM: one iteration (residuals, Jacobians, normal equations of every view and the
//!   Schur solve) of our solver against the spec's numpy prototype
//!   (`../shared/spec/perspective-proto`, `lm.Problem.build` + `schur_solve`), pinhole, 160x120
//!   fields, N = 1 and 16 views, 1 degree noise and 10 % outliers;
//! - sphere image detection: ours (sphere-contour fit with its checks) against OpenCV's
//!   `HoughCircles` + `fitEllipse` on the eight real SphereCalib C1 images (1280x1024), with the
//!   centres of both for comparison.
//!
//! Run it on one core so that both sides get the same CPU (Python's BLAS threads are limited to
//! one as well):
//! `ARBICALIB_PYTHON=.venv/bin/python taskset -c 0 cargo bench -p arbicalib-tests --bench peers`
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use calib_core::camera::Pinhole;
use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation, PerspectiveFields};
use calib_sphere::{DetectorConfig, Image, PixelFormat, detect_sphere};
use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn shared() -> PathBuf {
    root().join("../shared")
}

fn python() -> PathBuf {
    // a relative path is taken from the repository root (cargo runs benches in the crate folder)
    std::env::var_os("ARBICALIB_PYTHON").map(|p| root().join(p)).unwrap_or_else(|| root().join(".venv/bin/python"))
}

/// Run a peer script, returning its JSON lines.
fn peer(script: &str, args: &[String]) -> Vec<serde_json::Value> {
    let out = Command::new(python())
        .arg(root().join("scripts/peers").join(script))
        .args(args)
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .output()
        .unwrap_or_else(|e| panic!("running {} with {}: {e}", script, python().display()));
    assert!(out.status.success(), "{script} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

/// Best of `reps` wall-clock runs, seconds.
fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn perspective_calibrator(n: usize) -> Calibrator {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let sc = random_scene(FieldCameraKind::Pinhole, n, 640, 480, &mut rng);
    let noise =
        FieldNoise { up_sigma_rad: 1f64.to_radians(), latitude_sigma_rad: 1f64.to_radians(), outlier_fraction: 0.1 };
    let mut cal = Calibrator::new(Config { model: FieldModel::Pinhole, ..Config::default() }).unwrap();
    for f in sc.fields(160, 120, &noise, &mut rng) {
        let o = FieldObservation {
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
        };
        cal.push(&o).unwrap();
    }
    cal
}

fn perspective() {
    println!("## perspective LM, one iteration, pinhole, 160x120 fields");
    println!("| views | pixels | ours (ms) | ours (ns/pixel) | numpy prototype (ms) | prototype (ns/pixel) | ratio |");
    println!("|---|---|---|---|---|---|---|");
    let ns = [1usize, 16];
    let proto_dir = shared().join("spec/perspective-proto");
    let mut args = vec![proto_dir.display().to_string()];
    args.extend(ns.iter().map(|n| n.to_string()));
    let theirs = peer("perspective_proto_lm.py", &args);
    for n in ns {
        let cal = perspective_calibrator(n);
        let start = cal.lm_start().unwrap();
        let ours = best_of(if n == 1 { 50 } else { 10 }, || cal.lm_iteration_from(&start));
        let px = (n * 160 * 120) as f64;
        let t = theirs.iter().find(|v| v["n"].as_u64() == Some(n as u64)).expect("prototype figure");
        let pt = t["iteration_s"].as_f64().unwrap();
        println!(
            "| {n} | {px} | {:.2} | {:.0} | {:.1} | {:.0} | {:.0}x |",
            ours * 1e3,
            ours / px * 1e9,
            pt * 1e3,
            pt / px * 1e9,
            pt / ours
        );
    }
}

fn sphere() {
    let dir = shared().join("data/spherecalib/examples/example3/data2D");
    // SphereCalib example 3, camera C1 (the .mat intrinsics; MATLAB's 1-based principal point
    // shifted by -1), the ball's radius and the depth range of the real-data parameter file.
    let cam = Pinhole::new(4531.309970455, 4528.795889127, 656.8552390521, 617.0051258836).unwrap();
    let cfg = DetectorConfig {
        radius_m: 0.3,
        min_depth_m: 4.0,
        max_depth_m: 9.0,
        max_rms_px: 1.5,
        inlier_px: 2.0,
        ..DetectorConfig::default()
    };
    // The same radius range for OpenCV: the ball's apparent radius at the far and near depth.
    let (rmin, rmax) = (cam.fx * 0.3 / 9.0, cam.fx * 0.3 / 4.0);
    println!("\n## sphere image detection, real SphereCalib C1 images (1280x1024), one image at a time");
    println!(
        "| image | ours (ms) | centre (px) | OpenCV Hough+fitEllipse (ms) | OpenCV centre (px) | centre difference (px) |"
    );
    println!("|---|---|---|---|---|---|");
    // Images whose C1/C2 files are swapped upstream are taken from the other file (see
    // scripts/sphere/spherecalib_to_mcap.py).
    let paths: Vec<PathBuf> = (1..=8usize)
        .map(|s| dir.join(format!("C{}_S{s}.png", if [2, 3, 4, 6].contains(&s) { 2 } else { 1 })))
        .collect();
    let mut args = vec![format!("{rmin:.1}"), format!("{rmax:.1}")];
    args.extend(paths.iter().map(|p| p.display().to_string()));
    let theirs = peer("sphere_opencv_detect.py", &args);
    let (mut sum_ours, mut sum_theirs) = (0.0, 0.0);
    for (k, p) in paths.iter().enumerate() {
        let rgb = image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgb8();
        let (w, h) = rgb.dimensions();
        let img = Image::new(w as usize, h as usize, PixelFormat::Rgb8, rgb.into_raw()).unwrap();
        let mut det = None;
        let ours = best_of(3, || {
            det = detect_sphere(&img, &cam, &cfg, &mut ChaCha8Rng::seed_from_u64(1)).ok();
        });
        let t = &theirs[k];
        let pt = t["seconds"].as_f64().unwrap_or(f64::NAN);
        sum_ours += ours;
        sum_theirs += pt;
        let ours_c = det.as_ref().map(|d| d.ellipse_undistorted.center);
        let theirs_c = (t["found"].as_bool() == Some(true))
            .then(|| nalgebra::Vector2::new(t["cx"].as_f64().unwrap(), t["cy"].as_f64().unwrap()));
        let fmt = |c: Option<nalgebra::Vector2<f64>>| {
            c.map_or("not found".to_string(), |c| format!("({:.1}, {:.1})", c.x, c.y))
        };
        let diff = match (ours_c, theirs_c) {
            (Some(a), Some(b)) => format!("{:.1}", (a - b).norm()),
            _ => "-".into(),
        };
        println!(
            "| {} | {:.1} | {} | {:.1} | {} | {diff} |",
            p.file_name().unwrap().to_string_lossy(),
            ours * 1e3,
            fmt(ours_c),
            pt * 1e3,
            fmt(theirs_c)
        );
    }
    println!("| all 8 | {:.0} | | {:.0} | | |", sum_ours * 1e3, sum_theirs * 1e3);
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument picks one part.
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let want = |name: &str| filter.as_deref().is_none_or(|f| name.contains(f));
    if want("perspective") {
        perspective();
    }
    if want("sphere") {
        sphere();
    }
}
