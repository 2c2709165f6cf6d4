//! Bad input beyond crates/calib-bag/tests/roundtrip.rs: data that does not match its schema,
//! every golden message cut short or given absurd lengths, and bags written by rosbags then
//! truncated or damaged. Each is an error, never a panic or a huge allocation.
// Test helpers outside #[test] fns: a failed unwrap is a test failure, which is the intent.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::Path;

use arbicalib_tests::{golden_dir, run_peer};
use calib_bag::cdr::{self, CdrError};
use calib_bag::{AnyMessage, BagReader, BagWriter, Compression, Qos, ReadOptions, WriteOptions};
use calib_msgs::RosMessage;
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{Image, Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;

fn cloud(points: u32) -> PointCloud2 {
    let fields = ["x", "y", "z", "intensity"]
        .iter()
        .enumerate()
        .map(|(k, n)| PointField { name: n.to_string(), offset: 4 * k as u32, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    PointCloud2 {
        header: Header { stamp: Time { sec: 3, nanosec: 4 }, frame_id: "lidar".into() },
        height: 1,
        width: points,
        fields,
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * points,
        data: (0..16 * points).map(|i| (i * 7) as u8).collect(),
        is_dense: true,
    }
}

/// A bag whose /imu channel (typed sensor_msgs/msg/Imu) carries PointCloud2 bytes.
fn mismatched_bag(dir: &Path, points: u32) -> std::path::PathBuf {
    let path = dir.join(format!("mismatch{points}.mcap"));
    let mut w = BagWriter::create(&path, WriteOptions::default()).unwrap();
    w.add_topic("/imu", "sensor_msgs/msg/Imu", Qos::SENSOR).unwrap();
    let bytes = cdr::encode(&cloud(points)).unwrap();
    w.write_raw("/imu", 10, 10, &bytes).unwrap();
    w.finish().unwrap();
    path
}

fn decode_first(path: &Path) -> Result<Option<String>, calib_bag::BagError> {
    let mut r = BagReader::open(path, ReadOptions::default()).unwrap();
    let m = r.next().unwrap().unwrap();
    AnyMessage::decode(&m).map(|o| o.map(|a| a.type_name().to_string()))
}

#[test]
fn small_pointcloud_on_an_imu_channel_is_a_decode_error() {
    // A 4-point cloud is shorter than an Imu: the decoder runs out of bytes.
    let dir = tempfile::tempdir().unwrap();
    let r = decode_first(&mismatched_bag(dir.path(), 4));
    assert!(matches!(r, Err(calib_bag::BagError::Decode { .. })), "{r:?}");
}

/// Was a bug (fixed): `RawMessage::decode` (crates/calib-bag/src/reader.rs, `impl RawMessage`,
/// `crate::cdr::decode(self.data)`) accepts any number of bytes left over after the message, so
/// a payload longer than the schema's type (here a 100-point PointCloud2, 1.7 kB, on a channel
/// typed Imu, 300 bytes) "decodes" into an Imu of garbage. Fix: use `cdr::decode_exact` there
/// (at most 3 bytes of padding; rosbags, rmw and every real bag in bag_real.rs satisfy it).
#[test]
fn large_pointcloud_on_an_imu_channel_is_a_decode_error() {
    let dir = tempfile::tempdir().unwrap();
    let r = decode_first(&mismatched_bag(dir.path(), 100));
    assert!(matches!(r, Err(calib_bag::BagError::Decode { .. })), "decoded as {r:?}");
}

#[test]
fn decode_exact_rejects_a_mismatched_schema() {
    // What the fix above relies on: exact decoding sees the 1.4 kB left over.
    let bytes = cdr::encode(&cloud(100)).unwrap();
    assert!(matches!(cdr::decode_exact::<Imu>(&bytes), Err(CdrError::TrailingBytes(_))));
    // And the other way round: Imu bytes are no PointCloud2 (its fields count falls on the
    // bytes of orientation.y, 0x9999999a elements).
    let q = calib_msgs::geometry_msgs::Quaternion { x: 0.1, y: 0.2, z: 0.3, w: 0.9 };
    let imu = cdr::encode(&Imu { orientation: q, ..Default::default() }).unwrap();
    assert!(cdr::decode::<PointCloud2<&[u8]>>(&imu).is_err());
    assert!(cdr::decode::<Image<&[u8]>>(&imu).is_err());
}

macro_rules! golden_damage {
    ($($ty:ty),* $(,)?) => {
        /// For every golden .bin (every type, both samples, both byte orders): every strict
        /// prefix is an error; every 4-aligned u32 replaced by absurd lengths decodes to an error
        /// or a value without panicking. Returns (prefixes, mutations) tried.
        fn damage_all_golden() -> (usize, usize) {
            let mut prefixes = 0;
            let mut mutations = 0;
            let dir = golden_dir().join("cdr");
            $(
                let stem = <$ty as RosMessage>::ROS_NAME.replace('/', "__");
                for name in [format!("{stem}.0.bin"), format!("{stem}.1.bin"), format!("{stem}.0.be.bin"), format!("{stem}.1.be.bin")] {
                    let Ok(full) = std::fs::read(dir.join(&name)) else { continue };
                    for n in 0..full.len() {
                        assert!(cdr::decode::<$ty>(&full[..n]).is_err(), "{name}: prefix of {n} / {} bytes decoded", full.len());
                        prefixes += 1;
                    }
                    let big_endian = name.ends_with(".be.bin");
                    for off in (4..full.len().saturating_sub(3)).step_by(4) {
                        let remaining = (full.len() - off) as u32;
                        for v in [u32::MAX, 0x7fff_ffff, 0x1000_0000, remaining, remaining + 1] {
                            let mut b = full.clone();
                            let bytes = if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
                            b[off..off + 4].copy_from_slice(&bytes);
                            let _ = cdr::decode::<$ty>(&b);
                            mutations += 1;
                        }
                    }
                }
            )*
            (prefixes, mutations)
        }
    };
}
arbicalib_tests::all_msg_types!(golden_damage);

#[test]
fn golden_messages_cut_short_or_with_absurd_lengths_are_errors() {
    let (prefixes, mutations) = damage_all_golden();
    // Sanity: the loops ran over the whole golden set (~50 kB of CDR).
    assert!(prefixes > 15_000 && mutations > 15_000, "{prefixes} prefixes, {mutations} mutations");
}

#[test]
fn sequence_lengths_past_the_buffer_are_length_errors() {
    // PointCloud2: the data length field of a real cloud set to one more than what remains.
    let pc = cloud(10);
    let b = cdr::encode(&pc).unwrap();
    let data_len_at = b.len() - 1 - pc.data.len() - 4; // ... u32 len, data, is_dense
    assert_eq!(&b[data_len_at..data_len_at + 4], &(pc.data.len() as u32).to_le_bytes());
    for v in [pc.data.len() as u32 + 2, u32::MAX] {
        let mut bad = b.clone();
        bad[data_len_at..data_len_at + 4].copy_from_slice(&v.to_le_bytes());
        let r = cdr::decode::<PointCloud2<&[u8]>>(&bad);
        assert!(matches!(r, Err(CdrError::LengthPastEnd { .. } | CdrError::Truncated { .. })), "{v}: {r:?}");
    }
    // A sequence of structs (TFMessage transforms) claiming 2^31 elements in a 100-byte buffer:
    // rejected before anything is allocated.
    let mut tf = vec![0u8, 1, 0, 0];
    tf.extend_from_slice(&0x8000_0000u32.to_le_bytes());
    tf.extend_from_slice(&[0u8; 100]);
    let r = cdr::decode::<calib_msgs::tf2_msgs::TFMessage>(&tf);
    assert!(matches!(r, Err(CdrError::LengthPastEnd { count: 0x8000_0000, .. })), "{r:?}");
}

/// Bags written by rosbags (uncompressed and zstd chunks), bare .mcap.
fn rosbags_files(dir: &Path) -> Vec<std::path::PathBuf> {
    run_peer("peer_write.py", &[dir.as_os_str()]).unwrap_or_else(|e| panic!("{e}"));
    ["plain", "storage_zstd"].iter().map(|l| dir.join(l).join(format!("{l}.mcap"))).collect()
}

/// Reads everything; returns (messages that decoded, messages that did not, reader errors).
fn read_everything(path: &Path) -> (Vec<Vec<u8>>, usize, usize) {
    let mut ok = Vec::new();
    let (mut bad, mut errors) = (0, 0);
    let Ok(mut r) = BagReader::open(path, ReadOptions::default()) else { return (ok, bad, 1) };
    while let Some(m) = r.next() {
        match m {
            Ok(m) => match AnyMessage::decode(&m) {
                Ok(_) => ok.push(m.data.to_vec()),
                Err(_) => bad += 1,
            },
            Err(e) => {
                assert!(!e.to_string().is_empty());
                errors += 1;
            }
        }
    }
    (ok, bad, errors)
}

#[test]
fn rosbags_bags_truncated_or_damaged() {
    let dir = tempfile::tempdir().unwrap();
    let damaged = dir.path().join("damaged.mcap");
    for file in rosbags_files(dir.path()) {
        let full = std::fs::read(&file).unwrap();
        let (all, bad, errors) = read_everything(&file);
        assert_eq!((all.len(), bad, errors), (66, 0, 0), "{}: the undamaged bag", file.display());
        // rosbags writes the summary after DataEnd; any cut before the summary starts loses data.
        for n in (0..full.len()).step_by(61) {
            std::fs::write(&damaged, &full[..n]).unwrap();
            let (got, _, errors) = read_everything(&damaged);
            for (k, m) in got.iter().enumerate() {
                assert_eq!(m, &all[k], "{}: cut at {n}: message {k} is not the original", file.display());
            }
            if got.len() < all.len() {
                assert!(errors > 0, "{}: cut at {n} lost messages without an error", file.display());
            }
        }
        // Flipped bytes (rosbags writes no chunk CRC, so a flip inside a message can go unseen;
        // what must hold is: no panic, and a reader error or decode error where it is seen).
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut seen = 0;
        for _ in 0..300 {
            let mut b = full.clone();
            for _ in 0..3 {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let pos = (state >> 33) as usize % b.len();
                b[pos] ^= ((state >> 8) as u8) | 1;
            }
            std::fs::write(&damaged, &b).unwrap();
            let (_, bad, errors) = read_everything(&damaged);
            seen += usize::from(bad + errors > 0);
        }
        // Most of the file is message bodies and summary, but record framing and lengths are
        // checked: some of the 300 damaged copies must be reported.
        assert!(seen > 10, "{}: only {seen} of 300 damaged copies reported", file.display());
    }
}

/// Was a bug (fixed): a zstd chunk whose header claims an uncompressed size just under
/// `MAX_CHUNK_BYTES` (2 GiB) makes the reader allocate and zero that much before zstd fails
/// (crates/calib-bag/src/reader.rs, `load_chunk`, `grow(&mut f.buf, want)` before
/// `decompress_to_buffer`). A 100-byte corrupt file costs 2 GiB of RAM. Fix: bound `want` by
/// the zstd frame's declared content size (`zstd::zstd_safe::get_frame_content_size`) and by
/// `records_len * 1000` (lz4 already has such a bound), and check before `grow`.
/// The reader now checks the frame's declared size before allocating.
#[test]
fn corrupt_zstd_chunk_size_does_not_allocate_gigabytes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("z.mcap");
    let mut w =
        BagWriter::create(&path, WriteOptions { compression: Compression::Zstd, ..Default::default() }).unwrap();
    w.write("/imu", 1, &Imu::default()).unwrap();
    w.finish().unwrap();
    let mut b = std::fs::read(&path).unwrap();
    // First chunk record: opcode 0x06 after the 8-byte magic and the header record.
    let chunk = (8..b.len()).find(|&i| b[i] == 0x06 && b[i + 9..i + 17] == 1u64.to_le_bytes()).unwrap();
    let size_at = chunk + 9 + 16;
    b[size_at..size_at + 8].copy_from_slice(&((1u64 << 31) - 1).to_le_bytes());
    std::fs::write(&path, &b).unwrap();
    let (_, _, errors) = read_everything(&path);
    assert!(errors > 0);
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let hwm_kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0);
    assert!(hwm_kb < 512 * 1024, "peak RSS {hwm_kb} kB after reading a 1 kB corrupt bag");
}
