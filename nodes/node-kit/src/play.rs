//! Replay a rosbag2 bag onto DDS with `/clock`, keeping each topic's recorded QoS.
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow};
use calib_bag::{BagReader, Qos, ReadOptions};
use calib_msgs::builtin_interfaces::Time;
use calib_msgs::rosgraph_msgs::Clock;
use ros2_client::{NodeName, NodeOptions, Publisher};

use crate::raw::{RawCdrBody, name, qos_profile, type_name};

/// How to play.
#[derive(Debug, Clone)]
pub struct PlayOptions {
    /// Times real time (2.0 = twice as fast).
    pub rate: f64,
    /// Start again at the end, until interrupted.
    pub loop_: bool,
    /// Skip this much of the bag's beginning, s.
    pub start_offset_s: f64,
    /// Only these topics (all when `None`).
    pub topics: Option<Vec<String>>,
    /// Publish `/clock` (rosgraph_msgs/Clock).
    pub clock: bool,
    /// `/clock` rate in bag time, Hz.
    pub clock_hz: f64,
    /// Wait this long for subscribers to match before publishing, s.
    pub wait_for_subscribers_s: f64,
    /// Node name of the player.
    pub node_name: String,
}

impl Default for PlayOptions {
    fn default() -> Self {
        PlayOptions {
            rate: 1.0,
            loop_: false,
            start_offset_s: 0.0,
            topics: None,
            clock: true,
            clock_hz: 100.0,
            wait_for_subscribers_s: 5.0,
            node_name: "calib_play".into(),
        }
    }
}

/// What was played.
#[derive(Debug, Clone, Default)]
pub struct PlayStats {
    /// Messages published per topic.
    pub published: BTreeMap<String, u64>,
    /// Messages skipped (not CDR little endian).
    pub skipped: u64,
    /// Loops completed.
    pub loops: u32,
    /// Wall time spent publishing.
    pub wall: Duration,
}

/// Play `path` onto DDS (a Context from the environment, see [`crate::make_context`]).
pub async fn play_bag(path: &Path, opts: PlayOptions) -> Result<PlayStats> {
    if !(opts.rate > 0.0 && opts.rate.is_finite()) {
        anyhow::bail!("--rate {} must be > 0", opts.rate);
    }
    let ctx = crate::make_context()?;
    let mut node = ctx
        .new_node(
            NodeName::new("/", &opts.node_name).map_err(|e| anyhow!("{e:?}"))?,
            NodeOptions::new().enable_rosout(false),
        )
        .map_err(|e| anyhow!("{e:?}"))?;
    let spinner = tokio::spawn(node.spinner().map_err(|e| anyhow!("{e:?}"))?.spin());
    let read_opts = || ReadOptions { topics: opts.topics.clone(), skip_crc: true, ..Default::default() };
    // First pass: channels and time span.
    let mut channels: BTreeMap<String, (String, Qos)> = BTreeMap::new();
    let mut t0 = u64::MAX;
    {
        let mut r = BagReader::open(path, read_opts())?;
        while let Some(m) = r.next() {
            let m = m?;
            t0 = t0.min(m.log_time);
            channels.entry(m.channel.topic.clone()).or_insert_with(|| {
                let qos = m.channel.metadata.get("offered_qos_profiles").and_then(|y| Qos::from_rosbag2_yaml(y));
                (m.channel.type_name.clone(), qos.unwrap_or(Qos::DEFAULT))
            });
        }
    }
    let mut pubs: BTreeMap<String, Publisher<RawCdrBody>> = BTreeMap::new();
    for (topic, (ty, qos)) in &channels {
        let t = node.create_topic(&name(topic)?, type_name(ty)?, &qos_profile(*qos)).map_err(|e| anyhow!("{e:?}"))?;
        pubs.insert(topic.clone(), node.create_publisher(&t, None).map_err(|e| anyhow!("{e:?}"))?);
        log::info!("play: {topic} [{ty}] {:?}/{:?} depth {}", qos.reliability, qos.durability, qos.depth);
    }
    let clock_pub = if opts.clock {
        let q = qos_profile(Qos { depth: 1, ..Qos::SENSOR });
        let t = node.create_topic(&name("/clock")?, type_name(<Clock as calib_msgs::RosMessage>::ROS_NAME)?, &q);
        let t = t.map_err(|e| anyhow!("{e:?}"))?;
        Some(node.create_publisher::<Clock>(&t, None).map_err(|e| anyhow!("{e:?}"))?)
    } else {
        None
    };
    let deadline = Instant::now() + Duration::from_secs_f64(opts.wait_for_subscribers_s.max(0.0));
    for p in pubs.values() {
        let left = deadline.saturating_duration_since(Instant::now());
        let _ = tokio::time::timeout(left, p.wait_for_subscription(&node)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut stats = PlayStats::default();
    let start_ns = t0.saturating_add((opts.start_offset_s.max(0.0) * 1e9) as u64);
    let clock_period_ns = (1e9 / opts.clock_hz.max(0.1)) as u64;
    let wall0 = Instant::now();
    loop {
        let mut r = BagReader::open(path, ReadOptions { start_ns: Some(start_ns), ..read_opts() })?;
        let loop_wall = Instant::now();
        let mut next_clock = 0u64;
        while let Some(m) = r.next() {
            let m = m?;
            let rel = m.log_time.saturating_sub(start_ns);
            let due = Duration::from_secs_f64(rel as f64 * 1e-9 / opts.rate);
            if let Some(d) = due.checked_sub(loop_wall.elapsed()) {
                tokio::time::sleep(d).await;
            }
            if let Some(c) = clock_pub.as_ref().filter(|_| m.log_time >= next_clock) {
                next_clock = m.log_time + clock_period_ns;
                let msg = Clock { clock: Time::from_nanos(m.log_time as i64) };
                let _ = c.async_publish(msg).await;
            }
            if m.data.len() < 4 || m.data[..2] != [0x00, 0x01] {
                stats.skipped += 1;
                continue;
            }
            if let Some(p) = pubs.get(&m.channel.topic) {
                p.async_publish(RawCdrBody(m.data[4..].to_vec())).await.map_err(|e| anyhow!("{e:?}"))?;
                *stats.published.entry(m.channel.topic.clone()).or_default() += 1;
            }
        }
        stats.loops += 1;
        if !opts.loop_ {
            break;
        }
    }
    stats.wall = wall0.elapsed();
    // Let reliable writers deliver their last samples.
    tokio::time::sleep(Duration::from_millis(500)).await;
    drop(pubs);
    drop(clock_pub);
    node.stop_spinner();
    let _ = spinner.await;
    Ok(stats)
}
