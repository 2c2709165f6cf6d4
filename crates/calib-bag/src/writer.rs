//! Writing rosbag2 MCAP that rosbag2, Python `rosbags` and `mcap_ros2` read without warnings:
//! header profile `ros2`, schemas `pkg/msg/Type` in `ros2msg` encoding with their dependencies,
//! channels `cdr` with `offered_qos_profiles` and `topic_type_hash`, the `rosbag2` metadata
//! record, and `metadata.yaml` when writing a folder. Everything is written under a temporary
//! name and renamed into place by [`BagWriter::finish`]: a reader never sees half a bag, and a
//! writer dropped without `finish` leaves nothing behind.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use calib_msgs::RosMessage;
use serde::Serialize;

use crate::error::BagError;
use crate::metadata::{
    BagInfo, BagMetadata, FileInfo, Nanoseconds, NanosecondsSinceEpoch, Qos, TopicMetadata, TopicWithCount,
};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// No compression (fastest to write and read).
    None,
    /// zstd (rosbag2's choice).
    Zstd,
    /// lz4.
    Lz4,
}

/// How to write.
#[derive(Debug, Clone)]
pub struct WriteOptions {
    /// Chunk compression.
    pub compression: Compression,
    /// Target uncompressed chunk size, bytes (default 768 KiB, as rosbag2: a crash loses at most
    /// one chunk).
    pub chunk_size: u64,
    /// Write a rosbag2 folder (`<path>/<name>.mcap` + `metadata.yaml`) instead of a bare file.
    /// By default a path ending in `.mcap` is a bare file and anything else a folder.
    pub folder: Option<bool>,
    /// Replace an existing bag at the path.
    pub overwrite: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions { compression: Compression::Zstd, chunk_size: 768 << 10, folder: None, overwrite: true }
    }
}

struct Topic {
    channel_id: u16,
    type_name: String,
    type_hash: String,
    qos: Qos,
    count: u64,
    sequence: u32,
}

/// Writes one rosbag2 MCAP bag.
pub struct BagWriter {
    w: Option<mcap::Writer<BufWriter<File>>>,
    topics: BTreeMap<String, Topic>,
    schemas: BTreeMap<String, u16>,
    final_path: PathBuf,
    tmp_path: PathBuf,
    folder: bool,
    file_name: String,
    t_min: u64,
    t_max: u64,
    custom_data: BTreeMap<String, String>,
    scratch: Vec<u8>,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter").field("path", &self.final_path).finish()
    }
}

impl BagWriter {
    /// Start a bag at `path` (a `.mcap` file, or a folder; see [`WriteOptions::folder`]).
    pub fn create(path: impl AsRef<Path>, options: WriteOptions) -> Result<Self, BagError> {
        let final_path = path.as_ref().to_path_buf();
        let folder = options.folder.unwrap_or_else(|| final_path.extension().is_none_or(|e| e != "mcap"));
        if final_path.exists() && !options.overwrite {
            return Err(BagError::Layout { path: final_path, reason: "already exists".into() });
        }
        let name = final_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| BagError::Layout { path: final_path.clone(), reason: "path has no file name".into() })?;
        let parent = match final_path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let io = |p: &Path| {
            let p = p.to_path_buf();
            move |source| BagError::Io { path: p, source }
        };
        std::fs::create_dir_all(&parent).map_err(io(&parent))?;
        let tmp_path = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        let (file_path, file_name) = if folder {
            if tmp_path.exists() {
                std::fs::remove_dir_all(&tmp_path).map_err(io(&tmp_path))?;
            }
            std::fs::create_dir_all(&tmp_path).map_err(io(&tmp_path))?;
            let stem = name.trim_end_matches(".mcap");
            let file_name = format!("{stem}_0.mcap");
            (tmp_path.join(&file_name), file_name)
        } else {
            (tmp_path.clone(), name.clone())
        };
        let file = File::create(&file_path).map_err(io(&file_path))?;
        let compression = match options.compression {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
        };
        let w = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("arbicalib calib-bag ", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .chunk_size(Some(options.chunk_size))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| BagError::Mcap { path: file_path.clone(), source })?;
        Ok(BagWriter {
            w: Some(w),
            topics: BTreeMap::new(),
            schemas: BTreeMap::new(),
            final_path,
            tmp_path,
            folder,
            file_name,
            t_min: u64::MAX,
            t_max: 0,
            custom_data: BTreeMap::new(),
            scratch: Vec::with_capacity(1024),
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> BagError {
        BagError::Mcap { path: self.final_path.clone(), source }
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, BagError> {
        let path = self.final_path.clone();
        self.w.as_mut().ok_or(BagError::Layout { path, reason: "writer already finished".into() })
    }

    /// Declare a topic with its ROS type (which must be known to calib-msgs) and offered QoS.
    /// Adding the same topic again with the same type is a no-op.
    pub fn add_topic(&mut self, topic: &str, type_name: &str, qos: Qos) -> Result<(), BagError> {
        let info = calib_msgs::type_info(type_name).ok_or_else(|| BagError::UnknownType(type_name.to_string()))?;
        let schema = calib_msgs::schema_text(info.name).ok_or_else(|| BagError::UnknownType(type_name.to_string()))?;
        self.add_topic_with_schema(topic, info.name, "ros2msg", schema.as_bytes(), info.type_hash, qos)
    }

    /// Declare a topic with an explicit schema (used to copy topics of unknown types from
    /// another bag unchanged).
    pub fn add_topic_with_schema(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_encoding: &str,
        schema: &[u8],
        type_hash: &str,
        qos: Qos,
    ) -> Result<(), BagError> {
        if let Some(t) = self.topics.get(topic) {
            if t.type_name == type_name {
                return Ok(());
            }
            return Err(BagError::TopicTypeConflict {
                topic: topic.to_string(),
                existing: t.type_name.clone(),
                requested: type_name.to_string(),
            });
        }
        let schema_id = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let r = self.writer()?.add_schema(type_name, schema_encoding, schema);
                let id = r.map_err(|e| self.mcap_err(e))?;
                self.schemas.insert(type_name.to_string(), id);
                id
            }
        };
        let mut md = BTreeMap::new();
        md.insert("offered_qos_profiles".to_string(), qos.to_rosbag2_yaml());
        if !type_hash.is_empty() {
            md.insert("topic_type_hash".to_string(), type_hash.to_string());
        }
        let r = self.writer()?.add_channel(schema_id, topic, "cdr", &md);
        let channel_id = r.map_err(|e| self.mcap_err(e))?;
        self.topics.insert(
            topic.to_string(),
            Topic {
                channel_id,
                type_name: type_name.to_string(),
                type_hash: type_hash.to_string(),
                qos,
                count: 0,
                sequence: 0,
            },
        );
        Ok(())
    }

    /// Serialize and write a message; the topic is added with [`Qos::DEFAULT`] if it is new.
    pub fn write<T: Serialize + RosMessage>(&mut self, topic: &str, log_time_ns: u64, msg: &T) -> Result<(), BagError> {
        if !self.topics.contains_key(topic) {
            self.add_topic(topic, T::ROS_NAME, Qos::DEFAULT)?;
        }
        let mut scratch = std::mem::take(&mut self.scratch);
        let r = crate::cdr::encode_into(msg, &mut scratch)
            .map_err(|source| BagError::Encode { type_name: T::ROS_NAME.to_string(), source })
            .and_then(|()| self.write_raw(topic, log_time_ns, log_time_ns, &scratch));
        self.scratch = scratch;
        r
    }

    /// Write an already serialized message (CDR with its encapsulation header).
    pub fn write_raw(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        let t = self.topics.get_mut(topic).ok_or_else(|| BagError::UnknownTopic(topic.to_string()))?;
        t.count += 1;
        t.sequence = t.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: t.channel_id,
            sequence: t.sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.t_min = self.t_min.min(log_time_ns);
        self.t_max = self.t_max.max(log_time_ns);
        let r = self.writer()?.write_to_known_channel(&header, data);
        r.map_err(|e| self.mcap_err(e))
    }

    /// A key/value for `metadata.yaml`'s `custom_data` (and the rosbag2 metadata record).
    pub fn set_custom_data(&mut self, key: &str, value: &str) {
        self.custom_data.insert(key.to_string(), value.to_string());
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.topics.values().map(|t| t.count).sum()
    }

    fn metadata(&self) -> BagMetadata {
        let total = self.message_count();
        let (start, dur) = if total == 0 { (0, 0) } else { (self.t_min, self.t_max - self.t_min) };
        BagMetadata {
            rosbag2_bagfile_information: BagInfo {
                version: 9,
                storage_identifier: "mcap".into(),
                duration: Nanoseconds { nanoseconds: dur },
                starting_time: NanosecondsSinceEpoch { nanoseconds_since_epoch: start },
                message_count: total,
                topics_with_message_count: self
                    .topics
                    .iter()
                    .map(|(name, t)| TopicWithCount {
                        topic_metadata: TopicMetadata {
                            name: name.clone(),
                            type_name: t.type_name.clone(),
                            serialization_format: "cdr".into(),
                            offered_qos_profiles: serde_norway::from_str(&t.qos.to_rosbag2_yaml())
                                .unwrap_or(serde_norway::Value::Null),
                            type_description_hash: t.type_hash.clone(),
                        },
                        message_count: t.count,
                    })
                    .collect(),
                compression_format: String::new(),
                compression_mode: String::new(),
                relative_file_paths: vec![self.file_name.clone()],
                files: vec![FileInfo {
                    path: self.file_name.clone(),
                    starting_time: NanosecondsSinceEpoch { nanoseconds_since_epoch: start },
                    duration: Nanoseconds { nanoseconds: dur },
                    message_count: total,
                }],
                custom_data: if self.custom_data.is_empty() { None } else { Some(self.custom_data.clone()) },
                ros_distro: "jazzy".into(),
            },
        }
    }

    /// Write the summary and metadata, and move the bag into place. Returns its path.
    pub fn finish(mut self) -> Result<PathBuf, BagError> {
        let md = self.metadata();
        let yaml = md.to_yaml();
        let mut rec = BTreeMap::new();
        rec.insert("serialized_metadata".to_string(), yaml.clone());
        rec.insert("ROS_DISTRO".to_string(), "jazzy".to_string());
        let mut w = self
            .w
            .take()
            .ok_or(BagError::Layout { path: self.final_path.clone(), reason: "writer already finished".into() })?;
        let metadata = mcap::records::Metadata { name: "rosbag2".into(), metadata: rec };
        w.write_metadata(&metadata).map_err(|e| self.mcap_err(e))?;
        w.finish().map_err(|e| self.mcap_err(e))?;
        let buf = w.into_inner();
        let file =
            buf.into_inner().map_err(|e| BagError::Io { path: self.tmp_path.clone(), source: e.into_error() })?;
        file.sync_all().map_err(|source| BagError::Io { path: self.tmp_path.clone(), source })?;
        drop(file);
        if self.folder {
            let yaml_path = self.tmp_path.join("metadata.yaml");
            std::fs::write(&yaml_path, yaml).map_err(|source| BagError::Io { path: yaml_path.clone(), source })?;
            if self.final_path.exists() {
                remove_any(&self.final_path)?;
            }
        } else if self.final_path.is_dir() {
            remove_any(&self.final_path)?;
        }
        std::fs::rename(&self.tmp_path, &self.final_path)
            .map_err(|source| BagError::Io { path: self.final_path.clone(), source })?;
        Ok(self.final_path.clone())
    }
}

fn remove_any(p: &Path) -> Result<(), BagError> {
    let r = if p.is_dir() { std::fs::remove_dir_all(p) } else { std::fs::remove_file(p) };
    r.map_err(|source| BagError::Io { path: p.to_path_buf(), source })
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.w.take().is_some() {
            // Not finished: leave nothing half-written behind.
            let _ = remove_any(&self.tmp_path);
        }
    }
}
