//! The path every logger shares: bus firehose → bounded queue → a writer on a blocking thread.
//!
//! The async side only moves messages: it never serializes, compresses or touches a file, and it
//! never waits on the queue while the daemon runs. A message it cannot hand over at once is
//! dropped and counted, so a slow disk can cost log data but never delays the bus or the vehicle
//! link. The writer ([`Sink`]) does all the work on its own thread, in batches.
//!
//! Once a second ([`TICK`]) the async side sends the writer a tick (the MCAP writer closes its
//! open chunk on it, so a killed daemon loses at most about a second), publishes the logger's
//! [`LoggerStats`] on the bus and warns when messages were dropped since the last tick.
//!
//! Shutdown: on cancellation the messages still on the firehose are handed over (now waiting
//! for room, since nothing else is running), the queue is closed, the writer drains it and
//! finalizes its file, and the final counters are published.
//!
//! Drops are counted in three places and reported as one number: the firehose lag (the async
//! side fell behind the bus), a full queue (the writer fell behind), and messages the writer
//! could not write (no file open after a write error).

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::sync::mpsc::error::TrySendError;
use tracing::{info, warn};

use crate::bus::{AnyMessage, Bus, FirehoseSubscriber, LoggerStats, RecvEnd};
use crate::supervisor::{ActorCtx, ActorResult};

/// How often the writer is ticked and the counters are published: the issue's "close the chunk
/// at least once a second" bound on what a kill can cost.
pub const TICK: Duration = Duration::from_secs(1);

/// Messages moved per wake-up on either side of the queue. 1024 keeps a batch well under a
/// millisecond of work at the benchmarked rates while amortizing the wake-ups.
const BATCH: usize = 1024;

/// What travels on the queue to the writer.
#[derive(Debug)]
pub(crate) enum Item {
    Msg(AnyMessage),
    /// A second has passed: close open chunks, push data to the OS.
    Tick,
}

/// Counters the writer thread keeps; the async side reads them to publish [`LoggerStats`].
#[derive(Debug, Default)]
pub struct WriterCounters {
    /// Messages written to the log.
    pub written: AtomicU64,
    /// Bytes handed to the OS (MCAP: file bytes; Rerun: not measured, 0).
    pub bytes: AtomicU64,
    /// Files opened.
    pub files: AtomicU32,
    /// Write, open and finish failures.
    pub errors: AtomicU64,
    /// Messages the writer received but could not write (no file open after an error).
    pub write_dropped: AtomicU64,
}

impl WriterCounters {
    pub(crate) fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }
    pub(crate) fn add_u32(counter: &AtomicU32, n: u32) {
        counter.fetch_add(n, Ordering::Relaxed);
    }
}

/// The writer side of a logger. Runs on a blocking thread; may block on I/O.
pub trait Sink: Send + 'static {
    fn handle(&mut self, msg: AnyMessage);
    fn tick(&mut self);
    /// Everything queued was handled: finalize the output.
    fn finish(self);
}

/// What the async side counted.
#[derive(Debug, Default, Clone, Copy)]
struct AsyncDrops {
    lagged: u64,
    queue_full: u64,
}

/// Runs a logger until `ctx.cancel`: starts the writer built by `build` on a blocking thread and
/// feeds it the messages of `sub` through a queue of `queue_depth` messages.
pub(crate) async fn run_pipe<S, B>(
    ctx: ActorCtx,
    mut sub: FirehoseSubscriber,
    logger: &'static str,
    queue_depth: usize,
    counters: Arc<WriterCounters>,
    build: B,
) -> ActorResult
where
    S: Sink,
    B: FnOnce() -> S + Send + 'static,
{
    let (tx, rx) = mpsc::channel::<Item>(queue_depth.max(1));
    let writer = tokio::task::spawn_blocking(move || drain(rx, build()));

    let mut drops = AsyncDrops::default();
    let mut warned_total = 0u64;
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The first tick of an interval is immediate; the writer has nothing to close yet.
    tick.tick().await;

    loop {
        tokio::select! {
            biased;
            _ = ctx.cancel.cancelled() => break,
            _ = tick.tick() => {
                // A full queue means the writer is busy and its chunks fill on their own.
                let _ = tx.try_send(Item::Tick);
                drops.lagged = sub.lagged();
                warned_total = warn_on_new_drops(logger, &drops, &counters, warned_total);
                publish_stats(&ctx.bus, logger, &drops, &counters);
            }
            received = sub.recv() => match received {
                Ok(msg) => {
                    offer(&tx, msg, &mut drops);
                    for _ in 1..BATCH {
                        match sub.try_recv() {
                            Some(msg) => offer(&tx, msg, &mut drops),
                            None => break,
                        }
                    }
                }
                Err(RecvEnd::Closed) => break,
            },
        }
    }

    // Shutdown: the stats so far go into the log too, then everything still on the firehose.
    drops.lagged = sub.lagged();
    publish_stats(&ctx.bus, logger, &drops, &counters);
    while let Some(msg) = sub.try_recv() {
        if tx.send(Item::Msg(msg)).await.is_err() {
            break;
        }
    }
    drop(tx);
    let joined = writer.await;
    drops.lagged = sub.lagged();
    warn_on_new_drops(logger, &drops, &counters, warned_total);
    publish_stats(&ctx.bus, logger, &drops, &counters);
    let stats = stats_of(logger, &drops, &counters);
    info!(
        logger,
        written = stats.written,
        dropped = stats.dropped,
        files = stats.files,
        errors = stats.errors,
        "logger finished"
    );
    joined.map_err(|e| format!("{logger} logger writer thread failed: {e}").into())
}

fn offer(tx: &mpsc::Sender<Item>, msg: AnyMessage, drops: &mut AsyncDrops) {
    match tx.try_send(Item::Msg(msg)) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) => drops.queue_full += 1,
        // The writer is gone (it only ends when the queue closes, or by a panic, which the
        // join reports); count the message as dropped.
        Err(TrySendError::Closed(_)) => drops.queue_full += 1,
    }
}

fn drain<S: Sink>(mut rx: mpsc::Receiver<Item>, mut sink: S) {
    let mut batch = Vec::with_capacity(BATCH);
    while rx.blocking_recv_many(&mut batch, BATCH) > 0 {
        for item in batch.drain(..) {
            match item {
                Item::Msg(msg) => sink.handle(msg),
                Item::Tick => sink.tick(),
            }
        }
    }
    sink.finish();
}

fn stats_of(logger: &str, drops: &AsyncDrops, counters: &WriterCounters) -> LoggerStats {
    let write_dropped = counters.write_dropped.load(Ordering::Relaxed);
    LoggerStats {
        logger: logger.into(),
        written: counters.written.load(Ordering::Relaxed),
        dropped: drops.lagged + drops.queue_full + write_dropped,
        bytes: counters.bytes.load(Ordering::Relaxed),
        files: counters.files.load(Ordering::Relaxed),
        errors: counters.errors.load(Ordering::Relaxed),
    }
}

fn publish_stats(bus: &Bus, logger: &str, drops: &AsyncDrops, counters: &WriterCounters) {
    bus.publish(stats_of(logger, drops, counters));
}

/// Warns once per tick in which messages were lost; returns the new total warned about.
fn warn_on_new_drops(
    logger: &str,
    drops: &AsyncDrops,
    counters: &WriterCounters,
    warned_total: u64,
) -> u64 {
    let write_dropped = counters.write_dropped.load(Ordering::Relaxed);
    let total = drops.lagged + drops.queue_full + write_dropped;
    if total > warned_total {
        warn!(
            logger,
            new = total - warned_total,
            lagged = drops.lagged,
            queue_full = drops.queue_full,
            write_dropped,
            "logger dropped messages"
        );
    }
    total
}
