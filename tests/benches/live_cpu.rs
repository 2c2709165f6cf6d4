//! CPU and memory of each calibrator node running LIVE (a bench binary printing figures:
//! `cargo bench -p arbicalib-tests --bench live_cpu`; the node binaries must be built in the
//! same profile first, e.g. `cargo build --release -p calib -p imu_calibrator ...` for
//! `--release`-built benches, which is what `cargo bench` uses).
//!
//! Each node runs live (use_sim_time) inside a loopback-only network namespace and is fed by
//! `calib play` at the recorded rate: the IMU calibrator with 1 kHz sensor_msgs/Imu + 100 Hz
//! MagneticField (a synthetic hand-placed recording with 12 static poses, written here with
//! calib-synth), the others with their fixture bags in `bags/`. Printed: the node's CPU share
//! over the replay (100 % = one core), peak RSS, and the replay's own CPU for reference.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    arbicalib_tests::workspace_root()
}

fn bin(name: &str) -> PathBuf {
    arbicalib_tests::sibling_binary(name).unwrap_or_else(|e| panic!("{e}"))
}

/// (utime + stime seconds, peak RSS MiB) of a live process.
fn usage(pid: u32) -> (f64, f64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let f: Vec<&str> = stat.rsplit_once(')').map(|x| x.1).unwrap_or("").split_whitespace().collect();
    let cpu = if f.len() > 12 {
        (f[11].parse::<f64>().unwrap_or(0.0) + f[12].parse::<f64>().unwrap_or(0.0)) / 100.0
    } else {
        0.0
    };
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let hwm = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap_or(0.0);
    (cpu, hwm / 1024.0)
}

fn children_cpu_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("").to_string()
}

fn measure(node: &str, bag: &Path, what: &str, args: &[&str]) {
    let out = tempfile::tempdir().unwrap();
    let mut n = Command::new(bin(node))
        .arg("--output-dir")
        .arg(out.path())
        .args(args)
        .args(["-p", "use_sim_time:=true"])
        .current_dir(root())
        .env("RUST_LOG", "warn,rustdds=error,ros2_client=error")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(out.path().join("node.log")).unwrap())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    if let Ok(Some(st)) = n.try_wait() {
        let e = std::fs::read_to_string(out.path().join("node.log")).unwrap_or_default();
        println!("{node:<24} {what:<44} did not start ({st}): {}", e.trim());
        return;
    }
    let (c0, _) = usage(n.id());
    let t0 = Instant::now();
    // `time -f` is not everywhere: measure the replay with bash's `times` instead.
    let play = Command::new("bash")
        .args(["-c", "\"$0\" play \"$1\" --rate 1 >/dev/null 2>&1; times >&2"])
        .arg(bin("calib"))
        .arg(bag)
        .output()
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let (c1, rss) = usage(n.id());
    let _ = Command::new("kill").args(["-INT", &n.id().to_string()]).status();
    let _ = n.wait();
    let results = ["result.json", "extrinsics.json"].iter().any(|f| out.path().join(f).is_file());
    println!(
        "{node:<24} {what:<44} cpu {:5.1} %  rss_peak {rss:6.0} MiB  replay {wall:5.1} s  result {}  (calib play user/sys: {})",
        100.0 * (c1 - c0) / wall,
        if results { "yes" } else { "no" },
        children_cpu_of(&play).replace('\n', " ")
    );
}

fn main() {
    if std::env::var_os("ARBICALIB_BENCH_NETNS").is_none() {
        let exe = std::env::current_exe().unwrap();
        let st = Command::new("unshare")
            .args(["-n", "sh", "-c", "ip link set lo up && exec \"$0\""])
            .arg(exe)
            .env("ARBICALIB_BENCH_NETNS", "1")
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .status()
            .expect("unshare -n (needed to keep DDS discovery on loopback)");
        std::process::exit(st.code().unwrap_or(1));
    }
    println!(
        "live_cpu: {} CPU cores, loopback-only netns",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let dir = tempfile::tempdir().unwrap();
    let imu_bag = dir.path().join("imu_1khz.mcap");
    let mut sc = calib_synth::imu_bag::scenario("imu-benign", Some(49.0)).unwrap();
    sc.accel_rate_hz = 1000.0;
    sc.mag_rate_hz = 100.0;
    sc.with_gyro = true;
    calib_synth::imu_bag::write_scenario("imu-benign", &sc, &imu_bag, 1).unwrap();
    measure(
        "imu_calibrator",
        &imu_bag,
        &format!("1 kHz Imu + 100 Hz mag, {} poses, 49 s", sc.num_sets),
        &["--ros-args", "--params-file", "config/imu_calibrator.yaml"],
    );
    measure(
        "sphere_calibrator",
        &root().join("bags/sphere_basic.mcap"),
        "bags/sphere_basic.mcap (images + clouds)",
        &["--ros-args", "--params-file", "config/sphere_calibrator.yaml"],
    );
    measure(
        "multilidar_calibrator",
        &root().join("bags/multilidar_curve.mcap"),
        "bags/multilidar_curve.mcap (3 LiDARs, odom)",
        &[
            "--ros-args",
            "--params-file",
            "config/multilidar_calibrator.yaml",
            "--params-file",
            "config/multilidar_calibrator_demo.yaml",
        ],
    );
    measure(
        "perspective_calibrator",
        &root().join("bags/perspective_rendered.mcap"),
        "bags/perspective_rendered.mcap (classical)",
        &[
            "--ros-args",
            "--params-file",
            "config/perspective_calibrator.yaml",
            "-r",
            "image:=/camera/image_raw",
            "-r",
            "camera_info:=/camera/camera_info",
        ],
    );
}
