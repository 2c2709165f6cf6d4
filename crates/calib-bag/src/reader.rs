//! Reading rosbag2 MCAP: a bare `.mcap` or a rosbag2 folder (`metadata.yaml` + `.mcap` files).
//!
//! The reader scans each file's data section record by record, so it needs no summary section
//! and reads files that were cut short (a crashed recorder) up to the last complete chunk, then
//! reports where the file ends. Chunks are decompressed (zstd, lz4) into a reused buffer and
//! messages are handed out as slices of that buffer: a message's bytes are never copied.
//! Within a chunk messages are sorted by log time; several files are merged by log time.
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::error::BagError;
use crate::metadata::BagMetadata;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Chunks larger than this (uncompressed) are refused as corrupt: no real recorder writes them,
/// and trusting a corrupt size would allocate without bound.
pub const MAX_CHUNK_BYTES: u64 = 1 << 31;
/// Largest ratio of uncompressed to compressed size accepted for lz4 chunks (lz4's own bound
/// is 255; the slack covers frame headers).
const LZ4_MAX_RATIO: u64 = 256;
/// Largest ratio accepted for a zstd chunk whose frame does not declare its size.
const ZSTD_UNDECLARED_MAX_RATIO: u64 = 1024;
/// Largest decompressed size of one message of a `compression_mode: message` bag.
const MAX_MESSAGE_BYTES: u64 = 1 << 30;

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0C;
    pub const DATA_END: u8 = 0x0F;
}

/// What to read.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Only these topics (all when `None`).
    pub topics: Option<Vec<String>>,
    /// Only messages with log time >= this, ns.
    pub start_ns: Option<u64>,
    /// Only messages with log time < this, ns.
    pub end_ns: Option<u64>,
    /// Skip the chunk CRC check (on by default: it catches flipped bytes).
    pub skip_crc: bool,
}

impl ReadOptions {
    fn wants_topic(&self, topic: &str) -> bool {
        self.topics.as_ref().is_none_or(|t| t.iter().any(|x| x == topic))
    }
    fn wants_time(&self, t: u64) -> bool {
        self.start_ns.is_none_or(|s| t >= s) && self.end_ns.is_none_or(|e| t < e)
    }
    fn wants_range(&self, start: u64, end: u64) -> bool {
        self.start_ns.is_none_or(|s| end >= s) && self.end_ns.is_none_or(|e| start < e)
    }
}

/// A channel (topic) of the bag.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name: the ROS type, `pkg/msg/Type`.
    pub type_name: String,
    /// Schema encoding (`ros2msg` for rosbag2).
    pub schema_encoding: String,
    /// Schema text.
    pub schema: Vec<u8>,
    /// Message encoding (`cdr` for rosbag2).
    pub message_encoding: String,
    /// Channel metadata (rosbag2: `offered_qos_profiles`, `topic_type_hash`).
    pub metadata: BTreeMap<String, String>,
}

/// One message, borrowed from the reader's buffer until the next call.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    /// Its channel.
    pub channel: &'a ChannelInfo,
    /// Sequence number as recorded.
    pub sequence: u32,
    /// Log (receive) time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Serialized message (for `cdr`: encapsulation header + body).
    pub data: &'a [u8],
}

impl<'a> RawMessage<'a> {
    /// Decode the CDR payload into `T` (which may borrow from the payload).
    pub fn decode<T: serde::Deserialize<'a>>(&self) -> Result<T, BagError> {
        // Exact: a payload longer than its type (more than the 3 bytes of padding rmw may add)
        // means the schema does not match the data.
        crate::cdr::decode_exact(self.data).map_err(|source| BagError::Decode {
            topic: self.channel.topic.clone(),
            type_name: self.channel.type_name.clone(),
            log_time: self.log_time,
            source,
        })
    }
}

/// Counts kept while reading.
#[derive(Debug, Clone, Default)]
pub struct ReadStats {
    /// Messages handed out.
    pub messages: u64,
    /// Chunks decompressed.
    pub chunks_read: u64,
    /// Chunks skipped whole by the time window.
    pub chunks_skipped: u64,
    /// Messages that referred to a channel never defined (skipped).
    pub unknown_channel_messages: u64,
    /// Errors met (files that could not be read to their end).
    pub errors: u64,
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    log_time: u64,
    publish_time: u64,
    sequence: u32,
    channel: u32,
    start: usize,
    end: usize,
}

struct FileCursor {
    path: PathBuf,
    file: BufReader<File>,
    file_len: u64,
    offset: u64,
    /// Per-file channel id -> index into `BagReader::channels`; `u32::MAX` = filtered out.
    channel_map: HashMap<u16, u32>,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    raw: Vec<u8>,
    buf: Vec<u8>,
    entries: Vec<Entry>,
    pos: usize,
    done: bool,
    profile: String,
    /// Channels parsed but not yet entered in the shared table.
    pending: Vec<(u16, ChannelInfo)>,
    /// Messages of undefined channels met in the current batch.
    unknown_in_batch: u64,
    /// Payloads are zstd frames (rosbag2 `compression_mode: message`).
    message_compressed: bool,
    /// Decompressed payload of the message last handed out (message compression only).
    msg_buf: Vec<u8>,
}

/// Reads messages from a rosbag2 MCAP bag in log-time order.
pub struct BagReader {
    files: Vec<FileCursor>,
    channels: Vec<ChannelInfo>,
    options: ReadOptions,
    metadata: Option<BagMetadata>,
    mcap_metadata: Vec<(String, BTreeMap<String, String>)>,
    stats: ReadStats,
    path: PathBuf,
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

impl std::fmt::Debug for BagReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagReader").field("path", &self.path).field("stats", &self.stats).finish()
    }
}

impl BagReader {
    /// Open a bare `.mcap` file or a rosbag2 folder.
    pub fn open(path: impl AsRef<Path>, options: ReadOptions) -> Result<Self, BagError> {
        let path = path.as_ref().to_path_buf();
        let (files, metadata) = resolve_files(&path)?;
        let (format, mode) = metadata
            .as_ref()
            .map(|m| {
                let i = &m.rosbag2_bagfile_information;
                (i.compression_format.to_ascii_lowercase(), i.compression_mode.to_ascii_lowercase())
            })
            .unwrap_or_default();
        if !format.is_empty() && format != "zstd" {
            return Err(BagError::Layout {
                path,
                reason: format!("compression_format {format:?} is not supported (only zstd)"),
            });
        }
        let mut cursors = Vec::with_capacity(files.len());
        for f in files {
            let file_compressed = mode == "file" || f.extension().is_some_and(|e| e == "zstd");
            let mut c = FileCursor::open(f, file_compressed)?;
            c.message_compressed = mode == "message";
            cursors.push(c);
        }
        Ok(BagReader {
            files: cursors,
            channels: Vec::new(),
            options,
            metadata,
            mcap_metadata: Vec::new(),
            stats: ReadStats::default(),
            path,
            zstd: None,
        })
    }

    /// The path given to [`BagReader::open`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Storage files of the bag, in the order they were listed.
    pub fn files(&self) -> Vec<&Path> {
        self.files.iter().map(|f| f.path.as_path()).collect()
    }

    /// The folder's `metadata.yaml`, when the bag is a rosbag2 folder that has one.
    pub fn folder_metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// MCAP Metadata records met so far (name, key/values), e.g. `rosbag2`.
    pub fn mcap_metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.mcap_metadata
    }

    /// Channels met so far (every channel of the bag once it has been read to the end).
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    /// Counters.
    pub fn stats(&self) -> &ReadStats {
        &self.stats
    }

    /// MCAP header profiles of the files (rosbag2 writes `ros2`).
    pub fn profiles(&self) -> Vec<&str> {
        self.files.iter().map(|f| f.profile.as_str()).collect()
    }

    /// The next message in log-time order, `None` at the end. An error ends the file it
    /// happened in (after every message before it was handed out); other files go on.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Result<RawMessage<'_>, BagError>> {
        for i in 0..self.files.len() {
            while !self.files[i].done && self.files[i].pos >= self.files[i].entries.len() {
                if let Err(e) = self.load_batch(i) {
                    self.files[i].done = true;
                    self.stats.errors += 1;
                    return Some(Err(e));
                }
            }
        }
        let mut best: Option<(usize, u64)> = None;
        for (i, f) in self.files.iter().enumerate() {
            if let Some(e) = f.entries.get(f.pos)
                && best.is_none_or(|(_, t)| e.log_time < t)
            {
                best = Some((i, e.log_time));
            }
        }
        let (i, _) = best?;
        let f = &mut self.files[i];
        let e = f.entries[f.pos];
        f.pos += 1;
        self.stats.messages += 1;
        if f.message_compressed {
            // rosbag2 `compression_mode: message`: every payload is its own zstd frame.
            f.msg_buf.clear();
            let dec = zstd::stream::read::Decoder::new(&f.buf[e.start..e.end])
                .and_then(|d| d.take(MAX_MESSAGE_BYTES).read_to_end(&mut f.msg_buf));
            if let Err(err) = dec {
                self.stats.errors += 1;
                return Some(Err(corrupt(
                    &f.path,
                    "message",
                    0,
                    format!("zstd message payload at log time {}: {err}", e.log_time),
                )));
            }
        }
        let f = &self.files[i];
        let data = if f.message_compressed { &f.msg_buf[..] } else { &f.buf[e.start..e.end] };
        Some(Ok(RawMessage {
            channel: &self.channels[e.channel as usize],
            sequence: e.sequence,
            log_time: e.log_time,
            publish_time: e.publish_time,
            data,
        }))
    }

    /// Read everything, calling `f` for each message; stops at the first error.
    pub fn for_each(&mut self, mut f: impl FnMut(RawMessage<'_>) -> Result<(), BagError>) -> Result<(), BagError> {
        while let Some(m) = self.next() {
            f(m?)?;
        }
        Ok(())
    }

    /// Fill file `i`'s entries from its next records.
    fn load_batch(&mut self, i: usize) -> Result<(), BagError> {
        let f = &mut self.files[i];
        f.entries.clear();
        f.pos = 0;
        loop {
            if f.offset >= f.file_len {
                // A file without DataEnd/Footer: report it, the data before is already out.
                f.done = true;
                return Err(BagError::Truncated { path: f.path.clone(), offset: f.offset, needed: 9, available: 0 });
            }
            let rec_offset = f.offset;
            let mut head = [0u8; 9];
            f.read_exact_at_cursor(&mut head, 9)?;
            let opcode = head[0];
            let len = u64::from_le_bytes([head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8]]);
            let available = f.file_len - f.offset;
            if len > available {
                f.done = true;
                return Err(BagError::Truncated { path: f.path.clone(), offset: rec_offset, needed: len, available });
            }
            match opcode {
                op::CHUNK => {
                    let loaded = load_chunk(f, &mut self.channels, &self.options, &mut self.zstd, rec_offset, len);
                    self.stats.unknown_channel_messages += std::mem::take(&mut f.unknown_in_batch);
                    let loaded = loaded?;
                    if loaded {
                        self.stats.chunks_read += 1;
                    } else {
                        self.stats.chunks_skipped += 1;
                    }
                    if f.entries.is_empty() {
                        continue;
                    }
                    return Ok(());
                }
                op::MESSAGE => {
                    // Unchunked file: every message is its own batch.
                    let n = to_usize(len);
                    f.read_body(n)?;
                    let body = &f.raw[..n];
                    let Some(mut e) = parse_message(body, 0) else {
                        return Err(corrupt(&f.path, "message", rec_offset, "shorter than its header"));
                    };
                    match channel_index(f, e.channel as u16) {
                        ChannelLookup::Unknown => self.stats.unknown_channel_messages += 1,
                        ChannelLookup::Filtered => {}
                        ChannelLookup::Index(c) if self.options.wants_time(e.log_time) => {
                            e.channel = c;
                            std::mem::swap(&mut f.raw, &mut f.buf);
                            f.entries.push(e);
                            return Ok(());
                        }
                        ChannelLookup::Index(_) => {}
                    }
                }
                op::SCHEMA | op::CHANNEL | op::METADATA | op::HEADER => {
                    let n = to_usize(len);
                    f.read_body(n)?;
                    let raw = std::mem::take(&mut f.raw);
                    let r = handle_meta_record(f, &mut self.mcap_metadata, opcode, &raw[..n], rec_offset);
                    f.raw = raw;
                    r?;
                    f.register_pending(&mut self.channels, &self.options);
                }
                op::DATA_END | op::FOOTER => {
                    f.done = true;
                    return Ok(());
                }
                _ => f.skip(len)?,
            }
        }
    }
}

enum ChannelLookup {
    Index(u32),
    Filtered,
    Unknown,
}

fn channel_index(f: &FileCursor, id: u16) -> ChannelLookup {
    match f.channel_map.get(&id) {
        Some(&u32::MAX) => ChannelLookup::Filtered,
        Some(&c) => ChannelLookup::Index(c),
        None => ChannelLookup::Unknown,
    }
}

fn to_usize(n: u64) -> usize {
    usize::try_from(n).unwrap_or(usize::MAX)
}

fn corrupt(path: &Path, what: &'static str, offset: u64, reason: impl Into<String>) -> BagError {
    BagError::Corrupt { path: path.to_path_buf(), what, offset, reason: reason.into() }
}

fn parse_message(body: &[u8], base: usize) -> Option<Entry> {
    if body.len() < 22 {
        return None;
    }
    let channel = u16::from_le_bytes([body[0], body[1]]) as u32;
    let sequence = u32::from_le_bytes(body[2..6].try_into().ok()?);
    let log_time = u64::from_le_bytes(body[6..14].try_into().ok()?);
    let publish_time = u64::from_le_bytes(body[14..22].try_into().ok()?);
    Some(Entry { log_time, publish_time, sequence, channel, start: base + 22, end: base + body.len() })
}

/// Little-endian cursor over a record body, for the small records parsed by hand.
struct Fields<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len())?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Some(s)
    }
    fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.take(2)?.try_into().ok()?))
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.take(n)?.to_vec()).ok()
    }
    fn bytes32(&mut self) -> Option<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    fn map(&mut self) -> Option<BTreeMap<String, String>> {
        let n = self.u32()? as usize;
        let inner = self.take(n)?;
        let mut sub = Fields { b: inner, pos: 0 };
        let mut m = BTreeMap::new();
        while sub.pos < inner.len() {
            let k = sub.string()?;
            let v = sub.string()?;
            m.insert(k, v);
        }
        Some(m)
    }
}

fn handle_meta_record(
    f: &mut FileCursor,
    mcap_metadata: &mut Vec<(String, BTreeMap<String, String>)>,
    opcode: u8,
    body: &[u8],
    offset: u64,
) -> Result<(), BagError> {
    let mut r = Fields { b: body, pos: 0 };
    match opcode {
        op::HEADER => {
            f.profile = r.string().ok_or_else(|| corrupt(&f.path, "header", offset, "bad profile string"))?;
        }
        op::SCHEMA => {
            let parsed = (|| Some((r.u16()?, r.string()?, r.string()?, r.bytes32()?.to_vec())))();
            let (id, name, enc, data) =
                parsed.ok_or_else(|| corrupt(&f.path, "schema", offset, "fields run past the record"))?;
            f.schemas.insert(id, (name, enc, data));
        }
        op::CHANNEL => {
            let parsed = (|| Some((r.u16()?, r.u16()?, r.string()?, r.string()?, r.map()?)))();
            let (id, schema_id, topic, message_encoding, metadata) =
                parsed.ok_or_else(|| corrupt(&f.path, "channel", offset, "fields run past the record"))?;
            let (type_name, schema_encoding, schema) = match f.schemas.get(&schema_id) {
                Some((n, e, d)) => (n.clone(), e.clone(), d.clone()),
                None if schema_id == 0 => (String::new(), String::new(), Vec::new()),
                None => {
                    return Err(corrupt(&f.path, "channel", offset, format!("refers to undefined schema {schema_id}")));
                }
            };
            let info = ChannelInfo { topic, type_name, schema_encoding, schema, message_encoding, metadata };
            // Registered through the owner; see `register_channel`.
            f.pending_channels_push(id, info);
        }
        op::METADATA => {
            let parsed = (|| Some((r.string()?, r.map()?)))();
            let (name, map) =
                parsed.ok_or_else(|| corrupt(&f.path, "metadata", offset, "fields run past the record"))?;
            mcap_metadata.push((name, map));
        }
        _ => {}
    }
    Ok(())
}

fn load_chunk(
    f: &mut FileCursor,
    channels: &mut Vec<ChannelInfo>,
    options: &ReadOptions,
    zstd_dec: &mut Option<zstd::bulk::Decompressor<'static>>,
    rec_offset: u64,
    len: u64,
) -> Result<bool, BagError> {
    // Chunk header: start u64, end u64, uncompressed_size u64, crc u32, compression string,
    // records length u64, then the records.
    let mut fixed = [0u8; 32];
    if len < 40 {
        return Err(corrupt(
            &f.path,
            "chunk",
            rec_offset,
            format!("record of {len} bytes is shorter than a chunk header"),
        ));
    }
    f.read_exact_at_cursor(&mut fixed, 32)?;
    let start = u64::from_le_bytes(fixed[0..8].try_into().unwrap_or_default());
    let end = u64::from_le_bytes(fixed[8..16].try_into().unwrap_or_default());
    let uncompressed_size = u64::from_le_bytes(fixed[16..24].try_into().unwrap_or_default());
    let crc = u32::from_le_bytes(fixed[24..28].try_into().unwrap_or_default());
    let comp_len = u32::from_le_bytes(fixed[28..32].try_into().unwrap_or_default()) as u64;
    if 32 + comp_len + 8 > len {
        return Err(corrupt(&f.path, "chunk", rec_offset, "compression name runs past the record"));
    }
    let mut name = vec![0u8; comp_len as usize];
    f.read_exact_at_cursor(&mut name, comp_len)?;
    let compression = String::from_utf8_lossy(&name).into_owned();
    let mut l = [0u8; 8];
    f.read_exact_at_cursor(&mut l, 8)?;
    let records_len = u64::from_le_bytes(l);
    let rest = len - 32 - comp_len - 8;
    if records_len > rest {
        return Err(corrupt(
            &f.path,
            "chunk",
            rec_offset,
            format!("records length {records_len} exceeds the record ({rest})"),
        ));
    }
    if uncompressed_size > MAX_CHUNK_BYTES {
        return Err(corrupt(
            &f.path,
            "chunk",
            rec_offset,
            format!("uncompressed size {uncompressed_size} above the limit {MAX_CHUNK_BYTES}"),
        ));
    }
    // A chunk outside the time window is still decompressed for the schemas and channels it
    // may define (later chunks refer to them); only its messages are ignored.
    let skip_by_time = !options.wants_range(start, end);
    let n = to_usize(records_len);
    match compression.as_str() {
        "" => {
            if uncompressed_size != records_len {
                return Err(corrupt(&f.path, "chunk", rec_offset, "uncompressed chunk with size mismatch"));
            }
            grow(&mut f.buf, n);
            let path = f.path.clone();
            read_exact(&mut f.file, &mut f.buf[..n], &path, f.offset)?;
            f.offset += records_len;
        }
        "zstd" | "lz4" => {
            f.read_body(n)?;
            let want = to_usize(uncompressed_size);
            if compression == "lz4" && uncompressed_size > records_len.saturating_mul(LZ4_MAX_RATIO) + 4096 {
                return Err(corrupt(&f.path, "chunk", rec_offset, "lz4 chunk claims an impossible size"));
            }
            if compression == "zstd" {
                // The frame states its content size: a chunk header that disagrees is corrupt,
                // and checking before allocating keeps a damaged size from costing gigabytes.
                match zstd::zstd_safe::get_frame_content_size(&f.raw[..n]) {
                    Ok(Some(declared)) if declared == uncompressed_size => {}
                    Ok(Some(declared)) => {
                        return Err(corrupt(
                            &f.path,
                            "chunk",
                            rec_offset,
                            format!("zstd frame holds {declared} bytes, chunk header says {uncompressed_size}"),
                        ));
                    }
                    _ if uncompressed_size > records_len.saturating_mul(ZSTD_UNDECLARED_MAX_RATIO) => {
                        return Err(corrupt(
                            &f.path,
                            "chunk",
                            rec_offset,
                            "zstd chunk without a declared size claims an implausible ratio",
                        ));
                    }
                    _ => {}
                }
            }
            grow(&mut f.buf, want);
            let got = if compression == "zstd" {
                let dec = match zstd_dec {
                    Some(d) => d,
                    None => zstd_dec.insert(
                        zstd::bulk::Decompressor::new()
                            .map_err(|e| BagError::Io { path: f.path.clone(), source: e })?,
                    ),
                };
                dec.decompress_to_buffer(&f.raw[..n], &mut f.buf[..want])
                    .map_err(|e| corrupt(&f.path, "chunk", rec_offset, format!("zstd: {e}")))?
            } else {
                lz4_decompress(&f.raw[..n], &mut f.buf[..want])
                    .map_err(|e| corrupt(&f.path, "chunk", rec_offset, format!("lz4: {e}")))?
            };
            if got != want {
                return Err(corrupt(
                    &f.path,
                    "chunk",
                    rec_offset,
                    format!("decompressed {got} bytes, header says {want}"),
                ));
            }
        }
        other => {
            return Err(BagError::Compression {
                path: f.path.clone(),
                offset: rec_offset,
                compression: other.to_string(),
            });
        }
    }
    // Skip anything after the records (nothing in current MCAP versions).
    f.skip(rest - records_len)?;
    let size = to_usize(uncompressed_size);
    if crc != 0 && !options.skip_crc {
        let got = crc32fast::hash(&f.buf[..size]);
        if got != crc {
            return Err(BagError::ChunkCrc { path: f.path.clone(), offset: rec_offset, expected: crc, got });
        }
    }
    // Walk the records of the chunk.
    let mut pos = 0usize;
    let mut sorted = true;
    let mut last = 0u64;
    while pos < size {
        if size - pos < 9 {
            return Err(corrupt(&f.path, "chunk", rec_offset, format!("record header cut at chunk byte {pos}")));
        }
        let opcode = f.buf[pos];
        let rlen = u64::from_le_bytes(f.buf[pos + 1..pos + 9].try_into().unwrap_or_default());
        let body_start = pos + 9;
        if rlen > (size - body_start) as u64 {
            return Err(corrupt(
                &f.path,
                "chunk",
                rec_offset,
                format!("inner record at chunk byte {pos} runs past the chunk"),
            ));
        }
        let body_end = body_start + rlen as usize;
        match opcode {
            op::MESSAGE if !skip_by_time => {
                let Some(mut e) = parse_message(&f.buf[body_start..body_end], body_start) else {
                    return Err(corrupt(
                        &f.path,
                        "message",
                        rec_offset,
                        format!("shorter than its header at chunk byte {pos}"),
                    ));
                };
                match f.channel_map.get(&(e.channel as u16)) {
                    Some(&u32::MAX) => {}
                    Some(&c) => {
                        if options.wants_time(e.log_time) {
                            e.channel = c;
                            sorted &= e.log_time >= last;
                            last = e.log_time;
                            f.entries.push(e);
                        }
                    }
                    None => f.unknown_in_batch += 1,
                }
            }
            op::SCHEMA | op::CHANNEL => {
                let body = f.buf[body_start..body_end].to_vec();
                let mut dummy = Vec::new();
                handle_meta_record(f, &mut dummy, opcode, &body, rec_offset)?;
                f.register_pending(channels, options);
            }
            _ => {}
        }
        pos = body_end;
    }
    if !sorted {
        f.entries.sort_by_key(|e| e.log_time);
    }
    Ok(!skip_by_time)
}

fn lz4_decompress(src: &[u8], dst: &mut [u8]) -> std::io::Result<usize> {
    let mut dec = lz4::Decoder::new(src)?;
    let mut n = 0;
    while n < dst.len() {
        let k = dec.read(&mut dst[n..])?;
        if k == 0 {
            break;
        }
        n += k;
    }
    Ok(n)
}

fn grow(buf: &mut Vec<u8>, n: usize) {
    if buf.len() < n {
        buf.resize(n, 0);
    }
}

fn read_exact(file: &mut BufReader<File>, out: &mut [u8], path: &Path, offset: u64) -> Result<(), BagError> {
    file.read_exact(out).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            BagError::Truncated { path: path.to_path_buf(), offset, needed: out.len() as u64, available: 0 }
        } else {
            BagError::Io { path: path.to_path_buf(), source: e }
        }
    })
}

impl FileCursor {
    fn open(path: PathBuf, file_compressed: bool) -> Result<Self, BagError> {
        let io = |source| BagError::Io { path: path.clone(), source };
        let file = File::open(&path).map_err(io)?;
        let file = if file_compressed { decompress_to_temp(file, &path)? } else { file };
        let file_len = file.metadata().map_err(io)?.len();
        let mut file = BufReader::with_capacity(1 << 16, file);
        let mut magic = [0u8; 8];
        if file_len < 8 || file.read_exact(&mut magic).is_err() || &magic != MAGIC {
            return Err(BagError::BadMagic { path, offset: 0 });
        }
        Ok(FileCursor {
            path,
            file,
            file_len,
            offset: 8,
            channel_map: HashMap::new(),
            schemas: HashMap::new(),
            raw: Vec::new(),
            buf: Vec::new(),
            entries: Vec::new(),
            pos: 0,
            done: false,
            profile: String::new(),
            pending: Vec::new(),
            unknown_in_batch: 0,
            message_compressed: false,
            msg_buf: Vec::new(),
        })
    }

    fn read_exact_at_cursor(&mut self, out: &mut [u8], n: u64) -> Result<(), BagError> {
        let path = self.path.clone();
        read_exact(&mut self.file, out, &path, self.offset)?;
        self.offset += n;
        Ok(())
    }

    fn read_body(&mut self, n: usize) -> Result<(), BagError> {
        grow(&mut self.raw, n);
        let path = self.path.clone();
        read_exact(&mut self.file, &mut self.raw[..n], &path, self.offset)?;
        self.offset += n as u64;
        Ok(())
    }

    fn skip(&mut self, n: u64) -> Result<(), BagError> {
        if n == 0 {
            return Ok(());
        }
        let delta = i64::try_from(n).map_err(|_| corrupt(&self.path, "record", self.offset, "length overflows"))?;
        self.file.seek_relative(delta).map_err(|e| BagError::Io { path: self.path.clone(), source: e })?;
        self.offset += n;
        Ok(())
    }
}

/// rosbag2 `compression_mode: file` (`x.mcap.zstd`): decompress into an unlinked temporary
/// file, so the reader works on it like on any other and nothing is left behind.
fn decompress_to_temp(src: File, path: &Path) -> Result<File, BagError> {
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = std::env::temp_dir().join(format!(".calib-bag-{}-{k}.mcap", std::process::id()));
    let io = |source| BagError::Io { path: path.to_path_buf(), source };
    let mut out = std::fs::OpenOptions::new().read(true).write(true).create_new(true).open(&tmp).map_err(io)?;
    let r = zstd::stream::copy_decode(src, &mut out);
    let _ = std::fs::remove_file(&tmp);
    r.map_err(|e| corrupt(path, "file", 0, format!("zstd-compressed bag file: {e}")))?;
    use std::io::Seek;
    out.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
    Ok(out)
}

/// Files of a bag path and the folder metadata when there is one.
fn resolve_files(path: &Path) -> Result<(Vec<PathBuf>, Option<BagMetadata>), BagError> {
    let io = |source| BagError::Io { path: path.to_path_buf(), source };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_dir() {
        return Ok((vec![path.to_path_buf()], None));
    }
    let yaml = path.join("metadata.yaml");
    if yaml.exists() {
        let md = BagMetadata::load(&yaml)?;
        let info = &md.rosbag2_bagfile_information;
        if !info.storage_identifier.is_empty() && info.storage_identifier != "mcap" {
            return Err(BagError::Layout {
                path: path.to_path_buf(),
                reason: format!("storage {:?} is not supported (only mcap)", info.storage_identifier),
            });
        }
        let files: Vec<PathBuf> = info.relative_file_paths.iter().map(|p| path.join(p)).collect();
        if files.is_empty() {
            return Err(BagError::Layout { path: path.to_path_buf(), reason: "metadata.yaml lists no files".into() });
        }
        return Ok((files, Some(md)));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(BagError::Layout {
            path: path.to_path_buf(),
            reason: "folder has no metadata.yaml and no .mcap file".into(),
        });
    }
    Ok((files, None))
}

// Channel registration: channels are parsed inside a file cursor but stored globally so that
// messages of all files can point at one table.
impl FileCursor {
    fn pending_channels_push(&mut self, id: u16, info: ChannelInfo) {
        self.pending.push((id, info));
    }
    fn register_pending(&mut self, channels: &mut Vec<ChannelInfo>, options: &ReadOptions) {
        for (id, info) in self.pending.drain(..) {
            if !options.wants_topic(&info.topic) {
                self.channel_map.insert(id, u32::MAX);
                continue;
            }
            let idx = match channels.iter().position(|c| *c == info) {
                Some(i) => i,
                None => {
                    channels.push(info);
                    channels.len() - 1
                }
            };
            self.channel_map.insert(id, idx as u32);
        }
    }
}
