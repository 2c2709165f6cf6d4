//! The mode-independent core: counts, time checks, progress, solve policy, outputs of a solve.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use calib_bag::{BagWriter, Qos, WriteOptions};
use calib_msgs::arbicalib_msgs::{CalibrationProgress, Provenance};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use calib_msgs::std_msgs::Header;
use calib_msgs::tf2_msgs::TFMessage;

use crate::args::Names;
use crate::calibrator::{Calibrator, Input, InputSpec, Outgoing, Rejection, SolveContext, Solved};

/// Counters of one input topic.
#[derive(Debug, Clone, Default)]
pub struct TopicStats {
    /// Messages that reached the calibrator's queue.
    pub received: u64,
    /// Accepted by the calibrator.
    pub accepted: u64,
    /// Rejected (by the calibrator or by node-kit's checks).
    pub rejected: u64,
    /// Dropped because the queue to the estimator was full.
    pub dropped: u64,
    /// Messages that did not decode.
    pub decode_errors: u64,
    last_stamp_ns: Option<i64>,
}

/// Rejections logged per reason before the log goes quiet (counts continue).
const LOG_REJECTIONS_PER_REASON: u32 = 5;

pub(crate) struct Engine<C: Calibrator> {
    pub cal: C,
    pub specs: Vec<InputSpec>,
    pub names: Names,
    pub stats: BTreeMap<String, TopicStats>,
    kit_rejections: BTreeMap<String, u32>,
    first_stamp: Option<Time>,
    last_stamp: Option<Time>,
    accepted_total: u64,
    accepted_at_last_solve: Option<u64>,
    growth: f64,
    pub solves: u32,
    pub last_summary: Option<String>,
    pub last_warnings: Vec<String>,
    pub solve_error: Option<String>,
    provenance: Provenance,
}

impl<C: Calibrator> Engine<C> {
    pub fn new(cal: C, names: Names, growth: f64, provenance: Provenance) -> Self {
        let specs = cal.inputs();
        let stats = specs.iter().map(|s| (s.topic.clone(), TopicStats::default())).collect();
        Engine {
            cal,
            specs,
            names,
            stats,
            kit_rejections: BTreeMap::new(),
            first_stamp: None,
            last_stamp: None,
            accepted_total: 0,
            accepted_at_last_solve: None,
            growth,
            solves: 0,
            last_summary: None,
            last_warnings: vec![],
            solve_error: None,
            provenance,
        }
    }

    /// Count and (the first few of each reason) log a rejected message, with its header stamp
    /// when it has one, so the user can find the frame or sample in the recording.
    fn reject(&mut self, key: &str, r: &Rejection, stamp: Option<Time>) {
        let n = self.kit_rejections.entry(r.reason.clone()).or_default();
        *n += 1;
        if *n <= LOG_REJECTIONS_PER_REASON {
            log::warn!(
                "{}: rejected ({}){}: {}{}",
                self.names.resolve(key),
                r.reason,
                stamp.map_or(String::new(), |t| format!(" at stamp {:.6} s", t.as_secs_f64())),
                r.detail,
                if *n == LOG_REJECTIONS_PER_REASON {
                    " (further rejections of this kind are only counted)"
                } else {
                    ""
                }
            );
        }
        if let Some(s) = self.stats.get_mut(key) {
            s.rejected += 1;
        }
    }

    pub fn count_decode_error(&mut self, key: &str, detail: &str) {
        if let Some(s) = self.stats.get_mut(key) {
            s.decode_errors += 1;
        }
        self.reject(key, &Rejection::new("decode_error", detail), None);
    }

    pub fn count_drop(&mut self, key: &str, n: u64) {
        if let Some(s) = self.stats.get_mut(key) {
            s.dropped += n;
        }
        if n > 0 {
            *self.kit_rejections.entry("queue_overflow".into()).or_default() += n as u32;
        }
    }

    /// Push one message; streams go into `out`.
    pub fn push(&mut self, key: &str, input: &Input, out: &mut Vec<Outgoing>) {
        let stamp = input.stamp();
        if let Some(s) = self.stats.get_mut(key) {
            s.received += 1;
            if let Some(t) = stamp {
                let ns = t.as_nanos();
                if let Some(prev) = s.last_stamp_ns.filter(|p| ns < *p) {
                    let r = Rejection::new(
                        "time_backwards",
                        format!(
                            "stamp {:.6} s is {:.6} s before the previous one",
                            t.as_secs_f64(),
                            (prev - ns) as f64 * 1e-9
                        ),
                    );
                    self.reject(key, &r, stamp);
                    return;
                }
                s.last_stamp_ns = Some(ns);
            }
        }
        match self.cal.push(key, input, out) {
            Ok(()) => {
                self.accepted_total += 1;
                if let Some(s) = self.stats.get_mut(key) {
                    s.accepted += 1;
                }
                if let Some(t) = stamp {
                    self.first_stamp.get_or_insert(t);
                    self.last_stamp = Some(self.last_stamp.map_or(t, |l| l.max(t)));
                }
            }
            Err(r) => self.reject(key, &r, stamp),
        }
    }

    pub fn progress(&self, stamp: Time) -> CalibrationProgress {
        let mut p = self.cal.progress();
        p.header = Header { stamp, frame_id: String::new() };
        for (reason, n) in &self.kit_rejections {
            if let Some(i) = p.rejection_reasons.iter().position(|r| r == reason) {
                p.rejection_counts[i] = p.rejection_counts[i].max(*n);
            } else {
                p.rejection_reasons.push(reason.clone());
                p.rejection_counts.push(*n);
            }
        }
        let kit_total: u32 = self
            .kit_rejections
            .iter()
            .filter(|(r, _)| matches!(r.as_str(), "time_backwards" | "decode_error" | "queue_overflow"))
            .map(|(_, n)| *n)
            .sum();
        p.samples_rejected = p.samples_rejected.saturating_add(kit_total);
        p
    }

    /// Ready, and never solved or the accepted count grew by the growth factor since.
    pub fn want_solve(&self) -> bool {
        if !self.cal.progress().ready {
            return false;
        }
        match self.accepted_at_last_solve {
            None => true,
            Some(n) => self.accepted_total as f64 >= n as f64 * self.growth && self.accepted_total > n,
        }
    }

    pub fn has_new_data(&self) -> bool {
        self.accepted_at_last_solve != Some(self.accepted_total)
    }

    pub fn last_stamp(&self) -> Time {
        self.last_stamp.unwrap_or_default()
    }

    pub fn solve(&mut self, solve_time: Time) -> Result<Solved<C::Result>, String> {
        let mut provenance = self.provenance.clone();
        provenance.data_start = self.first_stamp.unwrap_or_default();
        provenance.data_end = self.last_stamp.unwrap_or_default();
        provenance.solve_time = solve_time;
        let ctx = SolveContext { provenance, stamp: self.last_stamp() };
        self.accepted_at_last_solve = Some(self.accepted_total);
        match self.cal.solve(&ctx) {
            Ok(s) => {
                self.solves += 1;
                self.solve_error = None;
                self.last_summary = Some(s.summary.clone());
                self.last_warnings = s.warnings.clone();
                log::info!("solve #{}: {}", self.solves, s.summary);
                Ok(s)
            }
            Err(e) => {
                let msg = format!("{e:#}");
                log::warn!("solve failed: {msg}");
                self.solve_error = Some(msg.clone());
                Err(msg)
            }
        }
    }

    /// Diagnostics. `silent` lists inputs with no recent data and why.
    pub fn diagnostics(&self, stamp: Time, silent: &[String], stale: bool, extra: &[String]) -> DiagnosticArray {
        let p = self.cal.progress();
        let (level, message) = if stale {
            (DiagnosticStatus::STALE, format!("no input data: {}", silent.join("; ")))
        } else if let Some(e) = &self.solve_error {
            (DiagnosticStatus::ERROR, format!("solve failed: {e}"))
        } else if !silent.is_empty() || !extra.is_empty() || !self.last_warnings.is_empty() {
            let mut v: Vec<String> = silent.to_vec();
            v.extend(extra.iter().cloned());
            v.extend(self.last_warnings.iter().cloned());
            (DiagnosticStatus::WARN, v.join("; "))
        } else if let Some(s) = &self.last_summary {
            (DiagnosticStatus::OK, format!("calibrated: {s}"))
        } else {
            (DiagnosticStatus::OK, format!("collecting: {}", p.status))
        };
        let mut values = vec![
            KeyValue { key: "samples_accepted".into(), value: p.samples_accepted.to_string() },
            KeyValue { key: "samples_rejected".into(), value: p.samples_rejected.to_string() },
            KeyValue { key: "ready".into(), value: p.ready.to_string() },
            KeyValue { key: "solves".into(), value: self.solves.to_string() },
        ];
        for (reason, n) in &self.kit_rejections {
            values.push(KeyValue { key: format!("rejected.{reason}"), value: n.to_string() });
        }
        for (k, s) in &self.stats {
            let t = self.names.resolve(k);
            values.push(KeyValue {
                key: t.to_string(),
                value: format!(
                    "received={} accepted={} rejected={} dropped={} decode_errors={}",
                    s.received, s.accepted, s.rejected, s.dropped, s.decode_errors
                ),
            });
        }
        DiagnosticArray {
            header: Header { stamp, frame_id: String::new() },
            status: vec![DiagnosticStatus {
                level,
                name: format!("{}: calibration", self.names.node),
                message,
                hardware_id: self.names.fully_qualified(),
                values,
            }],
        }
    }
}

/// The messages a solve publishes: the result (latched), `/tf_static` with every transform in
/// one TFMessage, and the extra latched outputs.
pub(crate) fn solved_outgoing<R: serde::Serialize + calib_msgs::RosMessage>(
    s: &Solved<R>,
    result_topic: &str,
) -> anyhow::Result<Vec<Outgoing>> {
    let mut v = vec![Outgoing::latched(result_topic, &s.result)?];
    if !s.transforms.is_empty() {
        v.push(Outgoing::latched("/tf_static", &TFMessage { transforms: s.transforms.clone() })?);
    }
    v.extend(s.latched.iter().cloned());
    Ok(v)
}

/// Write `bytes` to `dir/name` atomically (temporary file, fsync, rename).
pub fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<PathBuf> {
    use std::io::Write;
    std::fs::create_dir_all(dir)?;
    let final_path = dir.join(name);
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, &final_path)?;
    Ok(final_path)
}

/// Result files and the recording of everything published.
pub(crate) struct Outputs {
    pub dir: PathBuf,
    recorder: Option<BagWriter>,
    pub recorded: u64,
}

impl Outputs {
    pub fn new(dir: PathBuf) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("creating output dir {}: {e}", dir.display()))?;
        let opts = WriteOptions { folder: Some(false), ..WriteOptions::default() };
        let recorder = BagWriter::create(dir.join("output.mcap"), opts)?;
        Ok(Outputs { dir, recorder: Some(recorder), recorded: 0 })
    }

    /// Record a message under its resolved topic name.
    pub fn record(&mut self, topic: &str, o: &Outgoing, log_time_ns: u64) -> anyhow::Result<()> {
        if let Some(w) = self.recorder.as_mut() {
            w.add_topic(topic, o.type_name, o.qos)?;
            let t = o.log_time_ns.unwrap_or(log_time_ns);
            w.write_raw(topic, t, t, &o.cdr)?;
            self.recorded += 1;
        }
        Ok(())
    }

    pub fn record_msg<T: serde::Serialize + calib_msgs::RosMessage>(
        &mut self,
        topic: &str,
        msg: &T,
        qos: Qos,
        log_time_ns: u64,
    ) -> anyhow::Result<()> {
        let o = Outgoing::new(topic, msg, qos)?;
        self.record(topic, &o, log_time_ns)
    }

    pub fn write_result<R: serde::Serialize>(&self, result: &R, files: &[(String, Vec<u8>)]) -> anyhow::Result<()> {
        let yaml = serde_norway::to_string(result)?;
        write_atomic(&self.dir, "result.yaml", yaml.as_bytes())?;
        let json = serde_json::to_string_pretty(result)?;
        write_atomic(&self.dir, "result.json", json.as_bytes())?;
        for (name, bytes) in files {
            write_atomic(&self.dir, name, bytes)?;
        }
        Ok(())
    }

    pub fn finish(&mut self) -> anyhow::Result<Option<PathBuf>> {
        match self.recorder.take() {
            Some(w) => Ok(Some(w.finish()?)),
            None => Ok(None),
        }
    }
}
