//! The MCAP writer side: files, channels, chunks, rotation and write errors. Runs on the
//! logger's blocking thread ([`super::pipe`]); everything here may block on the disk.
//!
//! Files are written without seeking (the mcap crate's "buffered chunk" mode): a chunk is built
//! in memory and written to the file in one go when it completes, followed by its message
//! indexes. So what the OS has of a file is always a valid MCAP prefix ending on a record
//! boundary (up to a kill in the middle of that one write), which a streaming reader reads up
//! to the last complete chunk. There is no user-space buffer between the writer and the file:
//! each completed chunk goes straight to the OS. A tick closes the open chunk if it holds
//! anything, so at low rates a chunk is at most about a second old.
//!
//! Each file starts with a Metadata record `parcelgcs.run` (daemon version, vehicle, run start
//! wall time, file index). Channels are created on a topic's first message in each file, with
//! its JSON schema (`jsonschema`) and `json` message encoding; log and publish time are the
//! wall time of the message's bus stamp.
//!
//! Unless disabled, each position also gives a `/vehicle/pose` message ([`super::foxglove`]);
//! [`WriterCounters::written`] counts bus messages only, not these.
//!
//! Rotation: a new file once the bytes written reach `max_file_size_mb` (checked against what
//! reached the OS, so a file can pass the limit by up to one compressed chunk) or once a message
//! is stamped `max_file_duration_s` after the file's start.
//!
//! Write errors (a full disk, a removed folder) never panic and never stop the logger: the file
//! is abandoned (readable up to its last complete chunk), the error is counted and logged, and
//! a new file is tried after a backoff (1 s doubling to 60 s, measured on message stamps);
//! messages in between are counted as dropped.

use std::collections::{BTreeMap, HashMap};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;
use mcap::{McapError, WriteOptions};
use parcelgcs_config::sections::{Compression, McapConfig};
use tracing::{info, warn};

use super::foxglove::{self, POSE_SCHEMA_NAME, POSE_TOPIC, PoseTracker};
use super::naming;
use super::pipe::{Sink, WriterCounters};
use crate::bus::AnyMessage;
use crate::clock::{Clock, MonoNs};

/// Opens a log file for writing. The daemon's opener creates a new file (never overwriting);
/// tests pass openers over sinks that fail, to play a full disk.
pub type Opener = Box<dyn FnMut(&Path) -> io::Result<Box<dyn Write + Send>> + Send>;

/// The opener of the daemon: a new file, refusing to overwrite one that exists.
pub fn create_new_file() -> Opener {
    Box::new(|path: &Path| {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)?;
        Ok(Box::new(file) as Box<dyn Write + Send>)
    })
}

/// The first retry after a write error; doubles up to [`MAX_RETRY_NS`].
const FIRST_RETRY_NS: u64 = 1_000_000_000;
/// A full disk is retried at least once a minute, so logging resumes soon after space is freed
/// without a file (and a warning) per second while it stays full.
const MAX_RETRY_NS: u64 = 60_000_000_000;
/// Names tried when files of the same run name already exist (a restart within the second).
const MAX_NAME_TRIES: u32 = 1000;

/// Name of the metadata record at the start of each file.
pub const RUN_METADATA: &str = "parcelgcs.run";

/// The writer's settings, from `[mcap]` and the run.
#[derive(Debug, Clone)]
pub struct FileSettings {
    pub dir: PathBuf,
    /// File-safe vehicle name.
    pub vehicle: String,
    /// The run's start, wall nanoseconds since the Unix epoch: names the files.
    pub run_start_wall_ns: u64,
    pub max_file_bytes: u64,
    pub max_file_duration_ns: u64,
    pub chunk_bytes: u64,
    pub compression: Option<mcap::Compression>,
    /// Also write `/vehicle/pose` (`foxglove.PoseInFrame`) from position and attitude.
    pub derive_pose: bool,
}

impl FileSettings {
    pub fn new(cfg: &McapConfig, vehicle: &str, run_start_wall_ns: u64) -> Self {
        Self {
            dir: cfg.dir.clone(),
            vehicle: naming::sanitize(vehicle),
            run_start_wall_ns,
            max_file_bytes: cfg.max_file_size_mb.saturating_mul(1024 * 1024).max(1),
            max_file_duration_ns: cfg.max_file_duration_s.saturating_mul(1_000_000_000).max(1),
            chunk_bytes: cfg.chunk_size_kb.saturating_mul(1024).max(1),
            compression: match cfg.compression {
                Compression::Zstd => Some(mcap::Compression::Zstd),
                Compression::None => None,
            },
            derive_pose: true,
        }
    }

    /// `<dir>/<vehicle>-<UTC date-time>-<n>.mcap`.
    pub fn path_of(&self, index: u32) -> PathBuf {
        self.dir.join(format!(
            "{}-{}-{index}.mcap",
            self.vehicle,
            naming::utc_basic(self.run_start_wall_ns)
        ))
    }
}

/// Counts the bytes that reach the OS, for rotation and the logger's counters.
struct Counting {
    inner: Box<dyn Write + Send>,
    file_bytes: Arc<AtomicU64>,
    counters: Arc<WriterCounters>,
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.file_bytes.fetch_add(n as u64, Ordering::Relaxed);
        WriterCounters::add(&self.counters.bytes, n as u64);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

type McapWriter = mcap::Writer<NoSeek<Counting>>;

struct Channel {
    id: u16,
    sequence: u32,
}

struct OpenFile {
    writer: McapWriter,
    path: PathBuf,
    bytes: Arc<AtomicU64>,
    start_stamp: MonoNs,
    channels: HashMap<&'static str, Channel>,
    /// Messages written since the last flush: the open chunk holds something.
    dirty: bool,
}

/// The MCAP writer of one run.
pub struct McapSink {
    settings: FileSettings,
    opener: Opener,
    clock: Clock,
    counters: Arc<WriterCounters>,
    file: Option<OpenFile>,
    next_index: u32,
    /// No file is opened before this stamp after an error.
    retry_at: Option<MonoNs>,
    retry_ns: u64,
    last_stamp: MonoNs,
    /// (schema name, JSON schema) per topic, generated once per run.
    schemas: HashMap<&'static str, (&'static str, String)>,
    buf: Vec<u8>,
    pose: PoseTracker,
}

impl std::fmt::Debug for McapSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink")
            .field("settings", &self.settings)
            .field("file", &self.file.as_ref().map(|f| &f.path))
            .finish_non_exhaustive()
    }
}

impl McapSink {
    /// A writer that opens its first file at once (stamped `start_stamp`), so every run leaves
    /// a file even if nothing is published.
    pub fn new(
        settings: FileSettings,
        opener: Opener,
        clock: Clock,
        counters: Arc<WriterCounters>,
        start_stamp: MonoNs,
    ) -> Self {
        let mut sink = Self {
            settings,
            opener,
            clock,
            counters,
            file: None,
            next_index: 0,
            retry_at: None,
            retry_ns: FIRST_RETRY_NS,
            last_stamp: start_stamp,
            schemas: HashMap::new(),
            buf: Vec::with_capacity(512),
            pose: PoseTracker::default(),
        };
        sink.open(start_stamp);
        sink
    }

    /// The file being written, if one is open.
    pub fn current_path(&self) -> Option<&Path> {
        self.file.as_ref().map(|f| f.path.as_path())
    }

    /// Opens the next file; false (with the error counted) when that fails or a retry is not
    /// due yet.
    fn open(&mut self, stamp: MonoNs) -> bool {
        if self.retry_at.is_some_and(|at| stamp < at) {
            return false;
        }
        let mut tries = 0;
        let (path, out) = loop {
            let path = self.settings.path_of(self.next_index);
            self.next_index = self.next_index.saturating_add(1);
            match (self.opener)(&path) {
                Ok(out) => break (path, out),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && tries < MAX_NAME_TRIES => {
                    tries += 1;
                }
                Err(e) => {
                    self.failed(&path, &McapError::Io(e), stamp);
                    return false;
                }
            }
        };
        let bytes = Arc::new(AtomicU64::new(0));
        let counting = Counting {
            inner: out,
            file_bytes: bytes.clone(),
            counters: self.counters.clone(),
        };
        match self.start_file(counting, self.next_index - 1) {
            Ok(writer) => {
                WriterCounters::add_u32(&self.counters.files, 1);
                info!(path = %path.display(), "mcap file opened");
                self.file = Some(OpenFile {
                    writer,
                    path,
                    bytes,
                    start_stamp: stamp,
                    channels: HashMap::new(),
                    dirty: false,
                });
                true
            }
            Err(e) => {
                self.failed(&path, &e, stamp);
                false
            }
        }
    }

    fn start_file(&self, out: Counting, index: u32) -> Result<McapWriter, McapError> {
        let chunk_bytes = self.settings.chunk_bytes;
        let mut writer = WriteOptions::new()
            .compression(self.settings.compression)
            .chunk_size(Some(chunk_bytes))
            // No seeking: chunks are built in memory and written whole (see the module doc).
            .disable_seeking(true)
            // Compress on this thread: the machine's other cores belong to the vehicle link.
            .compression_threads(0)
            .library(format!("parcelgcs {}", env!("CARGO_PKG_VERSION")))
            .create(NoSeek::new(out))?;
        let start = self.settings.run_start_wall_ns;
        let metadata = BTreeMap::from([
            (
                "daemon_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
            ("vehicle".to_string(), self.settings.vehicle.clone()),
            ("run_start_wall_ns".to_string(), start.to_string()),
            ("run_start_utc".to_string(), naming::utc_rfc3339(start)),
            ("file_index".to_string(), index.to_string()),
        ]);
        writer.write_metadata(&Metadata {
            name: RUN_METADATA.into(),
            metadata,
        })?;
        // Header and metadata go to the OS now: the file is a valid (empty) MCAP prefix.
        writer.flush()?;
        Ok(writer)
    }

    /// A write failed: abandon the file, count and log, retry after the backoff.
    fn failed(&mut self, path: &Path, error: &McapError, stamp: MonoNs) {
        WriterCounters::add(&self.counters.errors, 1);
        warn!(
            path = %path.display(),
            %error,
            retry_in_ms = self.retry_ns / 1_000_000,
            "mcap write failed; file abandoned"
        );
        // Dropping a failed writer tries to finish it, which fails quietly on a broken sink.
        self.file = None;
        self.retry_at = Some(stamp.saturating_add(self.retry_ns));
        self.retry_ns = self.retry_ns.saturating_mul(2).min(MAX_RETRY_NS);
    }

    /// Finishes the current file: last chunk, summary with chunk indexes and statistics.
    fn close(&mut self) {
        let Some(mut file) = self.file.take() else {
            return;
        };
        match file.writer.finish() {
            Ok(summary) => {
                let messages = summary.stats.map(|s| s.message_count).unwrap_or(0);
                info!(path = %file.path.display(), messages, "mcap file finished");
            }
            Err(e) => {
                WriterCounters::add(&self.counters.errors, 1);
                warn!(path = %file.path.display(), error = %e, "mcap file could not be finished");
            }
        }
    }

    fn should_rotate(&self, stamp: MonoNs) -> bool {
        self.file.as_ref().is_some_and(|f| {
            f.bytes.load(Ordering::Relaxed) >= self.settings.max_file_bytes
                || stamp.saturating_sub(f.start_stamp) >= self.settings.max_file_duration_ns
        })
    }

    /// Writes the JSON in `self.buf` on `topic`, creating its channel (with the schema that
    /// `schema` gives) on the topic's first message in this file.
    fn write_buf(
        &mut self,
        topic: &'static str,
        schema: impl FnOnce() -> (&'static str, String),
        wall_ns: u64,
    ) -> Result<(), McapError> {
        let Some(file) = self.file.as_mut() else {
            return Ok(());
        };
        let channel = match file.channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let (name, schema) = self.schemas.entry(topic).or_insert_with(schema);
                let schema_id = file
                    .writer
                    .add_schema(name, "jsonschema", schema.as_bytes())?;
                let id = file
                    .writer
                    .add_channel(schema_id, topic, "json", &BTreeMap::new())?;
                file.channels
                    .entry(topic)
                    .or_insert(Channel { id, sequence: 0 })
            }
        };
        let header = MessageHeader {
            channel_id: channel.id,
            sequence: channel.sequence,
            log_time: wall_ns,
            publish_time: wall_ns,
        };
        channel.sequence = channel.sequence.wrapping_add(1);
        file.writer.write_to_known_channel(&header, &self.buf)?;
        file.dirty = true;
        Ok(())
    }

    /// The derived pose of a position message, if poses are derived.
    fn write_pose(&mut self, msg: &AnyMessage, wall_ns: u64) -> Result<(), McapError> {
        match msg {
            AnyMessage::Attitude(a) => self.pose.attitude(&a.msg),
            AnyMessage::LocalPosition(p) if self.settings.derive_pose => {
                self.buf.clear();
                serde_json::to_writer(&mut self.buf, &self.pose.pose(&p.msg, wall_ns))
                    .map_err(|e| McapError::Io(io::Error::other(e)))?;
                self.write_buf(
                    POSE_TOPIC,
                    || (POSE_SCHEMA_NAME, foxglove::pose_schema()),
                    wall_ns,
                )?;
            }
            _ => {}
        }
        Ok(())
    }
}

impl Sink for McapSink {
    fn handle(&mut self, msg: AnyMessage) {
        let stamp = msg.stamp_ns();
        self.last_stamp = self.last_stamp.max(stamp);
        if self.should_rotate(stamp) {
            self.close();
        }
        if self.file.is_none() && !self.open(stamp) {
            WriterCounters::add(&self.counters.write_dropped, 1);
            return;
        }
        let wall_ns = self.clock.wall_ns(stamp);
        self.buf.clear();
        if let Err(error) = serde_json::to_writer(&mut self.buf, &msg.to_json(wall_ns)) {
            // Not the file's fault (and not expected of a JSON value): drop only the message.
            WriterCounters::add(&self.counters.errors, 1);
            WriterCounters::add(&self.counters.write_dropped, 1);
            warn!(topic = msg.topic(), %error, "message could not be encoded as json");
            return;
        }
        let written = self
            .write_buf(msg.topic(), || msg.schema(), wall_ns)
            .and_then(|()| self.write_pose(&msg, wall_ns));
        match written {
            Ok(()) => WriterCounters::add(&self.counters.written, 1),
            Err(e) => {
                WriterCounters::add(&self.counters.write_dropped, 1);
                let path = self
                    .file
                    .as_ref()
                    .map(|f| f.path.clone())
                    .unwrap_or_default();
                self.failed(&path, &e, stamp);
            }
        }
    }

    fn tick(&mut self) {
        let Some(file) = self.file.as_mut() else {
            return;
        };
        if !file.dirty {
            return;
        }
        match file.writer.flush() {
            Ok(()) => {
                file.dirty = false;
                // Data reached the OS: the sink works again, so the backoff starts over.
                self.retry_ns = FIRST_RETRY_NS;
                self.retry_at = None;
            }
            Err(e) => {
                let path = file.path.clone();
                self.failed(&path, &e, self.last_stamp);
            }
        }
    }

    fn finish(mut self) {
        self.close();
    }
}
