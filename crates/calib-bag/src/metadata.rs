//! rosbag2 `metadata.yaml` (version 9, Jazzy) and the offered-QoS profiles of a topic.
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::BagError;

/// The whole `metadata.yaml`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    /// The one top-level key.
    pub rosbag2_bagfile_information: BagInfo,
}

/// `rosbag2_bagfile_information`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BagInfo {
    /// Metadata version (9 for Jazzy).
    pub version: u32,
    /// Storage plugin, `mcap`.
    pub storage_identifier: String,
    /// Duration of the bag.
    pub duration: Nanoseconds,
    /// First message time.
    pub starting_time: NanosecondsSinceEpoch,
    /// Total messages.
    pub message_count: u64,
    /// Per-topic metadata and counts.
    pub topics_with_message_count: Vec<TopicWithCount>,
    /// File-level compression (always empty here: MCAP compresses chunks).
    pub compression_format: String,
    /// Compression mode.
    pub compression_mode: String,
    /// Storage files, relative to the folder.
    pub relative_file_paths: Vec<String>,
    /// Per-file information.
    pub files: Vec<FileInfo>,
    /// Free key/values (we store ground truth of synthetic bags here).
    pub custom_data: Option<std::collections::BTreeMap<String, String>>,
    /// ROS distribution.
    pub ros_distro: String,
}

/// `{nanoseconds: N}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Nanoseconds {
    /// Nanoseconds.
    pub nanoseconds: u64,
}

/// `{nanoseconds_since_epoch: N}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct NanosecondsSinceEpoch {
    /// Nanoseconds since the epoch.
    pub nanoseconds_since_epoch: u64,
}

/// One entry of `topics_with_message_count`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicWithCount {
    /// The topic.
    pub topic_metadata: TopicMetadata,
    /// Messages on it.
    pub message_count: u64,
}

/// `topic_metadata`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TopicMetadata {
    /// Topic name.
    pub name: String,
    /// ROS type.
    #[serde(rename = "type")]
    pub type_name: String,
    /// `cdr`.
    pub serialization_format: String,
    /// Offered QoS: a list in version 9, a YAML string in older versions.
    pub offered_qos_profiles: serde_norway::Value,
    /// RIHS01 hash.
    pub type_description_hash: String,
}

/// One entry of `files`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FileInfo {
    /// Relative path.
    pub path: String,
    /// First message time.
    pub starting_time: NanosecondsSinceEpoch,
    /// Duration.
    pub duration: Nanoseconds,
    /// Messages in the file.
    pub message_count: u64,
}

impl BagMetadata {
    /// Parse a `metadata.yaml` file.
    pub fn load(path: &Path) -> Result<Self, BagError> {
        let text = std::fs::read_to_string(path).map_err(|source| BagError::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text).map_err(|source| BagError::Metadata { path: path.to_path_buf(), source })
    }
    /// Parse `metadata.yaml` text.
    pub fn parse(text: &str) -> Result<Self, serde_norway::Error> {
        serde_norway::from_str(text)
    }
    /// Serialize as YAML.
    pub fn to_yaml(&self) -> String {
        // Plain structs of strings and numbers: serialization cannot fail.
        serde_norway::to_string(self).unwrap_or_default()
    }
}

/// Reliability of a QoS profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    /// Reliable.
    Reliable,
    /// Best effort.
    BestEffort,
}

/// Durability of a QoS profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// Volatile.
    Volatile,
    /// Transient local (latched).
    TransientLocal,
}

/// A QoS profile as rosbag2 records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// Keep-last depth.
    pub depth: u32,
}

impl Qos {
    /// Sensor data: best effort, volatile, keep last 5.
    pub const SENSOR: Qos = Qos { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth: 5 };
    /// Default publisher: reliable, volatile, keep last 10.
    pub const DEFAULT: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 10 };
    /// Latched results and /tf_static: reliable, transient local, keep last 1.
    pub const LATCHED: Qos =
        Qos { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 1 };

    /// The rosbag2 v9 YAML of a one-element profile list (channel metadata
    /// `offered_qos_profiles`).
    pub fn to_rosbag2_yaml(&self) -> String {
        let rel = match self.reliability {
            Reliability::Reliable => "reliable",
            Reliability::BestEffort => "best_effort",
        };
        let dur = match self.durability {
            Durability::Volatile => "volatile",
            Durability::TransientLocal => "transient_local",
        };
        let inf = "\n    sec: 9223372036\n    nsec: 854775807";
        format!(
            "- history: keep_last\n  depth: {}\n  reliability: {rel}\n  durability: {dur}\n  deadline:{inf}\n  lifespan:{inf}\n  \
             liveliness: automatic\n  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false\n",
            self.depth
        )
    }

    /// Parse the first profile of an `offered_qos_profiles` value (string enums of v9 or the
    /// integer enums of older rosbag2). `None` when absent or unreadable.
    pub fn from_rosbag2_yaml(text: &str) -> Option<Qos> {
        let v: serde_norway::Value = serde_norway::from_str(text).ok()?;
        Self::from_value(&v)
    }

    /// Like [`Qos::from_rosbag2_yaml`], from an already parsed value (list or string).
    pub fn from_value(v: &serde_norway::Value) -> Option<Qos> {
        use serde_norway::Value;
        let first = match v {
            Value::String(s) => return Self::from_rosbag2_yaml(s),
            Value::Sequence(s) => s.first()?,
            _ => return None,
        };
        let get = |k: &str| first.get(k);
        let reliability = match get("reliability")? {
            Value::String(s) if s == "best_effort" => Reliability::BestEffort,
            Value::Number(n) if n.as_u64() == Some(2) => Reliability::BestEffort,
            _ => Reliability::Reliable,
        };
        let durability = match get("durability")? {
            Value::String(s) if s == "transient_local" => Durability::TransientLocal,
            Value::Number(n) if n.as_u64() == Some(1) => Durability::TransientLocal,
            _ => Durability::Volatile,
        };
        let depth = get("depth").and_then(|d| d.as_u64()).unwrap_or(10) as u32;
        Some(Qos { reliability, durability, depth: depth.max(1) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_yaml_round_trip() {
        for q in [Qos::SENSOR, Qos::DEFAULT, Qos::LATCHED] {
            assert_eq!(Qos::from_rosbag2_yaml(&q.to_rosbag2_yaml()), Some(q));
        }
        let old = "- history: 3\n  depth: 0\n  reliability: 2\n  durability: 1\n";
        let q = Qos::from_rosbag2_yaml(old).unwrap();
        assert_eq!(q.reliability, Reliability::BestEffort);
        assert_eq!(q.durability, Durability::TransientLocal);
    }

    #[test]
    fn parses_rosbags_metadata() {
        let text = "rosbag2_bagfile_information:\n  compression_format: ''\n  compression_mode: ''\n  custom_data: null\n  \
            duration:\n    nanoseconds: 5\n  files:\n  - duration:\n      nanoseconds: 5\n    message_count: 1\n    path: a.mcap\n    \
            starting_time:\n      nanoseconds_since_epoch: 1000\n  message_count: 1\n  relative_file_paths:\n  - a.mcap\n  \
            ros_distro: rosbags\n  starting_time:\n    nanoseconds_since_epoch: 1000\n  storage_identifier: mcap\n  \
            topics_with_message_count:\n  - message_count: 1\n    topic_metadata:\n      name: /imu\n      offered_qos_profiles: []\n      \
            serialization_format: cdr\n      type: sensor_msgs/msg/Imu\n      type_description_hash: RIHS01_x\n  version: 9\n";
        let m = BagMetadata::parse(text).unwrap();
        let i = &m.rosbag2_bagfile_information;
        assert_eq!(i.relative_file_paths, vec!["a.mcap"]);
        assert_eq!(i.topics_with_message_count[0].topic_metadata.type_name, "sensor_msgs/msg/Imu");
        assert_eq!(i.starting_time.nanoseconds_since_epoch, 1000);
    }
}
