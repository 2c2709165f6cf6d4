//! node-kit: the runtime every arbicalib calibrator binary uses with one call.
//!
//! A calibrator implements [`Calibrator`] around a pure estimator; its `main.rs` calls
//! [`main`] with a [`NodeSpec`] (default node name, parameter specs) and a constructor taking
//! the checked [`Params`]. node-kit then provides:
//!
//! - the ROS 2 command line ([`args`]): `--bag PATH`, `--output-dir DIR`, `--ros-args
//!   --params-file F -p k:=v -r from:=to -r __ns:=/x -r __node:=name --log-level L`;
//! - parameters declared on the node (so `ros2 param list/get/set` work), each with default,
//!   unit and range; unknown keys and out-of-range values are errors naming them
//!   ([`params`]); common parameters of every node in [`common_params`];
//! - one DDS Context per node honouring `ROS_DOMAIN_ID`, `ROS_LOCALHOST_ONLY=1` and
//!   `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` ([`make_context`]);
//! - the loop: inputs (best-effort sensor subscriptions, or a bag read as fast as possible)
//!   -> bounded queue (drops counted) -> estimator thread (push, progress, solve when ready and
//!   again when the accepted count grew by `resolve_growth`, on a `std_srvs/Trigger` call of
//!   `~/solve` (answered with the solve's summary or why there is none), and on any message
//!   on `~/trigger`) -> outputs;
//! - outputs: the result latched (reliable + transient_local, depth 1) on `~/result`,
//!   `/tf_static` (all transforms in one TFMessage), `~/progress` (CalibrationProgress at
//!   `progress_rate_hz`), `/diagnostics` (OK / WARN / ERROR / STALE with reasons: silent
//!   inputs, publishers discovered but nothing received, solve failures), and in the output
//!   directory (default `calib_out/<node name>`), written atomically: `result.yaml`,
//!   `result.json`, the calibrator's extra files, and `output.mcap` holding everything the node
//!   published under its live topic names;
//! - SIGINT / SIGTERM: finish the current step, final solve, write results, leave DDS cleanly;
//! - [`play::play_bag`]: replay a bag onto DDS with `/clock` and the recorded QoS.
//!
//! In bag mode the exit code is 0 only when a result was produced. Set `SOURCE_DATE_EPOCH`
//! (seconds) to make the provenance `solve_time` reproducible.
#![deny(missing_docs)]

pub mod args;
mod bag_mode;
pub mod calibrator;
mod context;
mod engine;
mod live;
pub mod params;
pub mod play;
pub mod raw;
pub mod srv;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context as _, Result};
use calib_msgs::arbicalib_msgs::Provenance;
use calib_msgs::builtin_interfaces::Time;

pub use args::{Names, NodeArgs};
pub use calibrator::{
    Calibrator, Input, InputKind, InputQos, InputSpec, Outgoing, Rejection, RunMode, ServiceCall, SolveContext, Solved,
};
pub use context::{DiscoveryEnv, make_context, make_context_with};
pub use engine::write_atomic;
pub use params::{ParamError, ParamSpec, ParamValue, Params, Range};
pub use raw::RawCdrBody;

/// What a calibrator binary tells node-kit about itself.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    /// Default node name (`-r __node:=` overrides it).
    pub name: &'static str,
    /// One line for `--help`.
    pub description: &'static str,
    /// The calibrator's parameters (node-kit adds [`common_params`]).
    pub params: Vec<ParamSpec>,
}

/// Parameters every node has.
pub fn common_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::bool("use_sim_time", false).unit("").describe("follow /clock instead of the wall clock"),
        ParamSpec::string("robot_id", "").describe("robot identifier written into the provenance"),
        ParamSpec::string("fleet_id", "").describe("fleet identifier written into the provenance"),
        ParamSpec::int("queue_depth", 2000)
            .unit("messages")
            .range(1.0, 1_000_000.0)
            .describe("bounded queue between DDS and the estimator; overflow is counted and dropped"),
        ParamSpec::double("stale_timeout_s", 5.0)
            .unit("s")
            .range(0.1, 3600.0)
            .describe("an input silent this long is reported (WARN; STALE when no input has data)"),
        ParamSpec::double("resolve_growth", 1.5)
            .unit("1")
            .range(1.0, 1000.0)
            .describe("solve again once the accepted samples grew by this factor since the last solve"),
        ParamSpec::double("progress_rate_hz", 1.0)
            .unit("Hz")
            .range(0.1, 50.0)
            .describe("~/progress and /diagnostics rate"),
    ]
}

/// Everything resolved from the command line before a calibrator is built.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Arguments.
    pub args: NodeArgs,
    /// Names and remaps.
    pub names: Names,
    /// Checked parameters (common + the calibrator's).
    pub params: Params,
    /// Output directory.
    pub output_dir: PathBuf,
}

/// Parse arguments and load parameters for `spec` (no logging, no DDS). Used by [`main`] and
/// by tests that check parameter files.
pub fn setup<I: IntoIterator<Item = String>>(spec: &NodeSpec, argv: I) -> Result<Setup> {
    let args = NodeArgs::parse(argv)?;
    let names = Names::new(spec.name, &args)?;
    let mut all = common_params();
    all.extend(spec.params.iter().cloned());
    let mut params = Params::new(&names.fully_qualified(), all);
    for f in &args.params_files {
        params.load_file(f)?;
    }
    for p in &args.params {
        params.set_from_arg(p)?;
    }
    let output_dir = args.output_dir.clone().unwrap_or_else(|| PathBuf::from("calib_out").join(&names.node));
    Ok(Setup { args, names, params, output_dir })
}

fn init_logging(level: Option<&str>) {
    let level = level.map(|l| l.rsplit(":=").next().unwrap_or(l).to_ascii_lowercase());
    let ours = match level.as_deref() {
        Some("fatal") => "error".to_string(),
        Some(l) => l.to_string(),
        None => "info".into(),
    };
    let filter = std::env::var("RUST_LOG").unwrap_or_else(|_| format!("{ours},rustdds=error,ros2_client=error"));
    let _ = env_logger::Builder::new().parse_filters(&filter).format_timestamp_millis().try_init();
}

fn solve_time_fn() -> impl Fn(u64) -> Time {
    let fixed = std::env::var("SOURCE_DATE_EPOCH").ok().and_then(|s| s.trim().parse::<i64>().ok());
    move |_| match fixed {
        Some(s) => Time { sec: s as i32, nanosec: 0 },
        None => {
            let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
            Time::from_nanos(d.as_nanos() as i64)
        }
    }
}

/// The whole node: call this from `main`. Prints `Error: ...` and returns exit code 2 on a
/// setup error, 1 when no result was produced in bag mode, 0 otherwise.
pub fn main<C, F>(spec: NodeSpec, build: F) -> ExitCode
where
    C: Calibrator,
    F: FnOnce(&Params) -> Result<C>,
{
    match run(spec, std::env::args().skip(1), build) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("Error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// [`main`] without the process glue: returns whether a result was produced (bag mode) or the
/// node shut down cleanly (live mode).
pub fn run<C, F, I>(spec: NodeSpec, argv: I, build: F) -> Result<bool>
where
    C: Calibrator,
    F: FnOnce(&Params) -> Result<C>,
    I: IntoIterator<Item = String>,
{
    let s = setup(&spec, argv)?;
    if s.args.help {
        println!("{} — {}\n{}\n\nparameters:\n{}", spec.name, spec.description, args::USAGE, s.params.to_yaml());
        return Ok(true);
    }
    if s.args.print_params {
        print!("{}", s.params.to_yaml());
        return Ok(true);
    }
    init_logging(s.args.log_level.as_deref());
    let mut cal = build(&s.params).context("building the calibrator from its parameters")?;
    cal.set_mode(if s.args.bag.is_some() { RunMode::Bag } else { RunMode::Live });
    let mut provenance = Provenance {
        robot_id: s.params.str("robot_id").to_string(),
        fleet_id: s.params.str("fleet_id").to_string(),
        node_name: s.names.fully_qualified(),
        software_version: concat!("arbicalib ", env!("CARGO_PKG_VERSION")).to_string(),
        ..Default::default()
    };
    let growth = s.params.f64("resolve_growth");
    if let Some(bag) = &s.args.bag {
        provenance.source = Provenance::SOURCE_BAG;
        provenance.bag_path = bag.display().to_string();
        let mut engine = engine::Engine::new(cal, s.names.clone(), growth, provenance);
        let mut outputs = engine::Outputs::new(s.output_dir.clone())?;
        let produced = bag_mode::run(&mut engine, bag, &mut outputs, !s.args.no_progress, solve_time_fn())?;
        outputs.finish()?;
        return Ok(produced);
    }
    provenance.source = Provenance::SOURCE_LIVE;
    let engine = engine::Engine::new(cal, s.names.clone(), growth, provenance);
    let outputs = engine::Outputs::new(s.output_dir.clone())?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let ctx = make_context()?;
        let (params_tx, params_rx) = std::sync::mpsc::channel();
        let node = make_node(&ctx, &s, params_tx)?;
        let cfg = live::LiveConfig {
            queue_depth: s.params.i64("queue_depth").max(1) as usize,
            stale_timeout: Duration::from_secs_f64(s.params.f64("stale_timeout_s")),
            progress_period: Duration::from_secs_f64(1.0 / s.params.f64("progress_rate_hz")),
        };
        let r = live::run(engine, outputs, node, ctx.domain_participant(), params_rx, cfg).await;
        drop(ctx);
        r.map(|_| true)
    })
}

fn make_node(
    ctx: &ros2_client::Context,
    s: &Setup,
    params_tx: std::sync::mpsc::Sender<Params>,
) -> Result<ros2_client::Node> {
    let mut opts = ros2_client::NodeOptions::new().enable_rosout(true);
    for (name, v) in s.params.values() {
        // ros2-client declares use_sim_time itself.
        if name != "use_sim_time" {
            opts = opts.declare_parameter(name, v.to_ros());
        }
    }
    let checker = s.params.clone();
    opts = opts.parameter_validator(Box::new(move |name, value| {
        if name == "use_sim_time" {
            return Ok(());
        }
        let v = ParamValue::from_ros(value).ok_or_else(|| format!("{name}: unsupported parameter type"))?;
        let spec = checker.spec(name).ok_or_else(|| format!("unknown parameter {name:?}"))?;
        spec.check("ros2 param set", v).map(|_| ()).map_err(|e| e.to_string())
    }));
    let current = std::sync::Mutex::new(s.params.clone());
    opts = opts.parameter_set_action(Box::new(move |name, value| {
        if name == "use_sim_time" {
            return Ok(());
        }
        let v = ParamValue::from_ros(value).ok_or_else(|| format!("{name}: unsupported parameter type"))?;
        let mut p = current.lock().map_err(|_| "parameter store poisoned".to_string())?;
        if p.get(name) == Some(&v) {
            return Ok(()); // the initial declaration
        }
        p.set("ros2 param set", name, v).map_err(|e| e.to_string())?;
        log::info!("parameter {name} set");
        let _ = params_tx.send(p.clone());
        Ok(())
    }));
    let nn = ros2_client::NodeName::new(&s.names.namespace, &s.names.node)
        .map_err(|e| anyhow::anyhow!("node name: {e:?}"))?;
    let node = ctx.new_node(nn, opts).map_err(|e| anyhow::anyhow!("creating node: {e:?}"))?;
    if s.params.bool("use_sim_time") {
        node.set_parameter("use_sim_time", ros2_client::ParameterValue::Boolean(true))
            .map_err(|e| anyhow::anyhow!("use_sim_time: {e}"))?;
    }
    Ok(node)
}
