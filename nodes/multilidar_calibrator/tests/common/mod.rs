//! Helpers of the node tests: run the binary, read ground truth and outputs, write bad bags.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use calib_bag::{BagReader, BagWriter, Qos, ReadOptions, WriteOptions};
use calib_msgs::nav_msgs::Odometry;
use calib_msgs::sensor_msgs::PointCloud2;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_multilidar_calibrator"));
    c.env("SOURCE_DATE_EPOCH", "1700000000");
    c
}

/// Runs the node on `bag`; `ros_args` go after `--ros-args`. Returns (success, stderr).
pub fn run_bag(bag: &Path, out: &Path, ros_args: &[&str]) -> (bool, String) {
    let mut c = bin();
    c.args(["--no-progress", "--bag"]).arg(bag).arg("--output-dir").arg(out);
    // One solve when ready and one at the end of the bag, no re-solves in between.
    c.args(["--ros-args", "-p", "resolve_growth:=1000.0"]);
    c.args(ros_args);
    let o = c.output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stderr).to_string())
}

/// The ground truth JSON a `calib synth multilidar-*` bag carries.
pub fn ground_truth(bag: &Path) -> serde_json::Value {
    let mut r = BagReader::open(bag, ReadOptions::default()).unwrap();
    // Metadata records are met while reading: read to the end first.
    while let Some(m) = r.next() {
        m.unwrap();
    }
    let y = r
        .mcap_metadata()
        .iter()
        .find(|(n, _)| n == "rosbag2")
        .and_then(|(_, m)| m.get("serialized_metadata").cloned())
        .unwrap();
    let md = calib_bag::BagMetadata::parse(&y).unwrap();
    let cd = md.rosbag2_bagfile_information.custom_data.unwrap();
    serde_json::from_str(&cd["ground_truth"]).unwrap()
}

pub fn iso(v: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_euler_angles(v[3].to_radians(), v[4].to_radians(), v[5].to_radians()),
    )
}

/// `sensors[i][key]` (x y z m, roll pitch yaw deg) as transforms.
pub fn sensors_from(v: &serde_json::Value, key: &str) -> Vec<Isometry3<f64>> {
    v["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| iso(&s[key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>()))
        .collect()
}

/// `-p initial_xyz_rpy:=[...]` with the bag's perturbed initial guesses.
pub fn initial_guess_arg(gt: &serde_json::Value) -> String {
    let mut v = Vec::new();
    for s in gt["sensors"].as_array().unwrap() {
        for x in s["initial_xyz_rpy_deg"].as_array().unwrap() {
            v.push(format!("{:.12}", x.as_f64().unwrap()));
        }
    }
    format!("initial_xyz_rpy:=[{}]", v.join(", "))
}

/// Rotation (deg) and translation (cm) between two transforms.
pub fn err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (a.rotation.angle_to(&b.rotation).to_degrees(), 100.0 * (a.translation.vector - b.translation.vector).norm())
}

/// `a^-1 b`.
pub fn rel(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Isometry3<f64> {
    a.inverse() * b
}

/// Topics recorded in output.mcap with their counts, and the `parent->child` pairs of the
/// last /tf_static message.
pub fn recorded_topics(path: &Path) -> (BTreeMap<String, u32>, Vec<String>) {
    let mut r = BagReader::open(path, ReadOptions::default()).unwrap();
    let mut topics = BTreeMap::new();
    let mut tf = Vec::new();
    while let Some(m) = r.next() {
        let m = m.unwrap();
        if m.channel.topic == "/tf_static" {
            let t: calib_msgs::tf2_msgs::TFMessage = m.decode().unwrap();
            tf = t.transforms.iter().map(|x| format!("{}->{}", x.header.frame_id, x.child_frame_id)).collect();
        }
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
    }
    (topics, tf)
}

/// The two-LiDAR U-turn with bad messages mixed in: NaN points in 5 clouds, an empty cloud,
/// a cloud without `z`, an odometry message older than the previous one, and one with an
/// all-zero quaternion.
pub fn write_bad_bag(path: &Path) {
    let dir = path.parent().unwrap();
    let clean = dir.join("clean.mcap");
    calib_synth::multilidar_bag::write("multilidar-curve-2", &clean, 23, None).unwrap().unwrap();
    let gt = ground_truth(&clean);
    let mut r = BagReader::open(&clean, ReadOptions::default()).unwrap();
    let mut w = BagWriter::create(path, WriteOptions::default()).unwrap();
    let mut n_front = 0;
    let mut n_odom = 0;
    let mut prev_odom: Option<Odometry> = None;
    while let Some(m) = r.next() {
        let m = m.unwrap();
        let (topic, t) = (m.channel.topic.clone(), m.log_time);
        w.add_topic(&topic, &m.channel.type_name, Qos::SENSOR).unwrap();
        if topic == "/lidar_front/points" {
            let mut pc: PointCloud2 = m.decode().unwrap();
            n_front += 1;
            if n_front <= 5 {
                pc.data[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
                pc.is_dense = false;
            }
            w.write(&topic, t, &pc).unwrap();
            if n_front == 6 {
                let mut empty = pc.clone();
                empty.width = 0;
                empty.row_step = 0;
                empty.data.clear();
                empty.header.stamp = calib_msgs::builtin_interfaces::Time::from_nanos(t as i64 + 1000);
                w.write(&topic, t + 1000, &empty).unwrap();
            }
            if n_front == 7 {
                let mut noz = pc.clone();
                noz.fields.truncate(2);
                noz.header.stamp = calib_msgs::builtin_interfaces::Time::from_nanos(t as i64 + 1000);
                w.write(&topic, t + 1000, &noz).unwrap();
            }
            continue;
        }
        if topic == "/odom" {
            let od: Odometry = m.decode().unwrap();
            n_odom += 1;
            w.write(&topic, t, &od).unwrap();
            if n_odom == 50
                && let Some(p) = prev_odom.take()
            {
                w.write(&topic, t + 10, &p).unwrap();
            }
            if n_odom == 80 {
                let mut b = od.clone();
                b.pose.pose.orientation = calib_msgs::geometry_msgs::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 };
                b.header.stamp = calib_msgs::builtin_interfaces::Time::from_nanos(od.header.stamp.as_nanos() + 1000);
                w.write(&topic, t + 20, &b).unwrap();
            }
            prev_odom = Some(od);
            continue;
        }
        w.write_raw(&topic, t, t, m.data).unwrap();
    }
    w.set_custom_data("ground_truth", &gt.to_string());
    w.finish().unwrap();
}
