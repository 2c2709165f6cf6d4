//! The real binary in bag mode on `calib synth multilidar-*` bags: results against the ground
//! truth in the bag, outputs, unobservable directions, bad input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)] // helpers outside #[test] fns; index loops over sensors
mod common;

use std::path::Path;

use common::*;

/// U-turn, three LiDARs with no overlapping field of view (front, rear, left), 2 cm range
/// noise, initial errors up to 3 deg / 20 cm per axis, odometry (pose + twist) and IMU yaw rate.
#[test]
fn curve_three_lidars_matches_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("curve.mcap");
    calib_synth::multilidar_bag::write("multilidar-curve", &bag, 12, None).unwrap().unwrap();
    let gt = ground_truth(&bag);
    let out = dir.path().join("out");
    let (ok, stderr) = run_bag(&bag, &out, &["-p", &initial_guess_arg(&gt)]);
    assert!(ok, "{stderr}");
    for f in ["result.yaml", "result.json", "extrinsics.yaml", "extrinsics.json", "extrinsics.urdf", "topdown.png"] {
        assert!(out.join(f).is_file(), "{f} missing; {stderr}");
    }
    let ex: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("extrinsics.json")).unwrap()).unwrap();
    let est = sensors_from(&ex, "xyz_rpy_deg");
    let truth = sensors_from(&gt, "true_xyz_rpy_deg");
    let init = sensors_from(&gt, "initial_xyz_rpy_deg");
    for s in 0..3 {
        let (r0, t0) = err(&init[s], &truth[s]);
        let (r, t) = err(&est[s], &truth[s]);
        eprintln!("sensor {s}: S2V {r0:.2} deg {t0:.1} cm -> {r:.3} deg {t:.1} cm");
    }
    // Tolerances: the end-to-end bounds for 2 cm range noise and 1 cm / 0.05 deg pose
    // noise (S2S 0.2 deg / 2 cm, S2V rotation 0.3 deg), with 2 Hz sweeps as the crate's test:
    // its U-turn runs reach 0.02-0.1 deg and 0.3-1 cm S2S, so these bounds are 2-10 times the
    // observed errors, and an initial error (up to 5 deg / 35 cm) left in place fails them.
    for s in 1..3 {
        let (r, t) = err(&rel(&est[0], &est[s]), &rel(&truth[0], &truth[s]));
        assert!(r < 0.2 && t < 2.0, "S2S 0-{s}: {r:.3} deg {t:.2} cm");
    }
    for s in 0..3 {
        let r = est[s].rotation.angle_to(&truth[s].rotation).to_degrees();
        assert!(r < 0.3, "S2V rotation sensor {s}: {r:.3} deg");
    }
    // Planar motion: the common z is held at the prior and reported.
    let res: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let obs: Vec<bool> = res["observable"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
    assert!(!obs[2], "z must be held on planar motion: {obs:?}");
    assert!(obs[3] && obs[4] && obs[5], "rotations determined on a U-turn: {obs:?}");
    let topics = recorded_topics(&out.join("output.mcap"));
    for t in [
        "/multilidar_calibrator/result",
        "/multilidar_calibrator/lidar_front/extrinsic",
        "/multilidar_calibrator/lidar_rear/extrinsic",
        "/multilidar_calibrator/lidar_left/extrinsic",
        "/multilidar_calibrator/merged_cloud",
        "/multilidar_calibrator/progress",
        "/diagnostics",
        "/tf_static",
    ] {
        assert!(topics.0.contains_key(t), "{t} not recorded: {:?}", topics.0.keys());
    }
    // One TFMessage with base_link -> each LiDAR, frames as in the clouds' headers.
    let mut children = topics.1.clone();
    children.sort();
    assert_eq!(children, ["base_link->lidar_front", "base_link->lidar_left", "base_link->lidar_rear"]);
}

/// Straight drive: the ready gate asks for a curve; forced to solve, roll about the travel
/// direction and every sensor-to-vehicle translation are reported and held at the guess.
#[test]
fn straight_drive_holds_unobservable_directions() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("straight.mcap");
    calib_synth::multilidar_bag::write("multilidar-straight", &bag, 22, None).unwrap().unwrap();
    let names = ["-p", "lidar_names:=[lidar_front, lidar_rear]"];
    let guess = initial_guess_arg(&ground_truth(&bag));
    let (ok, stderr) = run_bag(&bag, &dir.path().join("o1"), &[names[0], names[1], "-p", &guess]);
    assert!(!ok, "a straight drive must not pass the ready gate: {stderr}");
    assert!(stderr.contains("drive a curve: yaw change so far 0 degrees"), "{stderr}");
    let out = dir.path().join("o2");
    let (ok, stderr) =
        run_bag(&bag, &out, &[names[0], names[1], "-p", &guess, "-p", "ready_min_heading_change_deg:=0.0"]);
    assert!(ok, "{stderr}");
    let res: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    let obs: Vec<bool> = res["observable"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
    assert_eq!(obs, [false, false, false, false, true, true], "{res}");
    let notes = res["notes"].to_string();
    for axis in ["x", "y", "z", "roll"] {
        assert!(notes.contains(&format!("sensor-to-vehicle {axis}: not determined")), "{axis}: {notes}");
    }
    // Held, not estimated: the reference's translation is its guess (to the 1e-6 m of YAML).
    let ex: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("extrinsics.json")).unwrap()).unwrap();
    let e = ex["sensors"][0]["xyz_rpy_deg"].as_array().unwrap();
    let g = ex["sensors"][0]["initial_xyz_rpy_deg"].as_array().unwrap();
    for i in 0..3 {
        let d = (e[i].as_f64().unwrap() - g[i].as_f64().unwrap()).abs();
        assert!(d < 1e-3, "translation {i} moved by {d} m");
    }
}

/// Bad input: NaN points, an empty sweep, a cloud without z, time going backwards, a pose with
/// a broken quaternion, a topic of the wrong type: counted, named, and the node still solves.
#[test]
fn bad_input_is_counted_and_survived() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bad.mcap");
    write_bad_bag(&bag);
    let out = dir.path().join("out");
    let guess = initial_guess_arg(&ground_truth(&bag));
    let (ok, stderr) = run_bag(&bag, &out, &["-p", "lidar_names:=[lidar_front, lidar_rear]", "-p", &guess]);
    assert!(ok, "{stderr}");
    for r in ["non_finite_points", "empty_sweep", "cloud_missing_field", "time_backwards", "bad_quaternion"] {
        assert!(stderr.contains(r), "summary lacks {r}: {stderr}");
    }
}

#[test]
fn config_files_load() {
    for f in ["multilidar_calibrator.yaml", "multilidar_calibrator_opencalib.yaml"] {
        let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(f);
        let o = bin().args(["--print-params", "--ros-args", "--params-file"]).arg(&cfg).output().unwrap();
        assert!(o.status.success(), "{f}: {}", String::from_utf8_lossy(&o.stderr));
    }
    // A wrong-length initial guess is refused with the numbers.
    let o = bin()
        .args(["--no-progress", "--bag", "/nonexistent.mcap", "--ros-args", "-p", "initial_xyz_rpy:=[1.0, 2.0]"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("initial_xyz_rpy") && e.contains("18"), "{e}");
}

/// The real OpenCalib three-LiDAR rig (top, left, right; standing still in three road scenes),
/// each scene calibrated on its own with config/multilidar_calibrator_opencalib.yaml.
/// No ground truth exists; the checks are the dataset's: the three results agree (same rig,
/// same day) and stay near upstream's initial guess in yaw and translation. Upstream's guess
/// has the side LiDARs level, but their ground planes are tilted 44-50 degrees in their own
/// frames (RANSAC on the raw clouds), so pitch is checked against 45 +- 3 degrees instead.
#[test]
fn opencalib_scenes_agree() {
    let src = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/opencalib_lidar2lidar/mcap_auto_calib_3scenes/mcap_auto_calib_3scenes.mcap"
    ));
    assert!(src.is_file(), "real data missing: {}", src.display());
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/multilidar_calibrator_opencalib.yaml");
    let dir = tempfile::tempdir().unwrap();
    let guess = [[0.0, 0.0, 0.0, 0.0], [-0.0676, 0.6258, -0.3515, 90.0], [-0.0001, -0.4633, -0.4660, -90.0]];
    let mut results: Vec<Vec<nalgebra::Isometry3<f64>>> = Vec::new();
    for scene in 0..3 {
        let bag = dir.path().join(format!("scene{scene}.mcap"));
        write_scene(src, &bag, scene);
        let out = dir.path().join(format!("o{scene}"));
        let mut c = bin();
        c.args(["--no-progress", "--bag"]).arg(&bag).arg("--output-dir").arg(&out);
        c.args(["--ros-args", "--params-file"]).arg(&cfg);
        let o = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "scene {scene}: {stderr}");
        let ex: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("extrinsics.json")).unwrap()).unwrap();
        let est = sensors_from(&ex, "xyz_rpy_deg");
        for s in 1..3 {
            let v: Vec<f64> =
                ex["sensors"][s]["xyz_rpy_deg"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            eprintln!("scene {scene} sensor {s}: {v:.4?}; {}", ex["sensors"][s]["notes"]);
            let g = guess[s];
            let dyaw = (v[5] - g[3] + 540.0).rem_euclid(360.0) - 180.0;
            // Yaw: upstream's guess is a rounded 90 deg; 5 deg covers the observed 2-4 deg.
            assert!(dyaw.abs() < 5.0, "scene {scene} sensor {s}: yaw {} vs guess {}", v[5], g[3]);
            for i in 0..3 {
                // Translation: the guess is a measured lever arm; 15 cm = the prior's 0.2 m less
                // a margin, far below a failed registration (metres, as before the fix).
                assert!((v[i] - g[i]).abs() < 0.15, "scene {scene} sensor {s}: t[{i}] {} vs guess {}", v[i], g[i]);
            }
            assert!((v[4] - 45.0).abs() < 3.0, "scene {scene} sensor {s}: pitch {}", v[4]);
        }
        results.push(est);
    }
    for s in 1..3 {
        for a in 0..3 {
            for b in a + 1..3 {
                let (r, t) = err(&results[a][s], &results[b][s]);
                eprintln!("sensor {s}: scenes {a}/{b} differ by {r:.3} deg {t:.2} cm");
                // Observed largest differences (coarse-to-fine ICP ending at 0.1 m voxels): left
                // 0.22 deg / 1.3 cm, right 0.14 deg / 2.2 cm; Open3D point-to-plane ICP on the
                // same scenes 0.21 / 3.1 and 0.18 / 4.2. Bounds 1.5x ours (0.33 deg, 3.3 cm):
                // above the reported 1-sigma (0.05-0.08 deg, 1.0-1.4 cm) times the ~2 that the
                // largest of three pairwise differences reaches, and failed by the single-scale
                // ICP this replaced (0.40 deg / 2.1 cm, 0.32 deg / 6.8 cm).
                assert!(r < 0.33 && t < 3.3, "sensor {s}: scenes {a}/{b} differ by {r:.3} deg {t:.2} cm");
            }
        }
    }
}

/// Copies scene `k` (the k-th message of every topic) of the OpenCalib bag into its own bag.
fn write_scene(src: &Path, dst: &Path, k: usize) {
    calib_bag::copy_messages(src, dst, |_, i| i == k).unwrap();
}
