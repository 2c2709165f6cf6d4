//! `--bag PATH`: the loop fed from a rosbag2 file as fast as possible.
use std::collections::HashMap;
use std::path::Path;

use anyhow::Result;
use calib_bag::{BagReader, Qos, ReadOptions};

use crate::calibrator::{Calibrator, InputKind};
use crate::engine::{Engine, Outputs, solved_outgoing};

/// Progress and diagnostics are recorded once per second of bag time.
const PROGRESS_PERIOD_NS: u64 = 1_000_000_000;

/// Run from a bag. Returns whether a result was produced.
pub(crate) fn run<C: Calibrator>(
    engine: &mut Engine<C>,
    bag: &Path,
    outputs: &mut Outputs,
    show_bar: bool,
    solve_time: impl Fn(u64) -> calib_msgs::builtin_interfaces::Time,
) -> Result<bool> {
    let mut topics: HashMap<String, (String, InputKind)> = HashMap::new();
    for s in &engine.specs {
        topics.insert(engine.names.resolve(&s.topic), (s.topic.clone(), s.kind));
    }
    let wanted: Vec<String> = topics.keys().cloned().collect();
    let mut reader = BagReader::open(bag, ReadOptions { topics: Some(wanted.clone()), ..Default::default() })?;
    let total = reader.folder_metadata().map(|m| {
        m.rosbag2_bagfile_information
            .topics_with_message_count
            .iter()
            .filter(|t| topics.contains_key(&t.topic_metadata.name))
            .map(|t| t.message_count)
            .sum::<u64>()
    });
    let bar = if show_bar {
        let b = match total {
            Some(n) => indicatif::ProgressBar::new(n),
            None => indicatif::ProgressBar::new_spinner(),
        };
        b.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        let style = indicatif::ProgressStyle::with_template(if total.is_some() {
            "{elapsed_precise} [{bar:40}] {pos}/{len} msgs ({per_sec}) {msg}"
        } else {
            "{elapsed_precise} {spinner} {pos} msgs ({per_sec}) {msg}"
        });
        if let Ok(s) = style {
            b.set_style(s.progress_chars("=> "));
        }
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let result_topic = engine.names.resolve(&engine.cal.result_topic());
    let progress_topic = engine.names.resolve("~/progress");
    let mut produced = false;
    let mut next_progress: Option<u64> = None;
    let mut last_log_time = 0u64;
    let mut n_msgs = 0u64;
    let mut read_error: Option<String> = None;
    let mut out = Vec::new();
    loop {
        let m = match reader.next() {
            None => break,
            Some(Err(e)) => {
                log::error!("bag read error: {e}");
                read_error = Some(e.to_string());
                continue;
            }
            Some(Ok(m)) => m,
        };
        n_msgs += 1;
        bar.inc(1);
        last_log_time = m.log_time;
        let Some((key, kind)) = topics.get(m.channel.topic.as_str()) else { continue };
        if m.channel.type_name != kind.ros_name() {
            engine.count_decode_error(
                key,
                &format!(
                    "bag topic {} has type {}, expected {}",
                    m.channel.topic,
                    m.channel.type_name,
                    kind.ros_name()
                ),
            );
            continue;
        }
        let input = match crate::calibrator::Input::decode(*kind, &m) {
            Ok(i) => i,
            Err(e) => {
                engine.count_decode_error(key, &e.to_string());
                continue;
            }
        };
        let key = key.clone();
        out.clear();
        engine.push(&key, &input, &mut out);
        for o in out.drain(..) {
            let t = engine.names.resolve(&o.topic);
            outputs.record(&t, &o, last_log_time)?;
        }
        let due = *next_progress.get_or_insert(last_log_time);
        if last_log_time >= due {
            next_progress = Some(due + PROGRESS_PERIOD_NS);
            let stamp = calib_msgs::builtin_interfaces::Time::from_nanos(last_log_time as i64);
            let p = engine.progress(stamp);
            bar.set_message(p.status.clone());
            outputs.record_msg(&progress_topic, &p, Qos::DEFAULT, last_log_time)?;
            let d = engine.diagnostics(stamp, &[], false, &[]);
            outputs.record_msg("/diagnostics", &d, Qos::DEFAULT, last_log_time)?;
        }
        if engine.want_solve() {
            produced |= solve_and_record(engine, outputs, &result_topic, last_log_time, &solve_time)?;
        }
    }
    if engine.cal.progress().ready && engine.has_new_data() {
        produced |= solve_and_record(engine, outputs, &result_topic, last_log_time, &solve_time)?;
    }
    if produced {
        out.clear();
        engine.cal.finish_bag(&mut out);
        for o in out.drain(..) {
            let t = engine.names.resolve(&o.topic);
            outputs.record(&t, &o, last_log_time)?;
        }
    }
    let stamp = calib_msgs::builtin_interfaces::Time::from_nanos(last_log_time as i64);
    let p = engine.progress(stamp);
    outputs.record_msg(&progress_topic, &p, Qos::DEFAULT, last_log_time)?;
    let extra: Vec<String> = read_error.iter().map(|e| format!("bag read error: {e}")).collect();
    let d = engine.diagnostics(stamp, &[], false, &extra);
    outputs.record_msg("/diagnostics", &d, Qos::DEFAULT, last_log_time)?;
    bar.finish_and_clear();
    // Summary.
    eprintln!("--- {} on {}: {n_msgs} messages read", engine.names.fully_qualified(), bag.display());
    for (k, s) in &engine.stats {
        eprintln!(
            "  {:<32} received {:>7}  accepted {:>7}  rejected {:>6}  decode errors {:>4}",
            engine.names.resolve(k),
            s.received,
            s.accepted,
            s.rejected,
            s.decode_errors
        );
    }
    for (r, n) in p.rejection_reasons.iter().zip(&p.rejection_counts) {
        eprintln!("  rejected {n:>6} x {r}");
    }
    match (&engine.last_summary, &engine.solve_error) {
        (Some(s), _) if produced => eprintln!("  result: {s}\n  written to {}", outputs.dir.display()),
        (_, Some(e)) => eprintln!("  NO RESULT: solve failed: {e}"),
        _ => eprintln!("  NO RESULT: not ready: {}", p.status),
    }
    Ok(produced)
}

fn solve_and_record<C: Calibrator>(
    engine: &mut Engine<C>,
    outputs: &mut Outputs,
    result_topic: &str,
    log_time: u64,
    solve_time: &impl Fn(u64) -> calib_msgs::builtin_interfaces::Time,
) -> Result<bool> {
    let Ok(s) = engine.solve(solve_time(log_time)) else { return Ok(false) };
    for c in &s.service_calls {
        log::debug!("bag mode: not calling {}", engine.names.resolve(c.service()));
    }
    for o in solved_outgoing(&s, result_topic)? {
        let t = engine.names.resolve(&o.topic);
        outputs.record(&t, &o, log_time)?;
    }
    outputs.write_result(&s.result, &s.files)?;
    Ok(true)
}
