//! rosbag2 MCAP reading and writing for arbicalib, and the CDR codec.
//!
//! - [`BagReader`] reads a bare `.mcap` or a rosbag2 folder (`metadata.yaml` + files): chunked
//!   or not, zstd / lz4, messages in log-time order across files, a topic filter and a time
//!   window, without copying message bytes. Truncated or corrupt files give a [`BagError`]
//!   naming the file and offset, after every message before the damage was handed out.
//! - [`RawMessage::decode`] and [`AnyMessage::decode`] turn CDR (little or big endian) into
//!   calib-msgs types; unknown types are left to the caller to count.
//! - [`BagWriter`] writes rosbag2 MCAP atomically (temporary name, then rename).
//! - [`copy_messages`] copies a selection of a bag's messages, unchanged, into a new bag.
#![deny(missing_docs)]

mod any;
pub mod cdr;
mod copy;
mod error;
pub mod metadata;
mod reader;
mod writer;

pub use any::AnyMessage;
pub use copy::copy_messages;
pub use error::BagError;
pub use metadata::{BagMetadata, Durability, Qos, Reliability};
pub use reader::{BagReader, ChannelInfo, MAX_CHUNK_BYTES, RawMessage, ReadOptions, ReadStats};
pub use writer::{BagWriter, Compression, WriteOptions};
