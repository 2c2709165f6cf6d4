//! The real SphereCalib example 3 (Toth et al., ICRA 2020; MIT licence), as every test,
//! example and bench reads it: 8 scenes of a ~0.3 m ball seen by cameras C1 / C2
//! (1280x1024) and a LiDAR (~19k points per scan). Data: `../shared/data/spherecalib` beside
//! the repository (see its SOURCE.txt).
//!
//! One copy of the facts about the data (file names, the upstream file swap, the intrinsics
//! typed from the .mat files, the parameters that fit this rig), included with
//! `#[path = ".../tests/common/spherecalib.rs"] mod spherecalib;` by the crate's tests,
//! examples and benches, by the node's real-data test and by the workspace peers bench.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)] // shared test helpers: panics are failures; not every user uses every item

use std::path::{Path, PathBuf};

use calib_core::camera::Pinhole;
use calib_sphere::{Config, DetectorConfig, ExtrinsicConfig, LidarConfig, Sweep};
use nalgebra::Vector3;

/// Number of scenes in example 3.
pub const SCENES: usize = 8;

/// `examples/example3` of the data set, given the directory that holds `spherecalib/`.
pub fn example3(data: &Path) -> PathBuf {
    data.join("spherecalib/examples/example3")
}

/// Scenes whose `C1_S<k>.png` and `C2_S<k>.png` are swapped upstream: in those four the
/// "C1" file shows the background (door, wall corner, plant) exactly where the other four
/// "C2" files show it, and vice versa, while the LiDAR background is identical in all eight
/// scans (the rig did not move). With the files as named, EPnP + LM on the eight centre pairs
/// leaves 18 px (C1) / 21 px (C2) RMS with residuals of opposite sign in the two cameras;
/// with the four swapped back both cameras fit to ~5 px, with the same residual pattern (the
/// LiDAR centre errors, common to both). Camera "C1" is the one of C1_S1 (the upstream
/// result figure overlays C1_S1 with C1's calibration).
pub const SWAPPED_SCENES: [usize; 4] = [2, 3, 4, 6];

/// The image of camera `cam` (1 or 2) in scene `s` (1-based), with the swap undone.
pub fn image_path(ex3: &Path, cam: usize, s: usize) -> PathBuf {
    let file_cam = if SWAPPED_SCENES.contains(&s) { 3 - cam } else { cam };
    ex3.join(format!("data2D/C{file_cam}_S{s}.png"))
}

/// The LiDAR scan of scene `s` (1-based).
pub fn scan_path(ex3: &Path, s: usize) -> PathBuf {
    ex3.join(format!("data3D/L1_S{s}.xyz"))
}

/// The points of an `.xyz` scan (one `x y z ...` line per point; other lines skipped).
pub fn read_xyz(path: &Path) -> Vec<Vector3<f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split_whitespace().filter_map(|t| t.parse().ok()).collect();
            (v.len() >= 3).then(|| Vector3::new(v[0], v[1], v[2]))
        })
        .collect()
}

/// The scan of scene `s` as a sweep.
pub fn sweep(ex3: &Path, s: usize) -> Sweep {
    Sweep { points: read_xyz(&scan_path(ex3, s)), ray_ids: None }
}

/// Intrinsics `[fx, fy, cx, cy]` typed from input3C<k>.mat (fu, fv, u0 - 1, v0 - 1: MATLAB's
/// principal point is 1-based). The files give no distortion.
pub fn intrinsics(cam: usize) -> [f64; 4] {
    if cam == 1 {
        [4531.309970455, 4528.795889127, 658.8552390521 - 1.0, 619.0051258836 - 1.0]
    } else {
        [4548.395994170, 4544.407819680, 704.2156663100 - 1.0, 610.2315252000 - 1.0]
    }
}

/// The pinhole camera of `cam`, optionally with its focal length scaled.
pub fn camera_scaled(cam: usize, focal_scale: f64) -> Pinhole {
    let [fx, fy, cx, cy] = intrinsics(cam);
    Pinhole::new(fx * focal_scale, fy * focal_scale, cx, cy).unwrap()
}

/// The pinhole camera of `cam` as the .mat files give it.
pub fn camera(cam: usize) -> Pinhole {
    camera_scaled(cam, 1.0)
}

/// The LiDAR settings for this rig: the LiDAR looks along +y (no x half-space cut).
pub fn lidar_config() -> LidarConfig {
    LidarConfig { radius_m: 0.3, roi_min_x_m: None, roi_max_range_m: 15.0, inlier_m: 0.03, ..LidarConfig::default() }
}

/// The image detector settings for this rig: the camera sees the ball 5-7 m away (apparent
/// radius 200-265 px at f = 4531 px) while the LiDAR ranges are 1.8-3.2 m: the cameras stand
/// ~4.4 m behind the LiDAR.
pub fn detector_config() -> DetectorConfig {
    DetectorConfig {
        radius_m: 0.3,
        min_depth_m: 4.0,
        max_depth_m: 9.0,
        max_rms_px: 1.5,
        inlier_px: 2.0,
        max_seeds: 4,
        ..DetectorConfig::default()
    }
}

/// The calibrator settings for this rig: those of `config/sphere_calibrator_spherecalib.yaml`,
/// but ready only after 6 scenes.
pub fn config() -> Config {
    Config {
        radius_m: 0.3,
        detector: detector_config(),
        max_lever_arm_m: 5.0,
        lidar: lidar_config(),
        extrinsic: ExtrinsicConfig::default(),
        min_scenes_ready: 6,
        min_quadrants_ready: 1,
        min_depth_span_m: 0.0,
        ..Config::default()
    }
}
