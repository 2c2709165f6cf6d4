//! Speed against peer tools, in the same run on the same inputs (a bench binary printing
//! figures; nothing is asserted):
//!
//! - perspective LM: one iteration (residuals, Jacobians, normal equations of every view and the
//!   Schur solve) of our solver against the spec's numpy prototype
//!   (`../shared/spec/perspective-proto`, `lm.Problem.build` + `schur_solve`), pinhole, 160x120
//!   fields, N = 1 and 16 views, 1 degree noise and 10 % outliers;
//! - sphere image detection: ours (sphere-contour fit with its checks) against OpenCV's
//!   `HoughCircles` + `fitEllipse` on the eight real SphereCalib C1 images (1280x1024), with the
//!   centres of both for comparison;
//! - multi-LiDAR static overlap on the real OpenCalib rig (three LiDARs, three road scenes, each
//!   calibrated on its own): our `multilidar_calibrator` (built in the same profile first) against
//!   Open3D 0.19 point-to-plane ICP and Generalized ICP, started from upstream's guess and from
//!   our result, scored by one residual (point-to-plane over pairs within 0.5 m, Open3D) and by
//!   the spread between scenes.
//!
//! Run it on one core so that both sides get the same CPU (Python's BLAS threads are limited to
//! one as well):
//! `cargo build --release -p multilidar_calibrator && ARBICALIB_PYTHON=.venv/bin/python taskset -c 0 cargo bench -p arbicalib-tests --bench peers`
//! (Open3D is not in `.ci/requirements.txt`: `.venv/bin/pip install open3d==0.19.0`; it needs
//! the system's libusb-1.0-0.) A filter argument runs one part: `-- multilidar`.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use calib_perspective::{Calibrator, Config, FieldModel, FieldObservation};
use calib_sphere::{Image, PixelFormat, detect_sphere};
use calib_synth::perspective::{FieldCameraKind, FieldNoise, random_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[path = "../../crates/calib-sphere/tests/common/spherecalib.rs"]
mod spherecalib;

fn root() -> PathBuf {
    arbicalib_tests::workspace_root()
}

fn shared() -> PathBuf {
    root().join("../shared")
}

fn python() -> PathBuf {
    arbicalib_tests::python().unwrap_or_else(|e| panic!("{e}"))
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
        cal.push(&FieldObservation::new(640, 480, f)).unwrap();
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
    let ex3 = spherecalib::example3(&shared().join("data"));
    let cam = spherecalib::camera(1);
    let cfg = spherecalib::detector_config();
    // The same radius range for OpenCV: the ball's apparent radius at the far and near depth.
    let (rmin, rmax) = (cam.fx * 0.3 / 9.0, cam.fx * 0.3 / 4.0);
    println!("\n## sphere image detection, real SphereCalib C1 images (1280x1024), one image at a time");
    println!(
        "| image | ours (ms) | centre (px) | OpenCV Hough+fitEllipse (ms) | OpenCV centre (px) | centre difference (px) |"
    );
    println!("|---|---|---|---|---|---|");
    // Images whose C1/C2 files are swapped upstream are taken from the other file.
    let paths: Vec<PathBuf> = (1..=spherecalib::SCENES).map(|s| spherecalib::image_path(&ex3, 1, s)).collect();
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

/// `T` as 16 row-major numbers.
fn rows(t: &nalgebra::Isometry3<f64>) -> Vec<f64> {
    let m = t.to_homogeneous();
    (0..4).flat_map(|r| (0..4).map(move |c| m[(r, c)])).collect()
}

fn iso_rows(v: &[f64]) -> nalgebra::Isometry3<f64> {
    let m = nalgebra::Matrix4::from_row_slice(v);
    let r = nalgebra::Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Largest rotation (deg) and translation (cm) difference between scenes, per sensor.
fn spread(per_scene: &[Vec<nalgebra::Isometry3<f64>>], s: usize) -> (f64, f64) {
    let mut w = (0.0f64, 0.0f64);
    for a in 0..per_scene.len() {
        for b in a + 1..per_scene.len() {
            let d = per_scene[a][s].inverse() * per_scene[b][s];
            w.0 = w.0.max(d.rotation.angle().to_degrees());
            w.1 = w.1.max((per_scene[a][s].translation.vector - per_scene[b][s].translation.vector).norm() * 100.0);
        }
    }
    w
}

fn multilidar() {
    let data = shared().join("data/opencalib_lidar2lidar");
    let src = data.join("mcap_auto_calib_3scenes/mcap_auto_calib_3scenes.mcap");
    let node = arbicalib_tests::sibling_binary("multilidar_calibrator").unwrap_or_else(|e| panic!("{e}"));
    let dir = tempfile::tempdir().unwrap();
    let scenes = ["0001", "0002", "0003"];
    let mut ours: Vec<Vec<nalgebra::Isometry3<f64>>> = Vec::new();
    let mut ours_s = Vec::new();
    let mut starts = serde_json::Map::new();
    for (k, scene) in scenes.iter().enumerate() {
        // scene k = the k-th message of every topic
        let bag = dir.path().join(format!("scene{k}.mcap"));
        calib_bag::copy_messages(&src, &bag, |_, i| i == k).unwrap();
        let out = dir.path().join(format!("out{k}"));
        let t = Instant::now();
        let o = Command::new(&node)
            .args(["--no-progress", "--bag"])
            .arg(&bag)
            .arg("--output-dir")
            .arg(&out)
            .args(["--ros-args", "--params-file"])
            .arg(root().join("config/multilidar_calibrator_opencalib.yaml"))
            .output()
            .unwrap();
        ours_s.push(t.elapsed().as_secs_f64());
        assert!(o.status.success(), "scene {scene}: {}", String::from_utf8_lossy(&o.stderr));
        let ex: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("extrinsics.json")).unwrap()).unwrap();
        let sensors: Vec<nalgebra::Isometry3<f64>> = ex["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                let v = |key: &str| -> Vec<f64> {
                    s[key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
                };
                let (t, q) = (v("xyz_rpy_deg"), v("quaternion_xyzw"));
                nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::new(t[0], t[1], t[2]),
                    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])),
                )
            })
            .collect();
        let mut m = serde_json::Map::new();
        for (s, t) in sensors.iter().enumerate().skip(1) {
            m.insert(s.to_string(), serde_json::json!(rows(t)));
        }
        starts.insert(scene.to_string(), serde_json::Value::Object(m));
        ours.push(sensors);
    }
    let starts_file = dir.path().join("starts.json");
    std::fs::write(&starts_file, serde_json::to_vec(&serde_json::Value::Object(starts)).unwrap()).unwrap();
    let theirs = peer(
        "multilidar_open3d_icp.py",
        &[data.join("lidar2lidar/auto_calib/data").display().to_string(), starts_file.display().to_string()],
    );
    println!(
        "\n## multi-LiDAR static overlap, real OpenCalib rig, each scene on its own (left = 1, right = 2, to top)"
    );
    println!(
        "our node, whole run per scene (bag read, 3 clouds, solve, files): {}",
        ours_s.iter().map(|s| format!("{s:.2} s")).collect::<Vec<_>>().join(", ")
    );
    println!(
        "| method | start | sensor | seconds per scene (mean) | point-to-plane RMS (m, per scene) | median abs (m) | spread between scenes | moved from ours |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (method, start) in [
        ("as_given", "ours"),
        ("point_to_plane", "guess"),
        ("gicp", "guess"),
        ("point_to_plane", "ours"),
        ("gicp", "ours"),
    ] {
        for s in 1..3usize {
            let rowsel: Vec<&serde_json::Value> = scenes
                .iter()
                .filter_map(|sc| {
                    theirs.iter().find(|v| {
                        v["scene"].as_str() == Some(sc)
                            && v["sensor"].as_u64() == Some(s as u64)
                            && v["method"].as_str() == Some(method)
                            && v["start"].as_str() == Some(start)
                    })
                })
                .collect();
            if rowsel.len() != scenes.len() {
                continue;
            }
            let per_scene: Vec<Vec<nalgebra::Isometry3<f64>>> = rowsel
                .iter()
                .map(|v| {
                    let t =
                        iso_rows(&v["T"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>());
                    vec![nalgebra::Isometry3::identity(), t, t]
                })
                .collect();
            let (sr, st) = spread(&per_scene, s);
            let moved = per_scene
                .iter()
                .zip(&ours)
                .map(|(t, o)| (o[s].inverse() * t[s]).rotation.angle().to_degrees())
                .fold(0.0f64, f64::max);
            let secs = rowsel.iter().map(|v| v["seconds"].as_f64().unwrap_or(0.0)).sum::<f64>() / rowsel.len() as f64;
            let f = |key: &str| {
                rowsel
                    .iter()
                    .map(|v| format!("{:.3}", v[key].as_f64().unwrap_or(f64::NAN)))
                    .collect::<Vec<_>>()
                    .join(" / ")
            };
            let name = if method == "as_given" { "ours (arbicalib)" } else { method };
            println!(
                "| {name} | {start} | {s} | {} | {} | {} | {sr:.3} deg, {st:.1} cm | {} |",
                if method == "as_given" { "-".to_string() } else { format!("{secs:.2}") },
                f("rms_m"),
                f("median_m"),
                if method == "as_given" { "-".to_string() } else { format!("{moved:.3} deg") }
            );
        }
    }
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
    if want("multilidar") {
        multilidar();
    }
}
