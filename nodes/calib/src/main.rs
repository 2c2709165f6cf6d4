//! `calib`: the arbicalib command-line tool.
//!
//! Exit codes: 0 success; 1 the command failed (bad or unreadable input, a failed write; the
//! message says what and where); 2 the command line itself was wrong.
mod inspect;
mod synth;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "calib", version, about = "arbicalib: sensor calibration from arbitrary views, as ROS 2 nodes")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print what `ros2 bag info` prints, plus per-type decode failures.
    Inspect {
        /// A `.mcap` file or a rosbag2 folder.
        bag: PathBuf,
    },
    /// Write a synthetic bag with ground truth in its metadata.
    Synth {
        /// Scenario name (see `calib synth --list`).
        scenario: Option<String>,
        /// Output bag (a `.mcap` file, or a folder).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// RNG seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Length of the recording, s (scenarios with a duration).
        #[arg(long)]
        duration: Option<f64>,
        /// List the scenarios.
        #[arg(long)]
        list: bool,
    },
    /// Replay a bag onto ROS 2 (DDS) with /clock, keeping each topic's recorded QoS: our
    /// `ros2 bag play --clock`.
    Play {
        /// A `.mcap` file or a rosbag2 folder.
        bag: PathBuf,
        /// Times real time (2.0 = twice as fast).
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Start again at the end, until interrupted.
        #[arg(long = "loop")]
        loop_: bool,
        /// Skip this much of the bag's beginning, s.
        #[arg(long, default_value_t = 0.0)]
        start_offset: f64,
        /// Only these topics (comma separated or repeated).
        #[arg(long, value_delimiter = ',')]
        topics: Vec<String>,
        /// Do not publish /clock.
        #[arg(long)]
        no_clock: bool,
        /// Wait this long for subscribers to match before publishing, s.
        #[arg(long, default_value_t = 2.0)]
        wait_for_subscribers: f64,
    },
    /// Run the demo over the shipped bags (writes results under `calib_out/`).
    Demo {
        /// Where to write the demo's outputs.
        #[arg(long, default_value = "calib_out/demo")]
        output_dir: PathBuf,
    },
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Inspect { bag } => inspect::run(&bag),
        Command::Synth { list: true, .. } => {
            synth::list();
            Ok(())
        }
        Command::Synth { scenario: Some(s), output: Some(o), seed, duration, .. } => {
            synth::run(&s, &o, synth::SynthArgs { seed, duration_s: duration })
        }
        Command::Synth { .. } => anyhow::bail!("usage: calib synth SCENARIO -o BAG (see --list)"),
        Command::Demo { output_dir } => demo(&output_dir),
        Command::Play { bag, rate, loop_, start_offset, topics, no_clock, wait_for_subscribers } => {
            let opts = node_kit::play::PlayOptions {
                rate,
                loop_,
                start_offset_s: start_offset,
                topics: if topics.is_empty() { None } else { Some(topics) },
                clock: !no_clock,
                wait_for_subscribers_s: wait_for_subscribers,
                ..Default::default()
            };
            play(&bag, opts)
        }
    }
}

fn demo(out: &std::path::Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
    let shipped = PathBuf::from("bags/basic.mcap");
    if shipped.exists() {
        println!("== calib inspect {}", shipped.display());
        inspect::run(&shipped)?;
    }
    let bag = out.join("basic_seed7.mcap");
    println!("\n== calib synth basic -o {} --seed 7 --duration 2", bag.display());
    synth::run("basic", &bag, synth::SynthArgs { seed: 7, duration_s: Some(2.0) })?;
    println!("\n== calib inspect {}", bag.display());
    inspect::run(&bag)
}

fn play(bag: &std::path::Path, opts: node_kit::play::PlayOptions) -> anyhow::Result<()> {
    let _ = env_logger::Builder::from_env(
        env_logger::Env::default().default_filter_or("info,rustdds=error,ros2_client=error"),
    )
    .try_init();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let stats = rt.block_on(node_kit::play::play_bag(bag, opts))?;
    for (topic, n) in &stats.published {
        println!("{topic}: {n} messages");
    }
    println!(
        "played {} messages in {:.2} s ({} loops, {} skipped: not little-endian CDR)",
        stats.published.values().sum::<u64>(),
        stats.wall.as_secs_f64(),
        stats.loops,
        stats.skipped
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            ExitCode::from(1)
        }
    }
}
