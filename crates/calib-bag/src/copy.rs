//! Copying a selection of a bag's messages, unchanged, into a new bag.

use std::collections::BTreeMap;
use std::path::Path;

use crate::{BagError, BagReader, BagWriter, Qos, RawMessage, ReadOptions, WriteOptions};

/// Copies the messages of `src` for which `keep(message, index)` holds into a new bag at `dst`
/// (written atomically, see [`BagWriter`]); `index` counts the messages of the message's topic
/// so far, from 0. Each copied topic keeps its type, schema, type hash and offered QoS (a QoS
/// the reader cannot parse becomes [`Qos::SENSOR`]); the bytes and both time stamps are copied
/// as they are. Returns the number of messages copied.
///
/// E.g. scene `k` of a bag that records one message per topic and scene:
/// `copy_messages(src, dst, |_, i| i == k)`.
pub fn copy_messages(
    src: &Path,
    dst: &Path,
    mut keep: impl FnMut(&RawMessage<'_>, usize) -> bool,
) -> Result<usize, BagError> {
    let mut r = BagReader::open(src, ReadOptions::default())?;
    let mut w = BagWriter::create(dst, WriteOptions::default())?;
    let mut seen = BTreeMap::<String, usize>::new();
    let mut copied = 0;
    while let Some(m) = r.next() {
        let m = m?;
        let n = seen.entry(m.channel.topic.clone()).or_default();
        let index = *n;
        *n += 1;
        if !keep(&m, index) {
            continue;
        }
        let c = m.channel;
        let qos = c.metadata.get("offered_qos_profiles").and_then(|q| Qos::from_rosbag2_yaml(q)).unwrap_or(Qos::SENSOR);
        let hash = c.metadata.get("topic_type_hash").map_or("", String::as_str);
        w.add_topic_with_schema(&c.topic, &c.type_name, &c.schema_encoding, &c.schema, hash, qos)?;
        w.write_raw(&c.topic, m.log_time, m.publish_time, m.data)?;
        copied += 1;
    }
    w.finish()?;
    Ok(copied)
}
