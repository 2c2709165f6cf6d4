//! DDS benchmark (a bench binary printing figures; `cargo bench -p example_calibrator --bench
//! dds_link`). Runs itself inside a loopback-only network namespace (`unshare -n`).
//!
//! 1. Link between two of our node processes (node-kit Context and QoS: a reliable publisher,
//!    the best-effort keep-last subscription every calibrator input uses): 1 kHz
//!    sensor_msgs/Imu and 10 Hz 4 MB sensor_msgs/PointCloud2. Latency = receive wall time minus
//!    the header stamp the publisher set just before publishing (same clock, same machine):
//!    percentiles, delivered fraction, throughput, CPU and peak RSS of each side.
//! 2. The real node (`example_calibrator`, live) fed the same streams: its CPU share and peak
//!    RSS while they run, and how many messages it accepted (from the progress it recorded).
//!
//! Options (after `--`): `--secs N` (default 10).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, Result, anyhow};
use calib_bag::Qos;
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::sensor_msgs::{Imu, PointCloud2, PointField};
use calib_msgs::std_msgs::Header;
use futures::StreamExt;
use node_kit::raw::{name, qos_profile, type_name};
use ros2_client::{NodeName, NodeOptions};

const CLOUD_POINTS: u32 = 262_144; // x y z intensity float32: 4 MiB

fn wall_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0)
}

/// (utime + stime) seconds and peak RSS (MiB) of a process.
fn usage(pid: &str) -> Result<(f64, f64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    let after = stat.rsplit_once(')').ok_or_else(|| anyhow!("bad stat"))?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields 14 and 15 of stat are at 11 and 12 after the ") state" split; USER_HZ is 100 on Linux.
    let cpu = (f[11].parse::<f64>()? + f[12].parse::<f64>()?) / 100.0;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let hwm = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap_or(0.0);
    Ok((cpu, hwm / 1024.0))
}

fn imu_msg(seq: u64) -> Imu {
    let mut m = Imu {
        header: Header { stamp: Time::from_nanos(wall_ns()), frame_id: "imu_link".into() },
        ..Default::default()
    };
    m.angular_velocity.x = 0.01 + 1e-4 * (seq % 7) as f64;
    m.angular_velocity.y = -0.02;
    m.linear_acceleration.z = 9.81;
    m.orientation_covariance[0] = -1.0;
    m
}

fn cloud_msg(data: &[u8]) -> PointCloud2 {
    let fields = ["x", "y", "z", "intensity"]
        .iter()
        .enumerate()
        .map(|(i, n)| PointField { name: (*n).into(), offset: 4 * i as u32, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    PointCloud2 {
        header: Header { stamp: Time::from_nanos(wall_ns()), frame_id: "lidar".into() },
        height: 1,
        width: CLOUD_POINTS,
        fields,
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * CLOUD_POINTS,
        data: data.to_vec(),
        is_dense: true,
    }
}

fn new_node(ctx: &ros2_client::Context, n: &str) -> Result<ros2_client::Node> {
    ctx.new_node(NodeName::new("/", n).map_err(|e| anyhow!("{e:?}"))?, NodeOptions::new().enable_rosout(false))
        .map_err(|e| anyhow!("{e:?}"))
}

/// `--role pub KIND RATE_HZ SECS TOPIC`: publish, reliable (as drivers usually do).
async fn role_pub(kind: &str, rate: f64, secs: f64, topic: &str) -> Result<()> {
    let ctx = node_kit::make_context()?;
    let mut node = new_node(&ctx, "bench_pub")?;
    let spinner = tokio::spawn(node.spinner().map_err(|e| anyhow!("{e:?}"))?.spin());
    let q = qos_profile(Qos { depth: 10, ..Qos::DEFAULT });
    let cloud_data: Vec<u8> = (0..CLOUD_POINTS)
        .flat_map(|i| {
            let a = i as f32 * 1e-3;
            [a.cos() * 10.0, a.sin() * 10.0, (i % 64) as f32 * 0.05, 1.0].into_iter().flat_map(f32::to_le_bytes)
        })
        .collect();
    let ty = if kind == "imu" { "sensor_msgs/msg/Imu" } else { "sensor_msgs/msg/PointCloud2" };
    let t = node.create_topic(&name(topic)?, type_name(ty)?, &q).map_err(|e| anyhow!("{e:?}"))?;
    let (pi, pc) = if kind == "imu" {
        (Some(node.create_publisher::<Imu>(&t, None).map_err(|e| anyhow!("{e:?}"))?), None)
    } else {
        (None, Some(node.create_publisher::<PointCloud2>(&t, None).map_err(|e| anyhow!("{e:?}"))?))
    };
    let waited = match (&pi, &pc) {
        (Some(p), _) => tokio::time::timeout(Duration::from_secs(15), p.wait_for_subscription(&node)).await,
        (_, Some(p)) => tokio::time::timeout(Duration::from_secs(15), p.wait_for_subscription(&node)).await,
        _ => Ok(()),
    };
    waited.map_err(|_| anyhow!("no subscriber matched {topic} in 15 s"))?;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (cpu0, _) = usage("self")?;
    let period = Duration::from_secs_f64(1.0 / rate);
    let n = (rate * secs).round() as u64;
    let start = Instant::now();
    let mut sent = 0u64;
    let mut late = Duration::ZERO;
    for i in 0..n {
        let due = start + period * i as u32;
        let now = Instant::now();
        if due > now {
            tokio::time::sleep(due - now).await;
        } else {
            late = late.max(now - due);
        }
        let r = match (&pi, &pc) {
            (Some(p), _) => p.async_publish(imu_msg(i)).await.is_ok(),
            (_, Some(p)) => p.async_publish(cloud_msg(&cloud_data)).await.is_ok(),
            _ => false,
        };
        if r {
            sent += 1;
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let (cpu1, rss) = usage("self")?;
    println!(
        "PUB sent={sent} in {wall:.2} s (max lateness {:.1} ms) cpu={:.1}% rss_peak={rss:.0}MiB",
        late.as_secs_f64() * 1e3,
        100.0 * (cpu1 - cpu0) / wall
    );
    tokio::time::sleep(Duration::from_millis(1500)).await;
    drop((pi, pc));
    node.stop_spinner();
    let _ = spinner.await;
    Ok(())
}

/// `--role sub KIND SECS TOPIC`: subscribe as node-kit does (best effort, keep last 100 for
/// IMU, 10 for clouds).
async fn role_sub(kind: &str, secs: f64, topic: &str) -> Result<()> {
    let ctx = node_kit::make_context()?;
    let mut node = new_node(&ctx, "bench_sub")?;
    let spinner = tokio::spawn(node.spinner().map_err(|e| anyhow!("{e:?}"))?.spin());
    let q = qos_profile(Qos { depth: if kind == "imu" { 100 } else { 10 }, ..Qos::SENSOR });
    let ty = if kind == "imu" { "sensor_msgs/msg/Imu" } else { "sensor_msgs/msg/PointCloud2" };
    let t = node.create_topic(&name(topic)?, type_name(ty)?, &q).map_err(|e| anyhow!("{e:?}"))?;
    let mut lat_us: Vec<f64> = Vec::new();
    let mut bytes = 0usize;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    let (cpu0, _) = usage("self")?;
    let t_start = Instant::now();
    let window = Duration::from_secs_f64(secs + 20.0);
    macro_rules! collect {
        ($ty:ty, $size:expr) => {{
            let sub = node.create_subscription::<$ty>(&t, None).map_err(|e| anyhow!("{e:?}"))?;
            let st = sub.async_stream();
            futures::pin_mut!(st);
            loop {
                // Stop 2 s after the last message once data flowed, or at the window's end.
                let idle = if first.is_some() { Duration::from_secs(2) } else { window };
                match tokio::time::timeout(idle, st.next()).await {
                    Ok(Some(Ok((m, _)))) => {
                        let now = wall_ns();
                        first.get_or_insert_with(Instant::now);
                        last = Instant::now();
                        lat_us.push((now - m.header.stamp.as_nanos()) as f64 * 1e-3);
                        let f: fn(&$ty) -> usize = $size;
                        bytes += f(&m);
                    }
                    Ok(Some(Err(_))) => {}
                    _ => break,
                }
                if t_start.elapsed() > window {
                    break;
                }
            }
        }};
    }
    if kind == "imu" {
        collect!(Imu, |_| 0);
    } else {
        collect!(PointCloud2, |m| m.data.len());
    }
    let (cpu1, rss) = usage("self")?;
    let span = first.map(|f| (last - f).as_secs_f64()).unwrap_or(0.0);
    lat_us.sort_by(f64::total_cmp);
    let pct = |p: f64| lat_us.get(((lat_us.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
    println!(
        "SUB received={} span={span:.2}s rate={:.1}/s throughput={:.1}MB/s latency_us p50={:.0} p90={:.0} p99={:.0} max={:.0} cpu={:.1}% rss_peak={rss:.0}MiB",
        lat_us.len(),
        lat_us.len() as f64 / span.max(1e-9),
        bytes as f64 / span.max(1e-9) / 1e6,
        pct(0.5),
        pct(0.9),
        pct(0.99),
        pct(1.0),
        100.0 * (cpu1 - cpu0) / t_start.elapsed().as_secs_f64().max(1e-9),
    );
    node.stop_spinner();
    let _ = spinner.await;
    Ok(())
}

fn spawn_self(args: &[&str]) -> Result<Child> {
    let exe = std::env::current_exe()?;
    Command::new(exe).arg("--role").args(args).stdout(Stdio::piped()).spawn().context("spawning bench role")
}

fn finish(c: Child) -> Result<String> {
    let o = c.wait_with_output()?;
    let s = String::from_utf8_lossy(&o.stdout).trim().to_string();
    if !o.status.success() {
        return Err(anyhow!("bench role failed ({}): {s}", o.status));
    }
    Ok(s)
}

fn link(kind: &str, rate: f64, secs: f64) -> Result<()> {
    let topic = format!("/bench/{kind}");
    let sub = spawn_self(&["sub", kind, &secs.to_string(), &topic])?;
    let publ = spawn_self(&["pub", kind, &rate.to_string(), &secs.to_string(), &topic])?;
    let p = finish(publ)?;
    let s = finish(sub)?;
    println!("link {kind} {rate} Hz for {secs} s:\n  {p}\n  {s}");
    Ok(())
}

/// The real node fed `kind` at `rate`: CPU share and peak RSS, accepted count from its recording.
fn node(kind: &str, rate: f64, secs: f64) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("out");
    let mut n = Command::new(env!("CARGO_BIN_EXE_example_calibrator"))
        .arg("--output-dir")
        .arg(&out)
        .args(["--ros-args", "-p", "min_samples:=10000000", "-p", "queue_depth:=2000"])
        .env("RUST_LOG", "warn,rustdds=error,ros2_client=error")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let pid = n.id().to_string();
    std::thread::sleep(Duration::from_secs(2));
    if let Some(st) = n.try_wait()? {
        let mut e = String::new();
        std::io::Read::read_to_string(&mut n.stderr.take().ok_or_else(|| anyhow!("no stderr"))?, &mut e)?;
        return Err(anyhow!("example_calibrator exited ({st}): {e}"));
    }
    let topic = if kind == "imu" { "/imu/data_raw" } else { "/points" };
    let (c0, _) = usage(&pid)?;
    let t0 = Instant::now();
    let publ = spawn_self(&["pub", kind, &rate.to_string(), &secs.to_string(), topic])?;
    let p = finish(publ)?;
    let (c1, rss) = usage(&pid)?;
    let wall = t0.elapsed().as_secs_f64();
    let _ = Command::new("kill").args(["-INT", &pid]).status();
    n.wait()?;
    let accepted = last_progress_accepted(&out.join("output.mcap")).unwrap_or(0);
    println!(
        "example_calibrator live, {kind} {rate} Hz for {secs} s:\n  {p}\n  node: accepted={accepted} cpu={:.1}% (of one core, over {wall:.1} s incl. discovery) rss_peak={rss:.0}MiB",
        100.0 * (c1 - c0) / wall
    );
    Ok(())
}

fn last_progress_accepted(bag: &std::path::Path) -> Result<u32> {
    let mut r = calib_bag::BagReader::open(bag, Default::default())?;
    let mut n = 0;
    while let Some(m) = r.next() {
        let m = m?;
        if m.channel.topic.ends_with("/progress") {
            let p: calib_msgs::arbicalib_msgs::CalibrationProgress = m.decode()?;
            n = p.samples_accepted;
        }
    }
    Ok(n)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--role") {
        let a: Vec<&str> = args[2..].iter().map(String::as_str).collect();
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
        return match a.as_slice() {
            ["pub", kind, rate, secs, topic] => rt.block_on(role_pub(kind, rate.parse()?, secs.parse()?, topic)),
            ["sub", kind, secs, topic] => rt.block_on(role_sub(kind, secs.parse()?, topic)),
            _ => Err(anyhow!("bad role arguments {a:?}")),
        };
    }
    let secs: f64 = args.iter().position(|a| a == "--secs").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(10.0);
    if std::env::var_os("ARBICALIB_BENCH_NETNS").is_none() {
        // Re-run inside a loopback-only network namespace: discovery never leaves the machine.
        let exe = std::env::current_exe()?;
        let st = Command::new("unshare")
            .args(["-n", "sh", "-c", "ip link set lo up && exec \"$0\" --secs \"$1\""])
            .arg(exe)
            .arg(secs.to_string())
            .env("ARBICALIB_BENCH_NETNS", "1")
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .status()
            .context("unshare -n (needed to keep DDS discovery on loopback)")?;
        std::process::exit(st.code().unwrap_or(1));
    }
    println!(
        "dds_link: {} CPU cores, loopback-only netns",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    link("imu", 1000.0, secs)?;
    link("cloud", 10.0, secs)?;
    node("imu", 1000.0, secs)?;
    node("cloud", 10.0, secs)?;
    Ok(())
}
