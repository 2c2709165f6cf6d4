//! Errors of calib-bag.
use std::path::PathBuf;

use crate::cdr::CdrError;

/// Everything that can go wrong reading or writing a bag. Variants name the file and the byte
/// offset where the problem was found.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// Operating-system error on a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Not an MCAP file.
    #[error("{path}: not an MCAP file (bad magic at offset {offset})")]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// Offset of the magic.
        offset: u64,
    },
    /// The file ends in the middle of a record.
    #[error("{path}: truncated at offset {offset}: record of {needed} bytes, only {available} left")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Offset of the record.
        offset: u64,
        /// Bytes the record claims.
        needed: u64,
        /// Bytes left in the file.
        available: u64,
    },
    /// A record whose content does not parse.
    #[error("{path}: corrupt {what} record at offset {offset}: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Record kind.
        what: &'static str,
        /// Offset of the record.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// Chunk CRC mismatch.
    #[error("{path}: chunk at offset {offset}: CRC failed (expected {expected:08X}, got {got:08X})")]
    ChunkCrc {
        /// The file.
        path: PathBuf,
        /// Offset of the chunk.
        offset: u64,
        /// CRC stored in the chunk.
        expected: u32,
        /// CRC computed.
        got: u32,
    },
    /// A chunk compressed with an unknown algorithm.
    #[error("{path}: chunk at offset {offset} uses unsupported compression {compression:?}")]
    Compression {
        /// The file.
        path: PathBuf,
        /// Offset of the chunk.
        offset: u64,
        /// The compression name.
        compression: String,
    },
    /// A rosbag2 folder without usable metadata.yaml or storage files.
    #[error("{path}: {reason}")]
    Layout {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// metadata.yaml that does not parse.
    #[error("{path}: invalid metadata.yaml: {source}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The parse error.
        #[source]
        source: serde_norway::Error,
    },
    /// A message whose bytes do not decode as its schema says.
    #[error("message on {topic} ({type_name}) at log time {log_time} ns: {source}")]
    Decode {
        /// Topic.
        topic: String,
        /// ROS type.
        type_name: String,
        /// Log time.
        log_time: u64,
        /// CDR error.
        #[source]
        source: CdrError,
    },
    /// A type this crate has no definition for (writing needs the schema text).
    #[error("unknown message type {0:?}: no .msg definition in calib-msgs")]
    UnknownType(String),
    /// Writing a topic that was not added first.
    #[error("topic {0:?} was not added to the writer")]
    UnknownTopic(String),
    /// A topic added twice with different types.
    #[error("topic {topic:?} already has type {existing}, cannot add it as {requested}")]
    TopicTypeConflict {
        /// Topic.
        topic: String,
        /// Type it has.
        existing: String,
        /// Type asked for.
        requested: String,
    },
    /// Encoding a message.
    #[error("encoding a {type_name} message: {source}")]
    Encode {
        /// ROS type.
        type_name: String,
        /// CDR error.
        #[source]
        source: CdrError,
    },
    /// Error from the mcap writer.
    #[error("{path}: MCAP writer: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: mcap::McapError,
    },
}
