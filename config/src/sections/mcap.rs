//! `[mcap]`: the MCAP log of every run — bus messages and raw MAVLink frames.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::check::Scope;

/// Logs go to `logs/` under the working directory unless told otherwise.
pub const DEFAULT_DIR: &str = "logs";
/// 1 GiB per file: a few hours of 1 kHz telemetry, small enough to copy off a field laptop.
pub const DEFAULT_MAX_FILE_SIZE_MB: u64 = 1024;
/// One hour per file, so a day-long session is not one file that a crash could cost whole.
pub const DEFAULT_MAX_FILE_DURATION_S: u64 = 3600;
/// 1 MiB chunks: about a second of telemetry, so a killed daemon loses at most about that
/// (the last, unfinished chunk); the mcap crate's own default is 768 KiB.
pub const DEFAULT_CHUNK_SIZE_KB: u64 = 1024;
/// 65536 messages between the bus and the writer: a third of a second at the 200k msgs/s the
/// logger is benchmarked for, which covers a file rotation or a slow disk flush.
pub const DEFAULT_QUEUE_DEPTH: usize = 65536;

/// How MCAP chunks are compressed.
///
/// Only the codecs the workspace's `mcap` build has: zstd (its `zstd` feature) and none. LZ4
/// would need the crate's `lz4` feature, so it is not offered rather than failing at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    /// Zstandard, the codec Foxglove's tools write by default.
    #[default]
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// `[mcap]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct McapConfig {
    /// Whether the MCAP logger runs.
    pub enabled: bool,
    /// Folder for the `.mcap` files, one or more per run.
    pub dir: PathBuf,
    /// A new file once this size is reached, in mebibytes.
    pub max_file_size_mb: u64,
    /// A new file once this much time has passed, in seconds.
    pub max_file_duration_s: u64,
    /// Uncompressed chunk size, in kibibytes.
    pub chunk_size_kb: u64,
    /// Chunk compression.
    pub compression: Compression,
    /// Messages buffered between the bus and the writer; beyond it they are dropped and counted.
    pub queue_depth: usize,
}

impl Default for McapConfig {
    fn default() -> Self {
        McapConfig {
            enabled: true,
            dir: PathBuf::from(DEFAULT_DIR),
            max_file_size_mb: DEFAULT_MAX_FILE_SIZE_MB,
            max_file_duration_s: DEFAULT_MAX_FILE_DURATION_S,
            chunk_size_kb: DEFAULT_CHUNK_SIZE_KB,
            compression: Compression::Zstd,
            queue_depth: DEFAULT_QUEUE_DEPTH,
        }
    }
}

impl McapConfig {
    /// `max_file_size_mb` in bytes (MiB).
    pub fn max_file_size_bytes(&self) -> u64 {
        self.max_file_size_mb.saturating_mul(1024 * 1024)
    }

    /// `max_file_duration_s` as a duration.
    pub fn max_file_duration(&self) -> Duration {
        Duration::from_secs(self.max_file_duration_s)
    }

    /// `chunk_size_kb` in bytes (KiB).
    pub fn chunk_size_bytes(&self) -> u64 {
        self.chunk_size_kb.saturating_mul(1024)
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        if self.dir.as_os_str().is_empty() {
            scope.fail(
                "dir",
                "must not be empty (write \".\" for the working directory)",
            );
        }
        scope.range("max_file_size_mb", self.max_file_size_mb, 1..);
        scope.range("max_file_duration_s", self.max_file_duration_s, 1..);
        // Below 16 KiB the chunk index outweighs the data; 64 MiB is past any benefit and is
        // what a crash would lose.
        scope.range("chunk_size_kb", self.chunk_size_kb, 16..=65_536);
        // Fewer than 1024 slots drop messages in an ordinary 1 kHz telemetry burst.
        scope.range("queue_depth", self.queue_depth, 1024..);
    }
}
