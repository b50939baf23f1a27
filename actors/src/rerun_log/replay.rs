//! A recorded flight into Rerun: the MCAP files of a run, message by message in file order,
//! through the live logger's own [`RerunSink::log_json`], so a replay draws what the live
//! recording drew (same entities, values and capture times). `parcelgcs replay` is the command.
//!
//! Each message's topic is its channel, its time the MCAP log time (the wall time of its bus
//! stamp, as the MCAP logger writes it) and its JSON the message data. Channels that are not
//! JSON, and messages whose data is not JSON, are counted and left out.
//!
//! Known limits: a file is read into memory whole (MCAP files rotate at `[mcap]
//! max_file_size_mb`, 1 GiB by default); a truncated file (a killed daemon) is replayed up to its
//! last complete chunk and counted as truncated, not refused.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use parcelgcs_airframe::AssembledDrone;

use super::sink::{RerunSink, SinkOptions};
use crate::clock::Clock;
use crate::mcap_log::WriterCounters;

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not an mcap file: {detail}")]
    NotMcap { path: PathBuf, detail: String },
    #[error("cannot start the rerun recording: {reason}")]
    Recording { reason: String },
}

/// What a replay did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayCounts {
    pub files: usize,
    /// Messages handed to the logger (raw frames among them, which it leaves out).
    pub messages: u64,
    /// Messages of a channel that is not JSON or whose data did not parse.
    pub skipped: u64,
    /// Files that ended before their footer (replayed up to there).
    pub truncated: usize,
    /// Log calls Rerun refused.
    pub errors: u64,
}

/// Where the replay goes and what it draws besides the files.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// The `.rrd` to write (must not exist).
    pub rrd: Option<PathBuf>,
    /// A viewer to stream to, `rerun+http://HOST:PORT/proxy`.
    pub connect_url: Option<String>,
    /// The planned drone, drawn on the vehicle as the live logger draws it.
    pub airframe: Option<AssembledDrone>,
    /// The recording's name in the viewer.
    pub recording_name: String,
}

/// The MCAP magic (spec: 0x89 "MCAP0" CR LF); the stream reader only notices a wrong one lazily.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Replays the messages of one MCAP file's bytes into `sink`; `path` names it in errors.
pub fn replay_bytes(
    path: &Path,
    bytes: &[u8],
    sink: &mut RerunSink,
    counts: &mut ReplayCounts,
) -> Result<(), ReplayError> {
    if !bytes.starts_with(MAGIC) {
        return Err(ReplayError::NotMcap {
            path: path.to_path_buf(),
            detail: "no mcap magic".into(),
        });
    }
    let stream = mcap::MessageStream::new(bytes).map_err(|e| ReplayError::NotMcap {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    counts.files += 1;
    for message in stream {
        let m = match message {
            Ok(m) => m,
            Err(_) => {
                // A cut file: keep what came before the cut.
                counts.truncated += 1;
                break;
            }
        };
        if m.channel.message_encoding != "json" {
            counts.skipped += 1;
            continue;
        }
        let Ok(json) = serde_json::from_slice::<serde_json::Value>(&m.data) else {
            counts.skipped += 1;
            continue;
        };
        sink.log_json(&m.channel.topic, m.log_time, &json);
        counts.messages += 1;
    }
    Ok(())
}

/// Replays `files` (one run's MCAP files, in order) into a new recording.
pub fn replay_files(files: &[PathBuf], opts: &ReplayOptions) -> Result<ReplayCounts, ReplayError> {
    // Every file must be there before a recording is started for them.
    for path in files {
        std::fs::metadata(path).map_err(|source| ReplayError::Read {
            path: path.clone(),
            source,
        })?;
    }
    let counters = Arc::new(WriterCounters::default());
    let sink_opts = SinkOptions {
        rrd: opts.rrd.as_deref(),
        connect_url: opts.connect_url.as_deref(),
        recording_name: opts.recording_name.clone(),
        log_call_timelines: false,
    };
    // The clock is only used for live bus stamps; a replay's times come from the file.
    let mut sink =
        RerunSink::create_with(&sink_opts, Clock::new(), counters.clone()).map_err(|e| {
            ReplayError::Recording {
                reason: e.to_string(),
            }
        })?;
    if let Some(drone) = &opts.airframe {
        sink.log_airframe(drone);
    }
    let mut counts = ReplayCounts::default();
    let mut result = Ok(());
    for path in files {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(source) => {
                result = Err(ReplayError::Read {
                    path: path.clone(),
                    source,
                });
                break;
            }
        };
        if let Err(e) = replay_bytes(path, &bytes, &mut sink, &mut counts) {
            result = Err(e);
            break;
        }
    }
    // Closed in every case, so what was replayed before an error is a valid recording.
    sink.close();
    counts.errors = counters.errors.load(std::sync::atomic::Ordering::Relaxed);
    result.map(|()| counts)
}
