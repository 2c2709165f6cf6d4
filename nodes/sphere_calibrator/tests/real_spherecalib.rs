//! The real binary on SphereCalib example 3 (Toth et al., ICRA 2020; MIT; ../shared/data):
//! eight scenes of a ~0.3 m ball, cameras C1 and C2 (1280x1024, f ~ 4540 px), one LiDAR.
//! No ground truth: the checks are the free radius, the reprojection RMS, the leave-one-out
//! spread and the C1-C2 relative pose. The bags are written here from the upstream PNG / xyz
//! files with scenes 2, 3, 4, 6 taken from the other camera's file (upstream swapped them; see
//! scripts/sphere/spherecalib_to_mcap.py, which writes the same bags for a demo), and in the
//! upstream order cloud, image, camera_info (the first image comes before any camera_info).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: panics are failures

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use calib_bag::{BagWriter, Qos, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{CameraInfo, CompressedImage, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

#[path = "../../../crates/calib-sphere/tests/common/spherecalib.rs"]
mod spherecalib;
use spherecalib::intrinsics;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn data() -> PathBuf {
    repo().join("../shared/data")
}

fn run(bag: &Path, out: &Path, cam: &str) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sphere_calibrator"));
    c.env("SOURCE_DATE_EPOCH", "1700000000");
    c.args(["--no-progress", "--bag"]).arg(bag).arg("--output-dir").arg(out);
    c.args(["--ros-args", "--params-file"]).arg(repo().join("config/sphere_calibrator_spherecalib.yaml"));
    for r in [format!("image/compressed:=/{cam}/image/compressed"), format!("camera_info:=/{cam}/camera_info")] {
        c.args(["-r", &r]);
    }
    c.args(["-r", "points:=/lidar/points"]);
    c.output().unwrap()
}

fn stamp(ns: u64) -> Time {
    Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
}

fn write_bag(cam: usize, path: &Path) {
    let ex = spherecalib::example3(&data());
    assert!(ex.exists(), "real data missing at {}", ex.display());
    let frame = format!("c{cam}");
    let mut w = BagWriter::create(path, WriteOptions::default()).unwrap();
    w.add_topic("/lidar/points", "sensor_msgs/msg/PointCloud2", Qos::SENSOR).unwrap();
    w.add_topic(&format!("/{frame}/image/compressed"), "sensor_msgs/msg/CompressedImage", Qos::SENSOR).unwrap();
    w.add_topic(&format!("/{frame}/camera_info"), "sensor_msgs/msg/CameraInfo", Qos::SENSOR).unwrap();
    let [fx, fy, cx, cy] = intrinsics(cam);
    for s in 1..=8usize {
        let t = 1_700_000_000_000_000_000u64 + s as u64 * 1_000_000_000;
        let points = spherecalib::read_xyz(&spherecalib::scan_path(&ex, s));
        let n = points.len() as u32;
        let bytes: Vec<u8> = points.iter().flat_map(|p| p.iter().flat_map(|&x| (x as f32).to_le_bytes())).collect();
        let f = |name: &str, offset| PointField { name: name.into(), offset, datatype: PointField::FLOAT32, count: 1 };
        let cloud = PointCloud2 {
            header: Header { stamp: stamp(t), frame_id: "lidar".into() },
            height: 1,
            width: n,
            fields: vec![f("x", 0), f("y", 4), f("z", 8)],
            is_bigendian: false,
            point_step: 12,
            row_step: 12 * n,
            data: bytes,
            is_dense: true,
        };
        w.write("/lidar/points", t, &cloud).unwrap();
        let png = std::fs::read(spherecalib::image_path(&ex, cam, s)).unwrap();
        let img = CompressedImage {
            header: Header { stamp: stamp(t), frame_id: frame.clone() },
            format: "png".into(),
            data: png,
        };
        w.write(&format!("/{frame}/image/compressed"), t, &img).unwrap();
        let info = CameraInfo {
            header: Header { stamp: stamp(t), frame_id: frame.clone() },
            height: 1024,
            width: 1280,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..Default::default()
        };
        w.write(&format!("/{frame}/camera_info"), t, &info).unwrap();
    }
    w.finish().unwrap();
}

fn result_pose(json: &serde_json::Value) -> Isometry3<f64> {
    let t = &json["transform"]["transform"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let (tr, q) = (&t["translation"], &t["rotation"]);
    Isometry3::from_parts(
        Translation3::new(f(&tr["x"]), f(&tr["y"]), f(&tr["z"])),
        UnitQuaternion::from_quaternion(Quaternion::new(f(&q["w"]), f(&q["x"]), f(&q["y"]), f(&q["z"]))),
    )
}

struct Run {
    result: serde_json::Value,
    scenes: serde_json::Value,
    overlays: usize,
}

fn calibrate(cam: usize, dir: &Path) -> Run {
    let bag = dir.join(format!("c{cam}.mcap"));
    write_bag(cam, &bag);
    let out = dir.join(format!("out_c{cam}"));
    let o = run(&bag, &out, &format!("c{cam}"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "C{cam}: {stderr}");
    let result: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let scenes: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("scenes.json")).unwrap()).unwrap();
    eprintln!("C{cam}: {stderr}\n{}", serde_json::to_string_pretty(&scenes).unwrap());
    let overlays = (0..8).filter(|i| out.join(format!("overlay_scene_{i:02}.png")).is_file()).count();
    Run { result, scenes, overlays }
}

/// Camera C1 (corrected bag): every scene found (the first image arrives before any
/// camera_info and is kept), small residuals, stable leave-one-out. C2 and the C1-C2 relative
/// pose are checked in calib-sphere's real_spherecalib test (same pipeline, no process).
#[test]
fn real_spherecalib_c1_corrected() {
    let dir = tempfile::tempdir().unwrap();
    let r = calibrate(1, dir.path());
    // All 8 scenes accepted in collection (S1 included: it precedes camera_info).
    assert_eq!(r.scenes["scenes"].as_array().unwrap().len(), 8, "{}", r.scenes);
    assert_eq!(r.overlays, 8);
    // The solver keeps >= 7 (measured: scene 6, the farthest and sparsest LiDAR scan with
    // ~100 sphere points, is removed at ~+10 px in v).
    assert!(r.result["observations_used"].as_u64().unwrap() >= 7, "{}", r.result);
    // "Around 0.3 m": free-radius fits of 100-650 points with ~9 mm RMS.
    let radius = r.scenes["mean_free_radius_m"].as_f64().unwrap();
    assert!((radius - 0.3).abs() < 0.015, "{radius}");
    // Measured 3.1 px on a 200-265 px ball radius (~4 mm of LiDAR centre error at 6 m).
    let rms = r.result["residual_rms"].as_f64().unwrap();
    assert!(rms < 6.0, "{rms}");
    // Measured max 0.63 deg / 0.044 m (depth along the narrow-field view is the weak axis).
    let loo = &r.scenes["leave_one_out"];
    assert!(loo["max_rotation_deg"].as_f64().unwrap() < 1.5, "{loo}");
    assert!(loo["max_translation_m"].as_f64().unwrap() < 0.15, "{loo}");
    // Camera 4.4 m behind the LiDAR (the LiDAR centre in the camera frame, z forward).
    let t = result_pose(&r.result);
    let lidar_in_cam = t.translation.vector;
    assert!((4.0..4.8).contains(&lidar_in_cam.z), "{lidar_in_cam}");
}

/// The shipped MCAP as the scout wrote it (files as named upstream): all 8 images are searched
/// (none is lost to the camera_info order), and the foreign images are not passed off as a good fit.
#[test]
fn real_spherecalib_shipped_c1_is_flagged() {
    let bag = data().join("spherecalib/mcap_example3_C1");
    assert!(bag.exists(), "real data missing at {}", bag.display());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = run(&bag, &out, "c1");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let result: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let scenes: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("scenes.json")).unwrap()).unwrap();
    eprintln!("{stderr}\n{result}");
    assert_eq!(scenes["scenes"].as_array().unwrap().len(), 8, "{scenes}");
    let rms = result["residual_rms"].as_f64().unwrap();
    let removed = result["rejection_reasons"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r.as_str().unwrap().contains("removed by the solver"))
        .count();
    // Mixed cameras: either a large RMS or scenes removed, never a clean-looking 3 px fit of all 8.
    assert!(rms > 6.0 || removed >= 2, "rms {rms} removed {removed}");
}
