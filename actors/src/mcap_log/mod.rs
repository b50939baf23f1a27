//! The MCAP logger actor: every bus message of the run into `.mcap` files that Foxglove, the
//! `mcap` CLI and Python read.
//!
//! Each topic is its own channel with the JSON schema of its type (Foxglove's where one fits,
//! see [`crate::bus::messages`]); the raw MAVLink frames of both directions are the channels
//! `/mavlink/in` and `/mavlink/out`, stamped on receipt, so a flight replays losslessly. Files
//! are chunked, compressed (zstd or none) and indexed (a summary with chunk indexes and
//! statistics); see [`writer`] for the file layout, rotation, crash safety and write errors, and
//! [`pipe`] for how the bus reaches the writer without ever waiting on it.
//!
//! Entry point: [`run`], an actor for `Stage::Logger`:
//! ```text
//! supervisor.spawn("mcap", Stage::Logger, Restart::Never, false, move |ctx| {
//!     mcap_log::run(ctx, cfg.mcap.clone(), vehicle_name.clone())
//! });
//! ```
//!
//! Known limits: durability is the OS's (chunks are written, not fsynced: a kill loses at most
//! the open chunk, a power cut may lose what the OS had not written back). A file can pass
//! `max_file_size_mb` by up to one compressed chunk.

pub mod foxglove;
pub mod naming;
pub mod pipe;
pub mod writer;

use std::future::Future;
use std::sync::Arc;

use parcelgcs_config::sections::McapConfig;

use crate::supervisor::{ActorCtx, ActorResult};
pub use pipe::WriterCounters;
pub use writer::{FileSettings, McapSink, Opener, RUN_METADATA, create_new_file};

/// The logger's name in [`crate::bus::LoggerStats`] and the log.
pub const LOGGER: &str = "mcap";

/// Runs the MCAP logger until `ctx.cancel`, then drains what is queued and finishes the file.
///
/// The bus subscription is taken when `run` is called, before the returned future first runs:
/// every message published after the call is logged (or counted as dropped).
///
/// Fails only when the folder cannot be created; write errors later are counted and reported
/// ([`crate::bus::LoggerStats::errors`]), never fatal.
pub fn run(
    ctx: ActorCtx,
    cfg: McapConfig,
    vehicle_name: String,
) -> impl Future<Output = ActorResult> + Send + 'static {
    run_with_opener(ctx, cfg, vehicle_name, create_new_file())
}

/// [`run`] with the way files are opened given: the daemon uses [`create_new_file`]; tests pass
/// sinks that fail like a full disk.
pub fn run_with_opener(
    ctx: ActorCtx,
    cfg: McapConfig,
    vehicle_name: String,
    opener: Opener,
) -> impl Future<Output = ActorResult> + Send + 'static {
    let sub = ctx.bus.subscribe_all();
    let clock = *ctx.bus.clock();
    // The run starts at the call, with the subscription: every logged message is stamped after it.
    let start_stamp = clock.now();
    async move {
        tokio::fs::create_dir_all(&cfg.dir)
            .await
            .map_err(|e| format!("cannot create mcap folder {}: {e}", cfg.dir.display()))?;
        let settings = FileSettings::new(&cfg, &vehicle_name, clock.wall_ns(start_stamp));
        let counters = Arc::new(WriterCounters::default());
        let writer_counters = counters.clone();
        pipe::run_pipe(ctx, sub, LOGGER, cfg.queue_depth, counters, move || {
            McapSink::new(settings, opener, clock, writer_counters, start_stamp)
        })
        .await
    }
}

#[cfg(test)]
mod tests;
