//! Live mode: DDS subscriptions -> bounded queue -> estimator thread -> DDS publications.
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use calib_bag::Qos;
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::{rosgraph_msgs, sensor_msgs as s, std_msgs};
use futures::StreamExt;
use ros2_client::{Node, Publisher};

use crate::calibrator::{Calibrator, Input, InputKind, InputQos, Outgoing, ServiceCall};
use crate::engine::{Engine, Outputs, solved_outgoing};
use crate::params::Params;
use crate::raw::{RawCdrBody, name, qos_profile, type_name};

enum Ctl {
    Tick {
        stamp: Time,
        silent: Vec<String>,
        stale: bool,
    },
    /// A solve request; the reply (success, message) goes to the sender when there is one.
    Trigger(Option<tokio::sync::oneshot::Sender<(bool, String)>>),
    Params(Params),
    Shutdown,
}

/// Settings of the live loop.
pub(crate) struct LiveConfig {
    pub queue_depth: usize,
    pub stale_timeout: Duration,
    pub progress_period: Duration,
}

struct InputCounters {
    received: AtomicU64,
    dropped: AtomicU64,
    decode_errors: AtomicU64,
}

fn now_wall() -> Time {
    let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    Time::from_nanos(d.as_nanos() as i64)
}

/// The estimator thread: owns the calibrator and the outputs.
#[allow(clippy::too_many_arguments)]
fn worker<C: Calibrator>(
    mut engine: Engine<C>,
    mut outputs: Outputs,
    data: Receiver<(usize, Input)>,
    ctl: Receiver<Ctl>,
    counters: Arc<Vec<InputCounters>>,
    publish: tokio::sync::mpsc::UnboundedSender<Vec<(String, Outgoing)>>,
    calls: tokio::sync::mpsc::UnboundedSender<ServiceCall>,
    call_failures: Arc<std::sync::Mutex<Vec<String>>>,
    clock: Arc<AtomicI64>,
) -> Result<bool> {
    let keys: Vec<String> = engine.specs.iter().map(|s| s.topic.clone()).collect();
    let result_topic = engine.names.resolve(&engine.cal.result_topic());
    let progress_topic = engine.names.resolve("~/progress");
    let mut produced = false;
    let mut seen_drops = vec![0u64; keys.len()];
    let mut seen_decode = vec![0u64; keys.len()];
    let mut out = Vec::new();
    let log_ns = |c: &AtomicI64| c.load(Ordering::Relaxed).max(0) as u64;
    let send = |outputs: &mut Outputs, v: Vec<(String, Outgoing)>, t: u64| -> Result<()> {
        for (topic, o) in &v {
            outputs.record(topic, o, t)?;
        }
        let _ = publish.send(v);
        Ok(())
    };
    let do_solve = |engine: &mut Engine<C>, outputs: &mut Outputs, t: u64| -> Result<bool> {
        let Ok(s) = engine.solve(now_wall()) else { return Ok(false) };
        outputs.write_result(&s.result, &s.files)?;
        let v: Vec<(String, Outgoing)> =
            solved_outgoing(&s, &result_topic)?.into_iter().map(|o| (engine.names.resolve(&o.topic), o)).collect();
        for (topic, o) in &v {
            outputs.record(topic, o, t)?;
        }
        let _ = publish.send(v);
        for c in &s.service_calls {
            let _ = calls.send(match c {
                ServiceCall::SetCameraInfo { service, camera_info } => ServiceCall::SetCameraInfo {
                    service: engine.names.resolve(service),
                    camera_info: camera_info.clone(),
                },
            });
        }
        Ok(true)
    };
    loop {
        let mut shutdown = false;
        while let Ok(c) = ctl.try_recv() {
            match c {
                Ctl::Tick { stamp, silent, stale } => {
                    for (i, k) in keys.iter().enumerate() {
                        let d = counters[i].dropped.load(Ordering::Relaxed);
                        engine.count_drop(k, d - seen_drops[i]);
                        seen_drops[i] = d;
                        let e = counters[i].decode_errors.load(Ordering::Relaxed);
                        for _ in seen_decode[i]..e {
                            engine.count_decode_error(k, "DDS sample did not deserialize");
                        }
                        seen_decode[i] = e;
                    }
                    let p = engine.progress(stamp);
                    let failed = call_failures.lock().map(|v| v.clone()).unwrap_or_default();
                    let d = engine.diagnostics(stamp, &silent, stale, &failed);
                    let t = stamp.as_nanos().max(0) as u64;
                    let v = vec![
                        (progress_topic.clone(), Outgoing::stream("~/progress", &p)?),
                        ("/diagnostics".to_string(), Outgoing::new("/diagnostics", &d, Qos::DEFAULT)?),
                    ];
                    send(&mut outputs, v, t)?;
                }
                Ctl::Trigger(reply) => {
                    log::info!("solve requested");
                    let p = engine.cal.progress();
                    let answer = if !p.ready {
                        (false, format!("not ready: {}", p.status))
                    } else if do_solve(&mut engine, &mut outputs, log_ns(&clock))? {
                        produced = true;
                        (true, engine.last_summary.clone().unwrap_or_default())
                    } else {
                        (false, format!("solve failed: {}", engine.solve_error.clone().unwrap_or_default()))
                    };
                    if let Some(r) = reply {
                        let _ = r.send(answer);
                    }
                }
                Ctl::Params(p) => {
                    if let Err(e) = engine.cal.reconfigure(&p) {
                        log::warn!("reconfigure refused: {e}");
                    }
                }
                Ctl::Shutdown => shutdown = true,
            }
        }
        if shutdown {
            break;
        }
        match data.recv_timeout(Duration::from_millis(20)) {
            Ok((i, input)) => {
                out.clear();
                engine.push(&keys[i], &input, &mut out);
                if !out.is_empty() {
                    let v = out.drain(..).map(|o| (engine.names.resolve(&o.topic), o)).collect();
                    send(&mut outputs, v, log_ns(&clock))?;
                }
                if engine.want_solve() {
                    produced |= do_solve(&mut engine, &mut outputs, log_ns(&clock))?;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    // Shutdown: take what is still queued, then a final solve on everything.
    while let Ok((i, input)) = data.try_recv() {
        out.clear();
        engine.push(&keys[i], &input, &mut out);
    }
    if engine.cal.progress().ready && engine.has_new_data() {
        produced |= do_solve(&mut engine, &mut outputs, log_ns(&clock))?;
    }
    let stamp = now_wall();
    let p = engine.progress(stamp);
    outputs.record_msg(&progress_topic, &p, Qos::DEFAULT, log_ns(&clock))?;
    if let Some(path) = outputs.finish()? {
        log::info!("wrote {} ({} messages)", path.display(), outputs.recorded);
    }
    match &engine.last_summary {
        Some(s) if produced => log::info!("result: {s}; files in {}", outputs.dir.display()),
        _ => log::warn!("no result: {}", p.status),
    }
    Ok(produced)
}

#[allow(clippy::too_many_arguments)]
fn spawn_input<T>(
    node: &mut Node,
    topic: &str,
    kind: InputKind,
    qos: InputQos,
    idx: usize,
    tx: SyncSender<(usize, Input)>,
    counters: Arc<Vec<InputCounters>>,
    wrap: fn(T) -> Input,
) -> Result<()>
where
    T: serde::de::DeserializeOwned + Send + 'static,
{
    let profile = qos_profile(match qos {
        // Reader history holds whole samples: deep for small high-rate messages (1 kHz IMU),
        // shallow for megabyte clouds and images (100 x 4 MB clouds would be 400 MB of cache).
        InputQos::Sensor => {
            let big = matches!(kind, InputKind::PointCloud2 | InputKind::Image | InputKind::CompressedImage);
            Qos { depth: if big { 10 } else { 100 }, ..Qos::SENSOR }
        }
        InputQos::Latched => Qos::LATCHED,
    });
    let t = node.create_topic(&name(topic)?, type_name(kind.ros_name())?, &profile).map_err(|e| anyhow!("{e:?}"))?;
    let sub = node.create_subscription::<T>(&t, None).map_err(|e| anyhow!("subscribing {topic}: {e:?}"))?;
    let topic = topic.to_string();
    // ros2-client streams borrow a Subscription that is not Sync: one small thread each.
    std::thread::spawn(move || {
        futures::executor::block_on(async move {
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Some(r) = stream.next().await {
                let c = &counters[idx];
                match r {
                    Ok((m, _)) => {
                        c.received.fetch_add(1, Ordering::Relaxed);
                        match tx.try_send((idx, wrap(m))) {
                            Ok(()) => {}
                            Err(TrySendError::Full(_)) => {
                                c.dropped.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(TrySendError::Disconnected(_)) => break,
                        }
                    }
                    Err(e) => {
                        c.decode_errors.fetch_add(1, Ordering::Relaxed);
                        log::debug!("{topic}: read error {e:?}");
                    }
                }
            }
        })
    });
    Ok(())
}

/// Why a topic that should carry data is silent, from the DDS writers discovered on it: none,
/// writers of another type, writers whose QoS cannot match ours (named), or compatible writers
/// that send nothing.
fn writers_report(
    dp: &ros2_client::dds::rustdds::DomainParticipant,
    topic: &str,
    kind: InputKind,
    qos: InputQos,
) -> String {
    use ros2_client::ros2::policy::{Durability, Reliability};
    let dds_topic = format!("rt/{}", topic.trim_start_matches('/'));
    let want_type = type_name(kind.ros_name()).map(|t| t.dds_msg_type()).unwrap_or_default();
    let writers: Vec<_> =
        dp.discovered_writers().into_iter().filter(|w| w.publication_topic_data.topic_name == dds_topic).collect();
    if writers.is_empty() {
        return "no publisher discovered".into();
    }
    let mut problems = Vec::new();
    for w in &writers {
        let d = &w.publication_topic_data;
        if d.type_name != want_type {
            problems.push(format!("a publisher offers type {} but this input is {}", d.type_name, kind.ros_name()));
            continue;
        }
        if qos == InputQos::Latched {
            if matches!(d.reliability, None | Some(Reliability::BestEffort)) {
                problems.push("QoS mismatch: a publisher offers best effort, this input requests reliable".to_string());
            }
            if matches!(d.durability, None | Some(Durability::Volatile)) {
                problems.push(
                    "QoS mismatch: a publisher offers volatile, this input requests transient_local (latched)"
                        .to_string(),
                );
            }
        }
    }
    if problems.is_empty() {
        format!("{} publisher(s) with matching type and QoS discovered, but nothing received", writers.len())
    } else {
        problems.dedup();
        format!("{} publisher(s) discovered: {}", writers.len(), problems.join("; "))
    }
}

/// Run live until SIGINT / SIGTERM. Returns whether a result was produced.
pub(crate) async fn run<C: Calibrator>(
    engine: Engine<C>,
    outputs: Outputs,
    mut node: Node,
    dp: ros2_client::dds::rustdds::DomainParticipant,
    params_rx: std::sync::mpsc::Receiver<Params>,
    cfg: LiveConfig,
) -> Result<bool> {
    let spinner = tokio::spawn(node.spinner().map_err(|e| anyhow!("{e:?}"))?.spin());
    let specs = engine.specs.clone();
    let resolved: Vec<String> = specs.iter().map(|s| engine.names.resolve(&s.topic)).collect();
    let counters: Arc<Vec<InputCounters>> = Arc::new(
        specs
            .iter()
            .map(|_| InputCounters {
                received: AtomicU64::new(0),
                dropped: AtomicU64::new(0),
                decode_errors: AtomicU64::new(0),
            })
            .collect(),
    );
    let (data_tx, data_rx) = std::sync::mpsc::sync_channel(cfg.queue_depth.max(1));
    for (i, spec) in specs.iter().enumerate() {
        let (t, k, q, tx, c) = (&resolved[i], spec.kind, spec.qos, data_tx.clone(), counters.clone());
        match spec.kind {
            InputKind::Imu => spawn_input::<s::Imu>(&mut node, t, k, q, i, tx, c, Input::Imu)?,
            InputKind::MagneticField => {
                spawn_input::<s::MagneticField>(&mut node, t, k, q, i, tx, c, Input::MagneticField)?
            }
            InputKind::PointCloud2 => spawn_input::<s::PointCloud2>(&mut node, t, k, q, i, tx, c, Input::PointCloud2)?,
            InputKind::Image => spawn_input::<s::Image>(&mut node, t, k, q, i, tx, c, Input::Image)?,
            InputKind::CompressedImage => {
                spawn_input::<s::CompressedImage>(&mut node, t, k, q, i, tx, c, Input::CompressedImage)?
            }
            InputKind::CameraInfo => spawn_input::<s::CameraInfo>(&mut node, t, k, q, i, tx, c, Input::CameraInfo)?,
            InputKind::Odometry => {
                spawn_input::<calib_msgs::nav_msgs::Odometry>(&mut node, t, k, q, i, tx, c, Input::Odometry)?
            }
            InputKind::TFMessage => {
                spawn_input::<calib_msgs::tf2_msgs::TFMessage>(&mut node, t, k, q, i, tx, c, Input::TFMessage)?
            }
            InputKind::PoseStamped => {
                spawn_input::<calib_msgs::geometry_msgs::PoseStamped>(&mut node, t, k, q, i, tx, c, Input::PoseStamped)?
            }
            InputKind::PoseWithCovarianceStamped => {
                spawn_input::<calib_msgs::geometry_msgs::PoseWithCovarianceStamped>(
                    &mut node,
                    t,
                    k,
                    q,
                    i,
                    tx,
                    c,
                    Input::PoseWithCovarianceStamped,
                )?
            }
            InputKind::NavSatFix => spawn_input::<s::NavSatFix>(&mut node, t, k, q, i, tx, c, Input::NavSatFix)?,
        }
        log::info!("subscribed {} [{}] {:?}", resolved[i], spec.kind.ros_name(), spec.qos);
    }
    drop(data_tx);
    let (ctl_tx, ctl_rx) = std::sync::mpsc::channel();
    let (pub_tx, mut pub_rx) = tokio::sync::mpsc::unbounded_channel::<Vec<(String, Outgoing)>>();
    // Simulated time from /clock (rosgraph_msgs/Clock, best effort like rclcpp's ClockQoS).
    let clock = Arc::new(AtomicI64::new(now_wall().as_nanos()));
    let sim_clock = Arc::new(AtomicI64::new(-1));
    {
        let q = qos_profile(Qos { depth: 1, ..Qos::SENSOR });
        let t = node
            .create_topic(&name("/clock")?, type_name("rosgraph_msgs/msg/Clock")?, &q)
            .map_err(|e| anyhow!("{e:?}"))?;
        let sub = node.create_subscription::<rosgraph_msgs::Clock>(&t, None).map_err(|e| anyhow!("{e:?}"))?;
        let sim = sim_clock.clone();
        std::thread::spawn(move || {
            futures::executor::block_on(async move {
                let st = sub.async_stream();
                futures::pin_mut!(st);
                while let Some(r) = st.next().await {
                    if let Ok((c, _)) = r {
                        sim.store(c.clock.as_nanos(), Ordering::Relaxed);
                    }
                }
            })
        });
    }
    // Trigger topic: any std_msgs/String on ~/trigger asks for a solve now.
    {
        let trigger = engine.names.resolve("~/trigger");
        let q = qos_profile(Qos::DEFAULT);
        let t =
            node.create_topic(&name(&trigger)?, type_name("std_msgs/msg/String")?, &q).map_err(|e| anyhow!("{e:?}"))?;
        let sub = node.create_subscription::<std_msgs::StringMsg>(&t, None).map_err(|e| anyhow!("{e:?}"))?;
        let tx = ctl_tx.clone();
        std::thread::spawn(move || {
            futures::executor::block_on(async move {
                let st = sub.async_stream();
                futures::pin_mut!(st);
                while let Some(r) = st.next().await {
                    if r.is_ok() && tx.send(Ctl::Trigger(None)).is_err() {
                        break;
                    }
                }
            })
        });
    }
    // Trigger service: std_srvs/Trigger on ~/solve runs a solve now and answers with its summary
    // (or why there is none).
    let solve_srv = {
        let srv_name = engine.names.resolve("~/solve");
        node.create_server::<crate::srv::TriggerRequest, crate::srv::TriggerResponse>(
            ros2_client::ServiceMapping::Enhanced,
            &name(&srv_name)?,
            &ros2_client::ServiceTypeName::new("std_srvs", "Trigger"),
            qos_profile(Qos { depth: 10, ..Qos::DEFAULT }),
            qos_profile(Qos { depth: 10, ..Qos::DEFAULT }),
        )
        .map_err(|e| anyhow!("creating service {srv_name}: {e:?}"))?
    };
    let srv_ctl = ctl_tx.clone();
    let names = engine.names.clone();
    let worker_clock = clock.clone();
    let worker_counters = counters.clone();
    let (call_tx, mut call_rx) = tokio::sync::mpsc::unbounded_channel::<ServiceCall>();
    let call_failures = Arc::new(std::sync::Mutex::new(Vec::new()));
    let worker_failures = call_failures.clone();
    let worker = tokio::task::spawn_blocking(move || {
        worker(engine, outputs, data_rx, ctl_rx, worker_counters, pub_tx, call_tx, worker_failures, worker_clock)
    });

    let mut publishers: HashMap<String, Publisher<RawCdrBody>> = HashMap::new();
    // Both signals are streams created once, before the loop: a signal that arrives while another
    // branch's body runs (a publish, a service response) stays pending until the next poll. A
    // `ctrl_c()` future created anew in each `select!` round loses such a signal, and with the
    // handler installed the default action no longer ends the process: the node would hang.
    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut tick = tokio::time::interval(cfg.progress_period);
    let started = Instant::now();
    let mut last_count = vec![(0u64, Instant::now()); specs.len()];
    log::info!("{} running (live); Ctrl-C to finish and write results", names.fully_qualified());
    let req_stream = solve_srv.receive_request_stream();
    futures::pin_mut!(req_stream);
    let mut pending = futures::stream::FuturesUnordered::new();
    loop {
        tokio::select! {
            Some(r) = req_stream.next() => match r {
                Ok((id, _req)) => {
                    let (tx, rx) = tokio::sync::oneshot::channel();
                    if srv_ctl.send(Ctl::Trigger(Some(tx))).is_ok() {
                        pending.push(async move { (id, rx.await) });
                    }
                }
                Err(e) => log::warn!("~/solve request error: {e:?}"),
            },
            Some((id, answer)) = pending.next(), if !pending.is_empty() => {
                let (success, message) = answer.unwrap_or((false, "calibrator stopped".into()));
                if let Err(e) = solve_srv.async_send_response(id, crate::srv::TriggerResponse { success, message }).await {
                    log::warn!("~/solve response error: {e:?}");
                }
            }
            _ = sigint.recv() => { log::info!("SIGINT: finishing"); break; }
            _ = sigterm.recv() => { log::info!("SIGTERM: finishing"); break; }
            Some(v) = pub_rx.recv() => publish_all(&mut node, &mut publishers, v).await,
            Some(c) = call_rx.recv() => start_call(&mut node, &dp, c, call_failures.clone()),
            _ = tick.tick() => {
                let use_sim = matches!(node.get_parameter("use_sim_time"), Some(ros2_client::ParameterValue::Boolean(true)));
                let sim = sim_clock.load(Ordering::Relaxed);
                let now = if use_sim { Time::from_nanos(sim.max(0)) } else { now_wall() };
                clock.store(now.as_nanos(), Ordering::Relaxed);
                while let Ok(p) = params_rx.try_recv() { let _ = ctl_tx.send(Ctl::Params(p)); }
                let mut silent = Vec::new();
                let mut any_data = false;
                for (i, spec) in specs.iter().enumerate() {
                    let n = counters[i].received.load(Ordering::Relaxed);
                    any_data |= n > 0;
                    if n != last_count[i].0 { last_count[i] = (n, Instant::now()); }
                    let quiet = last_count[i].1.elapsed();
                    if spec.required && quiet >= cfg.stale_timeout {
                        let why = writers_report(&dp, &resolved[i], spec.kind, spec.qos);
                        silent.push(format!("no data on {} for {:.0} s: {why}", resolved[i], quiet.as_secs_f64()));
                    }
                }
                let stale = !any_data && started.elapsed() >= cfg.stale_timeout;
                if !silent.is_empty() && started.elapsed().as_secs().is_multiple_of(10) { log::warn!("{}", silent.join("; ")); }
                let _ = ctl_tx.send(Ctl::Tick { stamp: now, silent, stale });
            }
        }
    }
    let _ = ctl_tx.send(Ctl::Shutdown);
    let produced = loop {
        while let Ok(v) = pub_rx.try_recv() {
            publish_all(&mut node, &mut publishers, v).await;
        }
        if worker.is_finished() {
            while let Ok(v) = pub_rx.try_recv() {
                publish_all(&mut node, &mut publishers, v).await;
            }
            break worker.await.map_err(|e| anyhow!("estimator thread: {e}"))??;
        }
        // A second signal while the final solve runs ends the process at once, as a ROS user
        // expects of a second Ctrl-C. Files written so far are complete (every write is atomic);
        // the final solve's are not written.
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(10)) => {}
            _ = sigint.recv() => second_signal("SIGINT"),
            _ = sigterm.recv() => second_signal("SIGTERM"),
        }
    };
    // Give reliable late samples a moment, then leave DDS cleanly (entities before the node).
    tokio::time::sleep(Duration::from_millis(200)).await;
    drop(publishers);
    node.stop_spinner();
    if tokio::time::timeout(Duration::from_secs(5), spinner).await.is_err() {
        log::warn!("the DDS spinner did not stop within 5 s; leaving without it");
    }
    drop(node);
    Ok(produced)
}

fn second_signal(which: &str) -> ! {
    log::warn!("{which} again during the final solve: stopping now without its results");
    std::process::exit(130)
}

/// Start a service call in its own task: wait (at most 10 s) until a server is discovered on the
/// request and reply topics, then call (at most 5 s). Failures are logged and kept for
/// diagnostics (a later success on the same service clears them).
fn start_call(
    node: &mut Node,
    dp: &ros2_client::dds::rustdds::DomainParticipant,
    call: ServiceCall,
    failures: Arc<std::sync::Mutex<Vec<String>>>,
) {
    let service = call.service().to_string();
    let record = move |service: &str, outcome: std::result::Result<String, String>| {
        let Ok(mut f) = failures.lock() else { return };
        f.retain(|m| !m.starts_with(&format!("{service}:")));
        match outcome {
            Ok(m) => log::info!("{service}: {m}"),
            Err(m) => {
                log::warn!("{service}: {m}");
                f.push(format!("{service}: {m}"));
            }
        }
    };
    let ServiceCall::SetCameraInfo { camera_info, .. } = call;
    let q = qos_profile(Qos { depth: 10, ..Qos::DEFAULT });
    let client = match name(&service).and_then(|n| {
        node.create_client::<crate::srv::SetCameraInfoRequest, crate::srv::SetCameraInfoResponse>(
            ros2_client::ServiceMapping::Enhanced,
            &n,
            &ros2_client::ServiceTypeName::new("sensor_msgs", "SetCameraInfo"),
            q.clone(),
            q,
        )
        .map_err(|e| anyhow!("creating client: {e:?}"))
    }) {
        Ok(c) => c,
        Err(e) => return record(&service, Err(format!("set_camera_info not called: {e:#}"))),
    };
    let dp = dp.clone();
    tokio::spawn(async move {
        let base = service.trim_start_matches('/');
        let (rq, rr) = (format!("rq/{base}Request"), format!("rr/{base}Reply"));
        let t0 = Instant::now();
        loop {
            let reader = dp.discovered_readers().iter().any(|r| r.subscription_topic_data.topic_name == rq);
            let writer = dp.discovered_writers().iter().any(|w| w.publication_topic_data.topic_name == rr);
            if reader && writer {
                break;
            }
            if t0.elapsed() > Duration::from_secs(10) {
                return record(&service, Err("set_camera_info not called: no server discovered in 10 s".into()));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // Discovery on both sides can lag the match by a moment.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let req = crate::srv::SetCameraInfoRequest { camera_info };
        match tokio::time::timeout(Duration::from_secs(5), client.async_call_service(req)).await {
            Ok(Ok(r)) if r.success => record(&service, Ok(format!("set_camera_info accepted: {}", r.status_message))),
            Ok(Ok(r)) => record(&service, Err(format!("set_camera_info refused: {}", r.status_message))),
            Ok(Err(e)) => record(&service, Err(format!("set_camera_info failed: {e:?}"))),
            Err(_) => record(&service, Err("set_camera_info: no answer in 5 s".into())),
        }
    });
}

async fn publish_all(node: &mut Node, pubs: &mut HashMap<String, Publisher<RawCdrBody>>, v: Vec<(String, Outgoing)>) {
    for (topic, o) in v {
        if let Err(e) = publish_one(node, pubs, &topic, &o).await {
            log::warn!("publishing on {topic}: {e:#}");
        }
    }
}

async fn publish_one(
    node: &mut Node,
    pubs: &mut HashMap<String, Publisher<RawCdrBody>>,
    topic: &str,
    o: &Outgoing,
) -> Result<()> {
    if !pubs.contains_key(topic) {
        let q = qos_profile(o.qos);
        let t = node.create_topic(&name(topic)?, type_name(o.type_name)?, &q).map_err(|e| anyhow!("{e:?}"))?;
        let p = node.create_publisher::<RawCdrBody>(&t, None).map_err(|e| anyhow!("{e:?}"))?;
        pubs.insert(topic.to_string(), p);
    }
    if o.cdr.len() < 4 || o.cdr[..2] != [0x00, 0x01] {
        anyhow::bail!("only CDR little endian can be published");
    }
    let p = pubs.get(topic).ok_or_else(|| anyhow!("publisher vanished"))?;
    p.async_publish(RawCdrBody(o.cdr[4..].to_vec())).await.map_err(|e| anyhow!("{e:?}"))
}
