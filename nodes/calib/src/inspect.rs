//! `calib inspect BAG`: what `ros2 bag info` prints, plus per-type decode failures.
use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use calib_bag::{AnyMessage, BagReader, ReadOptions};

#[derive(Default)]
struct TopicStats {
    type_name: String,
    encoding: String,
    count: u64,
    first: u64,
    last: u64,
    decode_failures: u64,
    first_failure: Option<String>,
    unknown_type: bool,
}

/// Everything `inspect` prints, computed by reading the whole bag.
pub struct Report {
    files: Vec<String>,
    size_bytes: u64,
    distro: String,
    topics: BTreeMap<String, TopicStats>,
    first: u64,
    last: u64,
    errors: Vec<String>,
    custom_data: Vec<(String, String)>,
}

pub fn collect(bag: &Path) -> anyhow::Result<Report> {
    let mut r = BagReader::open(bag, ReadOptions::default()).with_context(|| format!("opening {}", bag.display()))?;
    let files: Vec<String> = r.files().iter().map(|p| p.display().to_string()).collect();
    let size_bytes = r.files().iter().filter_map(|p| std::fs::metadata(p).ok()).map(|m| m.len()).sum();
    let bar = indicatif::ProgressBar::new(size_bytes);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} reading {bytes}/{total_bytes} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    let mut topics: BTreeMap<String, TopicStats> = BTreeMap::new();
    let (mut first, mut last) = (u64::MAX, 0u64);
    let mut errors = Vec::new();
    let mut bytes = 0u64;
    while let Some(m) = r.next() {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                errors.push(e.to_string());
                continue;
            }
        };
        bytes += m.data.len() as u64 + 31;
        if bytes > bar.position() + (1 << 22) {
            bar.set_position(bytes.min(size_bytes));
        }
        first = first.min(m.log_time);
        last = last.max(m.log_time);
        let t = topics.entry(m.channel.topic.clone()).or_default();
        if t.count == 0 {
            t.type_name = m.channel.type_name.clone();
            t.encoding = m.channel.message_encoding.clone();
            t.first = m.log_time;
        }
        t.count += 1;
        t.last = m.log_time;
        match AnyMessage::decode(&m) {
            Ok(Some(_)) => {}
            Ok(None) => t.unknown_type = true,
            Err(e) => {
                t.decode_failures += 1;
                if t.first_failure.is_none() {
                    t.first_failure = Some(e.to_string());
                }
            }
        }
    }
    bar.finish_and_clear();
    // Topics that exist but carried no message.
    for c in r.channels() {
        topics.entry(c.topic.clone()).or_insert_with(|| TopicStats {
            type_name: c.type_name.clone(),
            encoding: c.message_encoding.clone(),
            ..Default::default()
        });
    }
    let distro = r
        .folder_metadata()
        .map(|m| m.rosbag2_bagfile_information.ros_distro.clone())
        .or_else(|| {
            r.mcap_metadata().iter().find(|(n, _)| n == "rosbag2").and_then(|(_, m)| m.get("ROS_DISTRO").cloned())
        })
        .unwrap_or_default();
    let mut custom_data: Vec<(String, String)> = r
        .folder_metadata()
        .and_then(|m| m.rosbag2_bagfile_information.custom_data.clone())
        .map(|m| m.into_iter().collect())
        .unwrap_or_default();
    if custom_data.is_empty()
        && let Some((_, m)) = r.mcap_metadata().iter().find(|(n, _)| n == "rosbag2")
        && let Some(y) = m.get("serialized_metadata")
        && let Ok(md) = calib_bag::BagMetadata::parse(y)
    {
        custom_data = md.rosbag2_bagfile_information.custom_data.unwrap_or_default().into_iter().collect();
    }
    Ok(Report { files, size_bytes, distro, topics, first, last, errors, custom_data })
}

pub fn run(bag: &Path) -> anyhow::Result<()> {
    let rep = collect(bag)?;
    print!("{}", render(&rep));
    if !rep.errors.is_empty() {
        anyhow::bail!("{} could not be read to its end: {}", bag.display(), rep.errors.join("; "));
    }
    Ok(())
}

fn render(rep: &Report) -> String {
    let mut s = String::new();
    let total: u64 = rep.topics.values().map(|t| t.count).sum();
    let (start, end) = if total == 0 { (0, 0) } else { (rep.first, rep.last) };
    s += &format!("Files:             {}\n", rep.files.join("\n                   "));
    s += &format!("Bag size:          {}\n", human_size(rep.size_bytes));
    s += "Storage id:        mcap\n";
    if !rep.distro.is_empty() {
        s += &format!("ROS Distro:        {}\n", rep.distro);
    }
    s += &format!("Duration:          {}.{:09}s\n", (end - start) / 1_000_000_000, (end - start) % 1_000_000_000);
    s += &format!("Start:             {}\n", format_time(start));
    s += &format!("End:               {}\n", format_time(end));
    s += &format!("Messages:          {total}\n");
    let mut first = true;
    for (name, t) in &rep.topics {
        let rate = if t.count > 1 && t.last > t.first {
            format!("{:.2} Hz", (t.count - 1) as f64 / ((t.last - t.first) as f64 * 1e-9))
        } else {
            "-".into()
        };
        s += if first { "Topic information: " } else { "                   " };
        first = false;
        s += &format!(
            "Topic: {name} | Type: {} | Count: {} | Serialization Format: {} | Rate: {rate}\n",
            t.type_name, t.count, t.encoding
        );
    }
    let mut failures = String::new();
    for (name, t) in &rep.topics {
        if t.decode_failures > 0 {
            failures += &format!(
                "  {name} ({}): {} of {} failed, first: {}\n",
                t.type_name,
                t.decode_failures,
                t.count,
                t.first_failure.as_deref().unwrap_or("")
            );
        }
        if t.unknown_type && t.count > 0 {
            failures += &format!("  {name} ({}): type unknown to calib-msgs, {} not decoded\n", t.type_name, t.count);
        }
    }
    s += "Decode failures:   ";
    s += if failures.is_empty() { "none\n" } else { "\n" };
    s += &failures;
    for (k, v) in &rep.custom_data {
        let v = if v.len() > 200 {
            format!("{}... ({} bytes)", &v[..v.floor_char_boundary(200)], v.len())
        } else {
            v.clone()
        };
        s += &format!("Custom data:       {k} = {v}\n");
    }
    for e in &rep.errors {
        s += &format!("Read error:        {e}\n");
    }
    s
}

fn human_size(b: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 { format!("{b} B") } else { format!("{v:.1} {}", units[u]) }
}

/// `Mon dd yyyy hh:mm:ss.nnnnnnnnn (sec.nsec)` in UTC, as `ros2 bag info` prints it.
fn format_time(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let nanos = ns % 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    const MONTHS: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];
    format!(
        "{} {:02} {y} {:02}:{:02}:{:02}.{nanos:09} ({secs}.{nanos:09})",
        MONTHS[(m - 1) as usize],
        d,
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_436), (2025, 12, 14)); // `date -u -d @$((20436*86400))`
        assert_eq!(format_time(1_765_000_000_000_000_001), "Dec 06 2025 05:46:40.000000001 (1765000000.000000001)");
    }

    #[test]
    fn sizes() {
        assert_eq!(human_size(12), "12 B");
        assert_eq!(human_size(3 << 20), "3.0 MiB");
    }
}
