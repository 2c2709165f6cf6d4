//! Write with BagWriter, read with BagReader; damaged files never panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use calib_bag::{AnyMessage, BagError, BagReader, BagWriter, Compression, Qos, ReadOptions, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::Vector3;
use calib_msgs::sensor_msgs::{Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use proptest::prelude::*;

fn imu(i: u32) -> Imu {
    Imu {
        header: Header { stamp: Time { sec: i as i32, nanosec: i * 7 }, frame_id: "imu_link".into() },
        linear_acceleration: Vector3 { x: i as f64 * 0.5, y: -1.0, z: 9.81 },
        ..Default::default()
    }
}

fn cloud(i: u32) -> PointCloud2 {
    PointCloud2 {
        header: Header { stamp: Time { sec: i as i32, nanosec: 0 }, frame_id: "lidar".into() },
        height: 1,
        width: 100,
        fields: vec![PointField { name: "x".into(), offset: 0, datatype: PointField::FLOAT32, count: 1 }],
        point_step: 4,
        row_step: 400,
        data: (0..400).map(|k| (k as u32 + i) as u8).collect(),
        is_dense: true,
        ..Default::default()
    }
}

fn write_bag(path: &std::path::Path, compression: Compression, chunk_size: u64, n: u32) {
    let mut w = BagWriter::create(path, WriteOptions { compression, chunk_size, ..Default::default() }).unwrap();
    w.add_topic("/imu", "sensor_msgs/msg/Imu", Qos::SENSOR).unwrap();
    for i in 0..n {
        w.write("/imu", 1_000 + i as u64 * 10, &imu(i)).unwrap();
        if i % 10 == 0 {
            w.write("/points", 1_005 + i as u64 * 10, &cloud(i)).unwrap();
        }
    }
    w.set_custom_data("ground_truth", "{}");
    w.finish().unwrap();
}

fn read_all(path: &std::path::Path, opts: ReadOptions) -> Result<Vec<(String, u64, Vec<u8>)>, BagError> {
    let mut r = BagReader::open(path, opts)?;
    let mut out = Vec::new();
    r.for_each(|m| {
        out.push((m.channel.topic.clone(), m.log_time, m.data.to_vec()));
        Ok(())
    })?;
    Ok(out)
}

#[test]
fn round_trip_all_compressions_file_and_folder() {
    let dir = tempfile::tempdir().unwrap();
    for (k, comp) in [Compression::None, Compression::Zstd, Compression::Lz4].into_iter().enumerate() {
        for folder in [false, true] {
            let path =
                if folder { dir.path().join(format!("bag{k}")) } else { dir.path().join(format!("bag{k}.mcap")) };
            write_bag(&path, comp, 4096, 200);
            assert_eq!(path.is_dir(), folder);
            let mut r = BagReader::open(&path, ReadOptions::default()).unwrap();
            let mut n_imu = 0;
            let mut n_pc = 0;
            let mut last = 0;
            while let Some(m) = r.next() {
                let m = m.unwrap();
                assert!(m.log_time >= last, "log-time order");
                last = m.log_time;
                match AnyMessage::decode(&m).unwrap().unwrap() {
                    AnyMessage::Imu(x) => {
                        assert_eq!(x, imu(n_imu));
                        n_imu += 1;
                    }
                    AnyMessage::PointCloud2(p) => {
                        let owned = cloud(n_pc * 10);
                        assert_eq!(p.data, &owned.data[..]);
                        assert_eq!(p.fields, owned.fields);
                        n_pc += 1;
                    }
                    other => panic!("unexpected {}", other.type_name()),
                }
            }
            assert_eq!((n_imu, n_pc), (200, 20));
            assert_eq!(r.profiles(), vec!["ros2"]);
            if folder {
                let md = r.folder_metadata().unwrap();
                assert_eq!(md.rosbag2_bagfile_information.message_count, 220);
            }
            let imu_ch = r.channels().iter().find(|c| c.topic == "/imu").unwrap();
            assert_eq!(Qos::from_rosbag2_yaml(&imu_ch.metadata["offered_qos_profiles"]), Some(Qos::SENSOR));
            assert!(r.mcap_metadata().iter().any(|(n, m)| n == "rosbag2" && m.contains_key("serialized_metadata")));
        }
    }
}

#[test]
fn topic_filter_and_time_window() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("b.mcap");
    write_bag(&path, Compression::Zstd, 2048, 100);
    let only_pc = read_all(&path, ReadOptions { topics: Some(vec!["/points".into()]), ..Default::default() }).unwrap();
    assert_eq!(only_pc.len(), 10);
    assert!(only_pc.iter().all(|(t, _, _)| t == "/points"));
    let window =
        read_all(&path, ReadOptions { start_ns: Some(1_100), end_ns: Some(1_200), ..Default::default() }).unwrap();
    assert!(window.iter().all(|(_, t, _)| (1_100..1_200).contains(t)));
    assert_eq!(window.iter().filter(|(t, _, _)| t == "/imu").count(), 10);
}

#[test]
fn multi_file_folder_is_merged_by_log_time() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    let mut wa = BagWriter::create(&a, WriteOptions::default()).unwrap();
    let mut wb = BagWriter::create(&b, WriteOptions::default()).unwrap();
    for i in 0..50u32 {
        wa.write("/imu", i as u64 * 2, &imu(i)).unwrap();
        wb.write("/imu2", i as u64 * 2 + 1, &imu(i)).unwrap();
    }
    wa.finish().unwrap();
    wb.finish().unwrap();
    let folder = dir.path().join("bag");
    std::fs::create_dir(&folder).unwrap();
    std::fs::rename(&a, folder.join("a.mcap")).unwrap();
    std::fs::rename(&b, folder.join("b.mcap")).unwrap();
    let all = read_all(&folder, ReadOptions::default()).unwrap();
    assert_eq!(all.len(), 100);
    for (k, (_, t, _)) in all.iter().enumerate() {
        assert_eq!(*t, k as u64);
    }
}

#[test]
fn unfinished_writer_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.mcap");
    {
        let mut w = BagWriter::create(&path, WriteOptions::default()).unwrap();
        w.write("/imu", 1, &imu(1)).unwrap();
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn truncation_at_every_offset_yields_prefix_then_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    write_bag(&path, Compression::None, 1024, 40);
    let full = std::fs::read(&path).unwrap();
    let all = read_all(&path, ReadOptions::default()).unwrap();
    let cut = dir.path().join("cut.mcap");
    for n in (0..full.len()).step_by(37) {
        std::fs::write(&cut, &full[..n]).unwrap();
        let mut got = 0usize;
        let mut err = false;
        match BagReader::open(&cut, ReadOptions::default()) {
            Err(_) => err = true,
            Ok(mut r) => {
                while let Some(m) = r.next() {
                    match m {
                        Ok(m) => {
                            assert_eq!(m.data, &all[got].2[..], "prefix message {got} differs at cut {n}");
                            got += 1;
                        }
                        Err(e) => {
                            assert!(!e.to_string().is_empty());
                            err = true;
                        }
                    }
                }
            }
        }
        // A cut that loses messages must be reported; one inside the summary section loses
        // nothing the reader needs.
        assert!(got <= all.len());
        assert!(
            err || got == all.len(),
            "cut at {n} of {} lost messages silently ({got} of {})",
            full.len(),
            all.len()
        );
    }
}

fn read_mutated(bytes: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.mcap");
    std::fs::write(&p, bytes).unwrap();
    if let Ok(mut r) = BagReader::open(&p, ReadOptions::default()) {
        while let Some(m) = r.next() {
            if let Ok(m) = m {
                let _ = AnyMessage::decode(&m);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn mutated_bags_never_panic(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8), comp in 0u8..3) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.mcap");
        let c = [Compression::None, Compression::Zstd, Compression::Lz4][comp as usize];
        write_bag(&path, c, 2048, 30);
        let mut bytes = std::fs::read(&path).unwrap();
        for (pos, val) in flips {
            let n = bytes.len();
            bytes[pos % n] ^= val | 1;
        }
        read_mutated(&bytes);
    }

    #[test]
    fn mutated_cdr_never_panics(flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6)) {
        let mut b = calib_bag::cdr::encode(&cloud(3)).unwrap();
        for (pos, val) in flips {
            let n = b.len();
            b[pos % n] ^= val | 1;
        }
        let _ = calib_bag::cdr::decode::<PointCloud2>(&b);
        let _ = calib_bag::cdr::decode::<Imu>(&b);
        let _ = calib_bag::cdr::decode::<calib_msgs::arbicalib_msgs::CameraCalibration>(&b);
    }
}

#[test]
fn copy_messages_keeps_bytes_times_types_and_qos_of_the_selection() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src.mcap");
    let dst = dir.path().join("dst.mcap");
    write_bag(&src, Compression::Zstd, 4096, 30);
    // The second message of every topic: /imu at 1010 ns, /points (every tenth imu) at 1105 ns.
    let n = calib_bag::copy_messages(&src, &dst, |_, i| i == 1).unwrap();
    assert_eq!(n, 2);
    let all = read_all(&src, ReadOptions::default()).unwrap();
    let got = read_all(&dst, ReadOptions::default()).unwrap();
    let imu1 = all.iter().filter(|m| m.0 == "/imu").nth(1).unwrap();
    let pts1 = all.iter().filter(|m| m.0 == "/points").nth(1).unwrap();
    assert_eq!(got, vec![imu1.clone(), pts1.clone()]);
    let channels = |p: &std::path::Path| {
        let mut r = BagReader::open(p, ReadOptions::default()).unwrap();
        let mut c = std::collections::BTreeMap::new();
        r.for_each(|m| {
            let q = m.channel.metadata.get("offered_qos_profiles").and_then(|q| Qos::from_rosbag2_yaml(q));
            c.insert(m.channel.topic.clone(), (m.channel.type_name.clone(), q, m.channel.schema.clone()));
            Ok(())
        })
        .unwrap();
        c
    };
    assert_eq!(channels(&src), channels(&dst));
    // Nothing selected: an empty but valid bag.
    assert_eq!(calib_bag::copy_messages(&src, &dst, |_, _| false).unwrap(), 0);
    assert!(read_all(&dst, ReadOptions::default()).unwrap().is_empty());
    // A missing source is an error naming it, and no destination is left behind.
    let missing = dir.path().join("missing.mcap");
    let other = dir.path().join("other.mcap");
    let e = calib_bag::copy_messages(&missing, &other, |_, _| true).unwrap_err();
    assert!(e.to_string().contains("missing.mcap"), "{e}");
    assert!(!other.exists());
}
