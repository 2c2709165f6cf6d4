//! Real data: OpenCV's chessboard sample (13 views of one 640x480 camera, JPEG) as a bag of
//! CompressedImage, through the node's classical extractor (the board's grid lines are the only
//! straight lines). The focal length from these ordinary views is compared with OpenCV's
//! chessboard calibration of the same images (`scripts/perspective/chessboard_reference.py`,
//! committed output `chessboard_reference.json`), and the estimate must be stable across random
//! subsets of views. Fails (does not skip) when the data is missing.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers outside test fns
use std::path::{Path, PathBuf};
use std::process::Command;

use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::CompressedImage;
use calib_msgs::std_msgs::Header;
use serde_json::Value;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/opencv_chessboard_stereo");
const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scripts/perspective/chessboard_reference.json");

fn views(side: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(DATA)
        .unwrap_or_else(|e| panic!("real data missing at {DATA}: {e}"))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            n.starts_with(side) && n.ends_with(".jpg")
        })
        .collect();
    v.sort();
    assert_eq!(v.len(), 13, "expected 13 {side} views in {DATA}");
    v
}

fn write_bag(path: &Path, files: &[PathBuf]) {
    let mut w = calib_bag::BagWriter::create(path, calib_bag::WriteOptions::default()).unwrap();
    for (i, f) in files.iter().enumerate() {
        let ns = 1_000_000_000 + i as i64 * 500_000_000;
        let msg = CompressedImage {
            header: Header { stamp: Time::from_nanos(ns), frame_id: "camera_optical".into() },
            format: "jpeg".into(),
            data: std::fs::read(f).unwrap(),
        };
        w.write("/camera/image_raw/compressed", ns as u64, &msg).unwrap();
    }
    w.finish().unwrap();
}

/// (focal px, distortion, used views, summary text)
fn calibrate(dir: &Path, name: &str, files: &[PathBuf], model: &str) -> Option<(f64, f64, usize, String)> {
    let bag = dir.join(format!("{name}.mcap"));
    write_bag(&bag, files);
    let out = dir.join(name);
    let o = Command::new(env!("CARGO_BIN_EXE_perspective_calibrator"))
        .env("SOURCE_DATE_EPOCH", "1700000000")
        .args(["--no-progress", "--bag"])
        .arg(&bag)
        .arg("--output-dir")
        .arg(&out)
        .args(["--ros-args", "-r", "image/compressed:=/camera/image_raw/compressed"])
        .args(["-p", &format!("model:={model}"), "-p", "min_frame_interval_s:=0.0", "-p", "min_views:=3"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    if !o.status.success() {
        eprintln!("{name}: no result\n{stderr}");
        return None;
    }
    let r: Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let f = r["model_params"][0].as_f64().unwrap();
    let k = r["model_params"].get(3).and_then(Value::as_f64).unwrap_or(0.0);
    Some((f, k, r["views_used"].as_u64().unwrap() as usize, stderr))
}

/// Used views of a result: (stamp index, unit up in the optical frame).
fn used_ups(dir: &Path, name: &str) -> Vec<(usize, [f64; 3])> {
    let r: Value = serde_json::from_slice(&std::fs::read(dir.join(name).join("result.json")).unwrap()).unwrap();
    r["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["used"].as_bool().unwrap())
        .map(|v| {
            let ns = v["stamp"]["sec"].as_i64().unwrap() * 1_000_000_000 + v["stamp"]["nanosec"].as_i64().unwrap();
            let g = &v["gravity"];
            let up = [-g["x"].as_f64().unwrap(), -g["y"].as_f64().unwrap(), -g["z"].as_f64().unwrap()];
            (((ns - 1_000_000_000) / 500_000_000) as usize, up)
        })
        .collect()
}

#[test]
fn chessboard_views_give_the_opencv_focal_length_and_consistent_subsets() {
    let reference: Value = serde_json::from_slice(&std::fs::read(REFERENCE).unwrap()).unwrap();
    let f_ref = reference["left"]["plumb_bob"]["fx"].as_f64().unwrap();
    let k_ref = reference["left"]["k1_only_square"]["dist"][0].as_f64().unwrap();
    let board_up = &reference["left"]["k1_only_square"]["board_up_in_camera"];
    let dir = tempfile::tempdir().unwrap();
    let left = views("left");
    // All 13 views, one-parameter Brown radial (the lens is barrel-distorted, OpenCV k1 = -0.26)
    // and the principal point at the image centre (OpenCV puts it at (342.4, 235.5), 23 px off).
    let (f, k, used, text) = calibrate(dir.path(), "left_all", &left, "simple_radial")
        .unwrap_or_else(|| panic!("no calibration from the 13 chessboard views"));
    eprintln!(
        "left, simple_radial, 13 views: f {f:.1} px, k1 {k:.3} over {used} views (OpenCV {f_ref:.1}, {k_ref:.3})\n{text}"
    );
    // Measured: f 534.9 px (-0.2 %), k1 -0.263 over 8 keyframes of 13 frames (1 up field
    // only, 2 refused by the intrinsics gate at d2 37 and 12 > 9.2, 2 tracked). Before the gate
    // used each frame's own LM optimum with its covariance there (effective samples = distinct
    // board lines, raised to the segment-level floor in the matrix sense): 7 keyframes,
    // f 527.7 (-1.6 %), 4 frames refused at d2 29-382. Bound: 3 % (the principal point
    // assumption alone moves f by a few percent on these tilted-board views), 0.03 on k1, and
    // at least 7 views used.
    assert!((f / f_ref - 1.0).abs() < 0.03, "focal {f} vs OpenCV {f_ref}");
    assert!((k - k_ref).abs() < 0.03, "k1 {k} vs OpenCV {k_ref}");
    assert!(used >= 7, "only {used} views used");
    // Per-view gravity relative to the board: the chosen vertical is one of the board's grid
    // directions, so the estimated up lies along the board's y axis (angle ~0) or at ~90 deg
    // from it (its x axis). Measured: within 1.5 deg of an
    // axis on all 8 used views; bound 3 deg (curved edges, centre principal point).
    let names: Vec<String> = left.iter().map(|p| p.file_name().unwrap().to_string_lossy().to_string()).collect();
    for (i, up) in used_ups(dir.path(), "left_all") {
        let b = &board_up[&names[i]];
        let b = [b[0].as_f64().unwrap(), b[1].as_f64().unwrap(), b[2].as_f64().unwrap()];
        let d = (up[0] * b[0] + up[1] * b[1] + up[2] * b[2]).abs().min(1.0).acos().to_degrees();
        eprintln!("{}: up {up:.3?}, angle to the board's y axis {d:.2} deg", names[i]);
        assert!(d < 3.0 || (d - 90.0).abs() < 3.0, "{}: up is {d:.1} deg from the board's y axis", names[i]);
    }
    // Spread of the shared estimate over random subsets of 8 views (seeded shuffles).
    let mut fs = Vec::new();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for s in 0..4 {
        let mut idx: Vec<usize> = (0..left.len()).collect();
        for i in (1..idx.len()).rev() {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            idx.swap(i, (state >> 33) as usize % (i + 1));
        }
        let mut pick: Vec<usize> = idx[..8].to_vec();
        pick.sort();
        let files: Vec<PathBuf> = pick.iter().map(|&i| left[i].clone()).collect();
        match calibrate(dir.path(), &format!("subset{s}"), &files, "simple_radial") {
            Some((fs_, ks, u, _)) => {
                eprintln!("subset {s} {pick:?}: f {fs_:.1} px, k1 {ks:.3} over {u} views");
                fs.push(fs_);
            }
            None => eprintln!("subset {s} {pick:?}: no result"),
        }
    }
    let (lo, hi) = fs.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    eprintln!("subsets: {} of 4 calibrated, f range {lo:.1}..{hi:.1} px", fs.len());
    // Measured: 4 of 4 subsets calibrate over 4-6 views each, f 529.3..544.8 px (2.9 % range,
    // about 2 reported sigma of a 4-view solve), k1 -0.253..-0.276. Bounds: all 4 calibrate,
    // each within 3 % of OpenCV, and a range under 5 %.
    assert!(fs.len() == 4, "only {} of 4 subsets calibrated", fs.len());
    assert!(fs.iter().all(|x| (x / f_ref - 1.0).abs() < 0.03), "subset focal lengths {fs:?} vs {f_ref}");
    assert!(hi / lo - 1.0 < 0.05, "subset focal range {lo}..{hi}");
}
