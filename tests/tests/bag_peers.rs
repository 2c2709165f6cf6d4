//! Round trips with the Python peers (scripts/golden/peer_read.py, peer_write.py, run with
//! `python -W error`): bags written by calib-bag are read by rosbags (AnyReader and
//! rosbag2.Reader) and by mcap_ros2 with every field compared; bags written by rosbags (folder
//! and bare file, compressed and not) are read by calib-bag with every field compared.
//!
//! Needs the venv with rosbags / mcap-ros2-support (`.ci/setup-venv.sh`, or `ARBICALIB_PYTHON`):
//! without it these tests fail, they do not skip.
// Test helpers outside #[test] fns: a failed unwrap is a test failure, which is the intent.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;

use arbicalib_tests::{golden_samples, json_diff, run_peer};
use calib_bag::{BagError, BagReader, BagWriter, Compression, Qos, RawMessage, ReadOptions, WriteOptions};
use calib_msgs::RosMessage;
use serde_json::{Value, json};

macro_rules! type_table {
    ($($ty:ty),* $(,)?) => {
        /// Write every golden sample of `ros_name` on `topic`; returns the JSON values written.
        fn write_samples(w: &mut BagWriter, ros_name: &str, topic: &str, t_ns: &mut u64) -> Vec<Value> {
            let mut out = Vec::new();
            $(
                if ros_name == <$ty as RosMessage>::ROS_NAME {
                    for v in golden_samples(ros_name).unwrap() {
                        let msg: $ty = serde_json::from_value(v).unwrap();
                        w.write(topic, *t_ns, &msg).unwrap();
                        out.push(json!({"topic": topic, "type": ros_name, "log_time": *t_ns,
                                        "value": serde_json::to_value(&msg).unwrap()}));
                        *t_ns += 1_000;
                    }
                    return out;
                }
            )*
            panic!("no type {ros_name}")
        }

        /// Decode a message by its channel's type into an owned calib-msgs value, as JSON.
        fn decode_to_json(m: &RawMessage<'_>) -> Result<Value, BagError> {
            $(
                if m.channel.type_name == <$ty as RosMessage>::ROS_NAME {
                    let v: $ty = m.decode()?;
                    return Ok(serde_json::to_value(&v).unwrap_or(Value::Null));
                }
            )*
            panic!("no type {}", m.channel.type_name)
        }
    };
}
arbicalib_tests::all_msg_types!(type_table);

/// One bag with every sample of every registry type, on one topic per type (two passes, so
/// each topic has several messages and chunks hold interleaved topics).
fn write_all_types(path: &Path, compression: Compression) -> Vec<Value> {
    let opts = WriteOptions { compression, chunk_size: 8 << 10, ..Default::default() };
    let mut w = BagWriter::create(path, opts).unwrap();
    w.add_topic("/imu", "sensor_msgs/msg/Imu", Qos::SENSOR).unwrap();
    w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", Qos::LATCHED).unwrap();
    let mut t = 1_700_000_000_000_000_000u64;
    let mut expected = Vec::new();
    for _pass in 0..2 {
        // Service request / response types are left out: rosbags' AnyReader files every schema
        // under pkg/msg/Type and then cannot find `sensor_msgs/srv/SetCameraInfo_Request`
        // (rosbag2 itself records services as `_Event` types, never bare requests).
        for info in calib_msgs::registry::TYPES.iter().filter(|t| !t.name.contains("/srv/")) {
            let topic = match info.name {
                "sensor_msgs/msg/Imu" => "/imu".to_string(),
                "tf2_msgs/msg/TFMessage" => "/tf_static".to_string(),
                n => format!("/t/{}", n.replace('/', "_")),
            };
            expected.extend(write_samples(&mut w, info.name, &topic, &mut t));
        }
    }
    w.set_custom_data("written_by", "bag_peers.rs");
    w.finish().unwrap();
    expected
}

fn compare_lists(reader: &str, expected: &[Value], got: &[Value]) {
    assert_eq!(got.len(), expected.len(), "{reader}: message count");
    for (i, (e, g)) in expected.iter().zip(got).enumerate() {
        if let Some(d) = json_diff(&format!("{reader} message {i} ({})", e["type"]), e, g) {
            panic!("{d}");
        }
    }
}

#[test]
fn calib_bag_bags_read_by_rosbags_and_mcap_ros2() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [("plain.mcap", Compression::None), ("zstd_folder", Compression::Zstd), ("lz4.mcap", Compression::Lz4)];
    for (name, compression) in cases {
        let bag = dir.path().join(name);
        let expected = write_all_types(&bag, compression);
        assert_eq!(expected.len(), 2 * 2 * (calib_msgs::registry::TYPES.len() - 2));
        let out = dir.path().join(format!("{name}.json"));
        let r = run_peer("peer_read.py", &[bag.as_os_str(), out.as_os_str()]).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.stderr.trim().is_empty(), "{name}: peer printed to stderr:\n{}", r.stderr);
        let dump: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        for reader in ["anyreader", "rosbag2", "mcap_ros2"] {
            // The readers hand out messages in log-time order, which is write order here.
            let got = dump[reader].as_array().unwrap_or_else(|| panic!("{reader} missing"));
            compare_lists(&format!("{name} / {reader}"), &expected, got);
        }
        let qos = &dump["qos"];
        assert_eq!(qos["/imu"], json!([["BEST_EFFORT", "VOLATILE", "KEEP_LAST", 5]]), "{name}: /imu QoS");
        assert_eq!(
            qos["/tf_static"],
            json!([["RELIABLE", "TRANSIENT_LOCAL", "KEEP_LAST", 1]]),
            "{name}: /tf_static QoS"
        );
    }
}

fn read_with_calib_bag(path: &Path) -> Result<Vec<Value>, BagError> {
    let mut r = BagReader::open(path, ReadOptions::default())?;
    let mut out = Vec::new();
    while let Some(m) = r.next() {
        let m = m?;
        out.push(json!({"topic": m.channel.topic, "type": m.channel.type_name, "log_time": m.log_time,
                        "value": decode_to_json(&m)?}));
    }
    Ok(out)
}

/// Bags written by rosbags, in `dir`; returns the values it wrote.
fn rosbags_bags(dir: &Path) -> Vec<Value> {
    run_peer("peer_write.py", &[dir.as_os_str()]).unwrap_or_else(|e| panic!("{e}"));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("values.json")).unwrap()).unwrap();
    v.as_array().unwrap().clone()
}

#[test]
fn rosbags_bags_read_by_calib_bag() {
    let dir = tempfile::tempdir().unwrap();
    let expected = rosbags_bags(dir.path());
    assert_eq!(expected.len(), 66, "11 types x 2 samples x 3 repeats");
    for label in ["plain", "storage_zstd"] {
        let folder = dir.path().join(label);
        let bare = folder.join(format!("{label}.mcap"));
        for path in [&folder, &bare] {
            let got = read_with_calib_bag(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            compare_lists(&format!("calib-bag reading rosbags' {}", path.display()), &expected, &got);
        }
        let r = BagReader::open(&folder, ReadOptions::default()).unwrap();
        let md = r.folder_metadata().expect("rosbags writes metadata.yaml");
        let info = &md.rosbag2_bagfile_information;
        assert_eq!(info.message_count, 66);
        assert_eq!(
            info.custom_data.as_ref().and_then(|c| c.get("written_by")).map(String::as_str),
            Some("peer_write.py")
        );
        // The QoS rosbags wrote for /imu (best effort, keep last 5) parses from the channel.
        let mut r = BagReader::open(&bare, ReadOptions::default()).unwrap();
        while r.next().is_some() {}
        let imu = r.channels().iter().find(|c| c.topic == "/imu").unwrap();
        assert_eq!(Qos::from_rosbag2_yaml(&imu.metadata["offered_qos_profiles"]), Some(Qos::SENSOR));
        // rosbags puts the type hash in metadata.yaml only (not in the channel metadata).
        let hash = info
            .topics_with_message_count
            .iter()
            .find(|t| t.topic_metadata.name == "/imu")
            .map(|t| t.topic_metadata.type_description_hash.as_str());
        assert_eq!(hash, Some(<calib_msgs::sensor_msgs::Imu as RosMessage>::TYPE_HASH));
    }
}

/// rosbags' other two compression modes for MCAP: CompressionMode.FILE (the whole file
/// zstd-compressed to `.mcap.zstd`) and CompressionMode.MESSAGE (every message's bytes
/// compressed), announced by `compression_mode` in metadata.yaml.
#[test]
fn rosbags_file_and_message_compression_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let expected = rosbags_bags(dir.path());
    for label in ["file_zstd", "message_zstd"] {
        let folder = dir.path().join(label);
        let got = read_with_calib_bag(&folder).unwrap_or_else(|e| panic!("{label}: {e}"));
        compare_lists(label, &expected, &got);
    }
}

#[test]
fn missing_python_is_a_failure_with_instructions() {
    let err = arbicalib_tests::python_from(Some("/nonexistent/python".into())).unwrap_err();
    assert!(err.contains(".ci/setup-venv.sh") && err.contains("/nonexistent/python"), "{err}");
}
