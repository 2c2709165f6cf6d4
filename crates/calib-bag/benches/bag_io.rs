//! Bag read + decode and write throughput, beside Python rosbags reading the same files.
//!
//! `cargo bench -p calib-bag --bench bag_io -- --warm-up-time 1 --measurement-time 3`
//!
//! Large messages (1 MB PointCloud2 and Image, decoded borrowing `&[u8]`: no payload copy) are
//! measured in bytes/s of serialized message data, small ones (Imu) in messages/s; each
//! uncompressed and with zstd chunks. After criterion, when the venv Python exists
//! (`$ARBICALIB_PYTHON` or `<workspace>/.venv/bin/python`), `scripts/golden/bench_rosbags.py`
//! times rosbags reading + deserializing the same files and both figures are printed.
// A benchmark binary: a failed setup step should stop it loudly.
#![allow(clippy::expect_used)]
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use calib_bag::{BagReader, BagWriter, Compression, Qos, ReadOptions, WriteOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::geometry_msgs::Vector3;
use calib_msgs::sensor_msgs::{Image, Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use criterion::{Criterion, Throughput};

const LARGE_MSGS: u32 = 48;
const LARGE_BYTES: u32 = 1 << 20;
const IMU_MSGS: u32 = 50_000;

fn header(i: u32, frame: &str) -> Header {
    Header { stamp: Time { sec: i as i32, nanosec: i }, frame_id: frame.into() }
}

/// Pseudo-random bytes (xorshift): compresses like real sensor noise, i.e. barely.
fn noise(n: u32, seed: u32) -> Vec<u8> {
    let mut s = 0x2545_f491_4f6c_dd1du64 ^ u64::from(seed);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s as u8
        })
        .collect()
}

fn cloud(i: u32) -> PointCloud2 {
    let points = LARGE_BYTES / 16;
    PointCloud2 {
        header: header(i, "lidar"),
        height: 1,
        width: points,
        fields: ["x", "y", "z", "intensity"]
            .iter()
            .enumerate()
            .map(|(k, n)| PointField {
                name: n.to_string(),
                offset: 4 * k as u32,
                datatype: PointField::FLOAT32,
                count: 1,
            })
            .collect(),
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * points,
        data: noise(LARGE_BYTES, i),
        is_dense: true,
    }
}

fn image(i: u32) -> Image {
    Image {
        header: header(i, "camera"),
        height: 512,
        width: 1024,
        encoding: "mono16".into(),
        is_bigendian: 0,
        step: 2048,
        data: noise(LARGE_BYTES, i + 1000),
    }
}

fn imu(i: u32) -> Imu {
    Imu {
        header: header(i, "imu_link"),
        angular_velocity: Vector3 { x: i as f64 * 1e-3, y: 0.01, z: -0.02 },
        linear_acceleration: Vector3 { x: 0.1, y: -0.2, z: 9.81 },
        ..Default::default()
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Cloud,
    Image,
    Imu,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Cloud => "pointcloud2_1MB",
            Kind::Image => "image_1MB",
            Kind::Imu => "imu",
        }
    }
    fn count(self) -> u32 {
        match self {
            Kind::Imu => IMU_MSGS,
            _ => LARGE_MSGS,
        }
    }
}

/// Messages are built once; writing them is what is timed.
struct Payloads {
    clouds: Vec<PointCloud2>,
    images: Vec<Image>,
    imus: Vec<Imu>,
}

fn write_bag(path: &Path, kind: Kind, compression: Compression, p: &Payloads) -> u64 {
    let opts = WriteOptions { compression, ..Default::default() };
    let mut w = BagWriter::create(path, opts).expect("create bag");
    let t0 = 1_700_000_000_000_000_000u64;
    match kind {
        Kind::Cloud => {
            w.add_topic("/points", "sensor_msgs/msg/PointCloud2", Qos::SENSOR).expect("topic");
            for (i, m) in p.clouds.iter().enumerate() {
                w.write("/points", t0 + i as u64 * 100_000_000, m).expect("write");
            }
        }
        Kind::Image => {
            w.add_topic("/image", "sensor_msgs/msg/Image", Qos::SENSOR).expect("topic");
            for (i, m) in p.images.iter().enumerate() {
                w.write("/image", t0 + i as u64 * 33_000_000, m).expect("write");
            }
        }
        Kind::Imu => {
            w.add_topic("/imu", "sensor_msgs/msg/Imu", Qos::SENSOR).expect("topic");
            for (i, m) in p.imus.iter().enumerate() {
                w.write("/imu", t0 + i as u64 * 5_000_000, m).expect("write");
            }
        }
    }
    w.finish().expect("finish");
    std::fs::metadata(path).map(|m| m.len()).unwrap_or(0)
}

/// Read every message and decode it (borrowing for the large types); returns (messages,
/// serialized bytes) so the work cannot be optimized away.
fn read_decode(path: &Path, kind: Kind) -> (u64, u64) {
    let mut r = BagReader::open(path, ReadOptions::default()).expect("open");
    let (mut n, mut bytes) = (0u64, 0u64);
    while let Some(m) = r.next() {
        let m = m.expect("read");
        bytes += m.data.len() as u64;
        match kind {
            Kind::Cloud => {
                let pc: PointCloud2<&[u8]> = m.decode().expect("decode");
                black_box(pc.data.len());
            }
            Kind::Image => {
                let im: Image<&[u8]> = m.decode().expect("decode");
                black_box(im.data.len());
            }
            Kind::Imu => {
                let x: Imu = m.decode().expect("decode");
                black_box(x.linear_acceleration.z);
            }
        }
        n += 1;
    }
    (n, bytes)
}

fn python() -> Option<PathBuf> {
    let p = std::env::var_os("ARBICALIB_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"));
    p.is_file().then_some(p)
}

fn main() {
    let dir = tempfile::tempdir().expect("tempdir");
    let payloads = Payloads {
        clouds: (0..LARGE_MSGS).map(cloud).collect(),
        images: (0..LARGE_MSGS).map(image).collect(),
        imus: (0..IMU_MSGS).map(imu).collect(),
    };
    let mut c = Criterion::default().configure_from_args();
    let mut bags = Vec::new();
    for kind in [Kind::Cloud, Kind::Image, Kind::Imu] {
        for (cname, comp) in [("none", Compression::None), ("zstd", Compression::Zstd)] {
            let path = dir.path().join(format!("{}_{cname}.mcap", kind.name()));
            let file_len = write_bag(&path, kind, comp, &payloads);
            let (n, bytes) = read_decode(&path, kind);
            assert_eq!(n, u64::from(kind.count()));
            let throughput = match kind {
                Kind::Imu => Throughput::Elements(n),
                _ => Throughput::Bytes(bytes),
            };
            let mut g = c.benchmark_group(format!("read_decode/{}", kind.name()));
            g.throughput(throughput.clone());
            g.sample_size(10);
            g.bench_function(cname, |b| b.iter(|| read_decode(&path, kind)));
            g.finish();
            let out = dir.path().join(format!("w_{}_{cname}.mcap", kind.name()));
            let mut g = c.benchmark_group(format!("write/{}", kind.name()));
            g.throughput(throughput);
            g.sample_size(10);
            g.bench_function(cname, |b| b.iter(|| write_bag(&out, kind, comp, &payloads)));
            g.finish();
            bags.push((kind, cname, path, n, bytes, file_len));
        }
    }
    c.final_summary();

    println!("\n== calib-bag vs Python rosbags, read + deserialize, same files, one pass each ==");
    let py = python();
    if py.is_none() {
        println!("(no venv Python: run .ci/setup-venv.sh or set ARBICALIB_PYTHON for the rosbags figures)");
    }
    for (kind, cname, path, n, bytes, file_len) in &bags {
        let t = Instant::now();
        black_box(read_decode(path, *kind));
        let s = t.elapsed().as_secs_f64();
        println!(
            "{:>16} {cname:>4}: {n} msgs, {:.1} MB data, {:.1} MB file | calib-bag {:>10.0} msg/s {:>8.1} MB/s",
            kind.name(),
            *bytes as f64 / 1e6,
            *file_len as f64 / 1e6,
            *n as f64 / s,
            *bytes as f64 / 1e6 / s
        );
        if let Some(py) = &py {
            let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/golden/bench_rosbags.py");
            match std::process::Command::new(py).arg(&script).arg(path).output() {
                Ok(o) if o.status.success() => print!("{:>23}{}", "", String::from_utf8_lossy(&o.stdout)),
                Ok(o) => println!("bench_rosbags.py failed: {}", String::from_utf8_lossy(&o.stderr)),
                Err(e) => println!("cannot run {}: {e}", py.display()),
            }
        }
    }
}
