//! The real binary in bag mode on the synthetic `sphere-basic` scenario (ground truth from
//! calib-synth) and on the real SphereCalib example 3 bag.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: panics are failures

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use calib_bag::{BagReader, ReadOptions};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sphere_calibrator"));
    c.env("SOURCE_DATE_EPOCH", "1700000000");
    c
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(bag: &Path, out: &Path, params: &str, extra: &[&str]) -> Output {
    let mut c = bin();
    c.args(["--no-progress", "--bag"]).arg(bag).arg("--output-dir").arg(out);
    c.args(["--ros-args", "--params-file"]).arg(repo().join("config").join(params));
    c.args(extra);
    c.output().unwrap()
}

fn result_pose(json: &serde_json::Value) -> Isometry3<f64> {
    let t = &json["transform"]["transform"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let tr = &t["translation"];
    let q = &t["rotation"];
    Isometry3::from_parts(
        Translation3::new(f(&tr["x"]), f(&tr["y"]), f(&tr["z"])),
        UnitQuaternion::from_quaternion(Quaternion::new(f(&q["w"]), f(&q["x"]), f(&q["y"]), f(&q["z"]))),
    )
}

fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (a.rotation.angle_to(&b.rotation).to_degrees(), (a.translation.vector - b.translation.vector).norm())
}

#[test]
fn synthetic_sphere_basic_matches_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    calib_synth::sphere_bag::write("sphere-basic", &bag, 3, None).unwrap().unwrap();
    let out = dir.path().join("out");
    let o = run(&bag, &out, "sphere_calibrator.yaml", &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    for f in ["result.yaml", "result.json", "output.mcap", "urdf_joint.xml", "scenes.json", "overlay_scene_00.png"] {
        assert!(out.join(f).is_file(), "{f} missing; {stderr}");
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let est = result_pose(&json);
    let truth = calib_synth::sphere::default_camera_from_lidar();
    let (dr, dt) = errors(&est, &truth);
    eprintln!("rotation error {dr:.4} deg, translation error {:.3} cm; {stderr}", dt * 100.0);
    // Noise: 1 cm zero-mean LiDAR range noise, 5 sweeps (~100-300 returns on the ball): LiDAR
    // centre ~1 mm; image noise 2 grey levels at f = 300 px: centre ~0.2 px = ~1 mm at 2 m.
    // Over 10 scenes the crate's 1280x720 / 100-sweep case reaches 0.05 deg / 0.2 cm; here the
    // focal length is a third and the sweeps 20x fewer, so 3x those bounds.
    assert!(dr < 0.15, "rotation error {dr} deg");
    assert!(dt < 0.006, "translation error {dt} m");
    let rms = json["residual_rms"].as_f64().unwrap();
    assert!(rms < 1.0, "reprojection RMS {rms} px"); // centres good to ~0.3 px
    assert_eq!(json["transform"]["header"]["frame_id"], "camera_optical");
    assert_eq!(json["transform"]["child_frame_id"], "lidar");
    assert!(json["observations_used"].as_u64().unwrap() >= 8);
    // Bad inputs are counted with their reasons (one empty, one all-NaN cloud, one bayer image,
    // one image without the ball per scene).
    let reasons: Vec<String> =
        json["rejection_reasons"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
    for r in ["cloud_empty: 2", "image_unsupported_encoding: 1", "image: no candidate"] {
        assert!(reasons.iter().any(|x| x.starts_with(r)), "no '{r}' in {reasons:?}");
    }
    // Covariance: positive diagonal, and the error within 5 reported sigma.
    let cov: Vec<f64> = json["covariance"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let st = (cov[0] + cov[7] + cov[14]).sqrt();
    assert!(st > 0.0 && dt < 5.0 * st.max(1e-4), "translation error {dt} vs sigma {st}");
    // output.mcap: result, tf_static camera <- lidar, overlay, progress.
    let mut r = BagReader::open(out.join("output.mcap"), ReadOptions::default()).unwrap();
    let mut topics = std::collections::BTreeSet::new();
    while let Some(m) = r.next() {
        let m = m.unwrap();
        if m.channel.topic == "/tf_static" {
            let tf: calib_msgs::tf2_msgs::TFMessage = m.decode().unwrap();
            assert_eq!(tf.transforms[0].header.frame_id, "camera_optical");
            assert_eq!(tf.transforms[0].child_frame_id, "lidar");
        }
        if m.channel.topic == "/sphere_calibrator/overlay" {
            let img: calib_msgs::sensor_msgs::Image = m.decode().unwrap();
            assert_eq!((img.width, img.height, img.encoding.as_str()), (320, 240, "rgb8"));
        }
        topics.insert(m.channel.topic.clone());
    }
    for t in ["/sphere_calibrator/result", "/sphere_calibrator/overlay", "/sphere_calibrator/progress", "/tf_static"] {
        assert!(topics.contains(t), "{t} not recorded: {topics:?}");
    }
}

/// The shipped fixture reproduces its expected result (bags/MANIFEST.md).
#[test]
fn fixture_bag_runs() {
    let bag = repo().join("bags/sphere_basic.mcap");
    assert!(bag.is_file(), "fixture missing: {}", bag.display());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = run(&bag, &out, "sphere_calibrator.yaml", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let (dr, dt) = errors(&result_pose(&json), &calib_synth::sphere::default_camera_from_lidar());
    // Same noise as the test above.
    assert!(dr < 0.15 && dt < 0.006, "{dr} deg {dt} m");
}

/// Too few scenes: exit code 1 and the gate's reason in the log.
#[test]
fn too_few_scenes_is_refused_with_reason() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    calib_synth::sphere_bag::write("sphere-basic", &bag, 5, Some(4.0)).unwrap().unwrap();
    let out = dir.path().join("out");
    let o = run(&bag, &out, "sphere_calibrator.yaml", &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("of 8 scenes accepted"), "{stderr}");
}

/// camera_info never arrives: images wait (up to 8), then each further one is a counted
/// `camera_info_missing` rejection; no transform is produced and the exit code says so.
#[test]
fn camera_info_missing_is_counted_and_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("in.mcap");
    calib_synth::sphere_bag::write("sphere-basic", &bag, 6, None).unwrap().unwrap();
    let out = dir.path().join("out");
    let o = run(&bag, &out, "sphere_calibrator.yaml", &["-r", "camera_info:=/no_camera_info"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(!out.join("result.json").exists());
    // 10 scenes + 3 no-ball images + 1 bayer image: at least 13 decodable images, 8 kept.
    assert!(stderr.contains("camera_info_missing"), "{stderr}");
    assert!(stderr.contains("waiting for camera_info"), "{stderr}");
}
