//! MCAP logger throughput: the highest sustained rate of ~100-byte messages it logs with zero
//! drops (issue 2's target: ≥ 200k msgs/s), through the whole path — bus firehose, queue, JSON
//! encoding, zstd chunks, file.
//!
//! For each offered rate a publisher puts `LocalPosition` messages (about 100 bytes of JSON each)
//! on the bus in bursts of 500 paced by a tokio interval, for a few seconds; the logger runs with
//! the default `[mcap]` settings (zstd, 1 MiB chunks, 65536-message queue) into a temporary
//! folder. The table shows what it wrote and dropped; the run ends with the highest rate that
//! dropped nothing.
//!
//!     cargo bench -p parcelgcs-actors --bench mcap_logger
//!
//! Measured on the 2-core development machine while other builds kept its load average near 8
//! (release build): the writer alone 243k msgs/s with zstd, 376k with none; end to end, zero drops
//! at 200k msgs/s offered, drops from 250k msgs/s on (one core's worth of writer is the limit).
//!
//! Options (after `--`): `--seconds N` per rate (default 3), `--rates 100000,200000,...`.

#![allow(clippy::expect_used)] // A benchmark that cannot set up should stop loudly.

use std::time::{Duration, Instant};

use std::sync::Arc;

use parcelgcs_actors::bus::{AnyMessage, LocalPosition, LoggerStats, Stamped};
use parcelgcs_actors::mcap_log;
use parcelgcs_actors::mcap_log::pipe::Sink;
use parcelgcs_actors::mcap_log::{FileSettings, McapSink, WriterCounters, create_new_file};
use parcelgcs_actors::supervisor::ActorCtx;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::sections::McapConfig;
use tokio_util::sync::CancellationToken;

/// Messages per burst: 500 every 2.5 ms at 200k msgs/s.
const BURST: u64 = 500;

struct Outcome {
    offered: u64,
    published: u64,
    seconds: f64,
    written: u64,
    dropped: u64,
    bytes: u64,
    drain_ms: f64,
}

fn message(i: u64) -> LocalPosition {
    // Values with a few significant digits, like real telemetry: ~100 bytes as JSON.
    LocalPosition {
        time_boot_ms: i as u32,
        x_m: (i % 1000) as f32 * 0.013,
        y_m: -((i % 777) as f32) * 0.021,
        z_m: -2.5 - (i % 13) as f32 * 0.1,
        vx_m_s: 0.25,
        vy_m_s: -0.125,
        vz_m_s: (i % 7) as f32 * 0.01,
    }
}

async fn one_rate(rate: u64, seconds: f64) -> Outcome {
    let dir = tempfile::tempdir().expect("tempdir");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "mcap",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let cfg = McapConfig {
        dir: dir.path().to_path_buf(),
        ..McapConfig::default()
    };
    let mut stats = bus.subscribe::<LoggerStats>();
    let logger = tokio::spawn(mcap_log::run(ctx, cfg, "bench".into()));

    let period = Duration::from_secs_f64(BURST as f64 / rate as f64);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let total = (rate as f64 * seconds) as u64;
    let start = Instant::now();
    let mut i = 0;
    while i < total {
        tick.tick().await;
        for _ in 0..BURST.min(total - i) {
            bus.publish(message(i));
            i += 1;
        }
    }
    let publish_s = start.elapsed().as_secs_f64();
    let drain = Instant::now();
    cancel.cancel();
    logger.await.expect("logger task").expect("logger ran");
    let drain_ms = drain.elapsed().as_secs_f64() * 1e3;
    let mut last = None;
    while let Some(s) = stats.try_recv() {
        last = Some(s.msg);
    }
    let last = last.expect("final counters");
    Outcome {
        offered: rate,
        published: i,
        seconds: publish_s,
        written: last.written,
        dropped: last.dropped,
        bytes: last.bytes,
        drain_ms,
    }
}

/// The writer alone on this thread (JSON encoding, chunking, compression, file): its capacity,
/// without the bus, the queue or the runtime.
fn writer_alone(compression: Option<mcap::Compression>, n: u64) -> (f64, u64) {
    let dir = tempfile::tempdir().expect("tempdir");
    let settings = FileSettings {
        dir: dir.path().to_path_buf(),
        vehicle: "bench".into(),
        run_start_wall_ns: 0,
        max_file_bytes: u64::MAX,
        max_file_duration_ns: u64::MAX,
        chunk_bytes: 1024 * 1024,
        compression,
        derive_pose: true,
    };
    let counters = Arc::new(WriterCounters::default());
    let mut sink = McapSink::new(
        settings,
        create_new_file(),
        Clock::new(),
        counters.clone(),
        0,
    );
    let start = Instant::now();
    for i in 0..n {
        sink.handle(AnyMessage::LocalPosition(Stamped {
            stamp_ns: i * 1000,
            msg: message(i),
        }));
    }
    sink.finish();
    let rate = n as f64 / start.elapsed().as_secs_f64();
    (
        rate,
        counters.bytes.load(std::sync::atomic::Ordering::Relaxed),
    )
}

fn main() {
    let mut seconds = 3.0;
    let mut rates: Vec<u64> = vec![100_000, 200_000, 300_000, 400_000, 500_000, 700_000];
    let args: Vec<String> = std::env::args().collect();
    let mut k = 1;
    while k < args.len() {
        match args[k].as_str() {
            "--seconds" if k + 1 < args.len() => {
                seconds = args[k + 1].parse().unwrap_or(seconds);
                k += 1;
            }
            "--rates" if k + 1 < args.len() => {
                rates = args[k + 1]
                    .split(',')
                    .filter_map(|r| r.parse().ok())
                    .collect();
                k += 1;
            }
            _ => {} // cargo bench passes --bench
        }
        k += 1;
    }
    println!("MCAP writer alone (one thread), LocalPosition + derived pose, 1 MiB chunks");
    println!("{:>12} {:>12} {:>10}", "compression", "msgs/s", "MB");
    for (name, c) in [("zstd", Some(mcap::Compression::Zstd)), ("none", None)] {
        let (rate, bytes) = writer_alone(c, 1_000_000);
        println!("{name:>12} {rate:>12.0} {:>10.1}", bytes as f64 / 1e6);
    }
    println!();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    println!("MCAP logger, LocalPosition (~100 B json), zstd, 1 MiB chunks, queue 65536");
    println!(
        "{:>10} {:>10} {:>11} {:>10} {:>8} {:>9} {:>9} {:>9}",
        "offered/s", "achieved/s", "published", "written", "dropped", "MB", "B/msg", "drain ms"
    );
    let mut best = None;
    for rate in rates {
        let o = rt.block_on(one_rate(rate, seconds));
        println!(
            "{:>10} {:>10.0} {:>11} {:>10} {:>8} {:>9.1} {:>9.1} {:>9.0}",
            o.offered,
            o.published as f64 / o.seconds,
            o.published,
            o.written,
            o.dropped,
            o.bytes as f64 / 1e6,
            o.bytes as f64 / o.written.max(1) as f64,
            o.drain_ms,
        );
        if o.dropped == 0 {
            best = Some(o.published as f64 / o.seconds);
        }
    }
    match best {
        Some(r) => println!("highest sustained rate with zero drops: {r:.0} msgs/s"),
        None => println!("every rate dropped messages"),
    }
}
