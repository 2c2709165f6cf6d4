//! Shared helpers: run the real binary in bag mode, read its result back.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)] // test helpers
use std::path::Path;
use std::process::{Command, Output};

use nalgebra::{Matrix3, Vector3};

pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_imu_calibrator"));
    c.env("SOURCE_DATE_EPOCH", "1700000000");
    c
}

/// Run on `bag` with extra `-p k:=v` parameters; output into `out`.
pub fn run_bag(bag: &Path, out: &Path, params: &[&str]) -> Output {
    let mut c = bin();
    c.args(["--no-progress", "--bag"]).arg(bag).arg("--output-dir").arg(out);
    if !params.is_empty() {
        c.arg("--ros-args");
        for p in params {
            c.args(["-p", p]);
        }
    }
    c.output().unwrap()
}

pub fn result_json(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap()
}

/// Estimator-convention parameters (raw = K unit + b) and their stds, from result.json.
#[derive(Debug, Clone)]
pub struct Params {
    pub ka: Matrix3<f64>,
    pub ba: Vector3<f64>,
    pub km: Matrix3<f64>,
    pub bm: Vector3<f64>,
    pub inclination_rad: f64,
    pub ka_std: Matrix3<f64>,
    pub ba_std: Vector3<f64>,
    pub km_std: Matrix3<f64>,
    pub bm_std: Vector3<f64>,
    pub inclination_std: f64,
    pub gravity: f64,
}

pub fn params(j: &serde_json::Value) -> Params {
    let names: Vec<String> =
        j["parameter_names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
    let vals: Vec<f64> = j["parameter_values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let stds: Vec<f64> = j["parameter_std"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let get = |n: &str| {
        let i = names.iter().position(|x| x == n).unwrap_or_else(|| panic!("{n} missing in {names:?}"));
        (vals[i], stds[i])
    };
    let ax = ["x", "y", "z"];
    let mut p = Params {
        ka: Matrix3::zeros(),
        ba: Vector3::zeros(),
        km: Matrix3::zeros(),
        bm: Vector3::zeros(),
        inclination_rad: get("inclination_rad").0,
        ka_std: Matrix3::zeros(),
        ba_std: Vector3::zeros(),
        km_std: Matrix3::zeros(),
        bm_std: Vector3::zeros(),
        inclination_std: get("inclination_rad").1,
        gravity: j["gravity_norm"].as_f64().unwrap(),
    };
    for r in 0..3 {
        for c in 0..3 {
            if c >= r {
                (p.ka[(r, c)], p.ka_std[(r, c)]) = get(&format!("K_a_{r}{c}_m_s2"));
            }
            (p.km[(r, c)], p.km_std[(r, c)]) = get(&format!("K_m_{r}{c}_t"));
        }
        (p.ba[r], p.ba_std[r]) = get(&format!("b_a_{}_m_s2", ax[r]));
        (p.bm[r], p.bm_std[r]) = get(&format!("b_m_{}_t", ax[r]));
    }
    p
}

/// The message-convention correction (calibrated = gain (raw - bias), mag rotated into the
/// accelerometer frame) from result.json.
pub struct MsgCorrection {
    pub accel_gain: Matrix3<f64>,
    pub accel_bias: Vector3<f64>,
    pub mag_gain: Matrix3<f64>,
    pub mag_bias: Vector3<f64>,
    pub accel_from_mag: nalgebra::UnitQuaternion<f64>,
}

pub fn msg_correction(j: &serde_json::Value) -> MsgCorrection {
    let arr = |k: &str| j[k].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect::<Vec<f64>>();
    let q = &j["accel_from_mag"];
    MsgCorrection {
        accel_gain: Matrix3::from_row_slice(&arr("accel_gain")),
        accel_bias: Vector3::from_row_slice(&arr("accel_bias")),
        mag_gain: Matrix3::from_row_slice(&arr("mag_gain")),
        mag_bias: Vector3::from_row_slice(&arr("mag_bias")),
        accel_from_mag: nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q["w"].as_f64().unwrap(),
            q["x"].as_f64().unwrap(),
            q["y"].as_f64().unwrap(),
            q["z"].as_f64().unwrap(),
        )),
    }
}

impl MsgCorrection {
    pub fn accel(&self, raw: &Vector3<f64>) -> Vector3<f64> {
        self.accel_gain * (raw - self.accel_bias)
    }
    pub fn mag(&self, raw: &Vector3<f64>) -> Vector3<f64> {
        self.accel_from_mag * (self.mag_gain * (raw - self.mag_bias))
    }
}

/// Topic -> message count of a bag.
pub fn topic_counts(path: &Path) -> std::collections::BTreeMap<String, u64> {
    let mut r = calib_bag::BagReader::open(path, calib_bag::ReadOptions::default()).unwrap();
    let mut t = std::collections::BTreeMap::new();
    while let Some(m) = r.next() {
        *t.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    t
}
