//! iceoryx2 sample latency, publish → receive in another process.
//!
//! A subscriber process (this binary re-run with `--subscriber`) opens the pose service as a
//! local reader would, polls it (iceoryx2's publish-subscribe has no wake-up; the reader yields
//! between empty polls) and reports, for each sample, its receipt time minus the time the
//! sample carries, both read from the wall clock (`CLOCK_REALTIME`, one clock for both
//! processes). Two paths are timed:
//! - `iceoryx2`: this process loans a `PoseSample`, writes the send time into it and sends it;
//!   the library's own cost (loan, write in shared memory, send, receive).
//! - `daemon`: a `MocapPose` stamped now is published on the bus and travels through the
//!   iceoryx2 actor (bus subscription → bounded queue → publisher thread → loan/send), on a
//!   two-worker tokio runtime as the daemon runs; its `capture_wall_ns` is the publish time.
//!
//! `cargo bench -p parcelgcs-actors --bench iox` runs the full measurement; without `--bench` in
//! the arguments (`cargo test --benches`) one quick pass checks that it works.
//!
//! Measured (release, 2-core machine shared with other engineers' builds, load average ~4.5):
//!
//! | path | rate | n | p50 | p99 | max | lost |
//! | --- | --- | --- | --- | --- | --- | --- |
//! | iceoryx2 | 60 Hz | 600 | 16 µs | 4.0 ms | 17 ms | 0 |
//! | iceoryx2 | 1 kHz | 5000 | 9 µs | 4.0 ms | 5.8 ms | 0 |
//! | daemon | 60 Hz | 600 | 90 µs | 3.9 ms | 4.1 ms | 0 |
//! | daemon | 1 kHz | 5000 | 46 µs | 4.6 ms | 24 ms | 0 |
//!
//! The p50 is the path's cost (the daemon adds the bus hop, the queue to the publisher thread
//! and that thread's wake-up to iceoryx2's own ~10 µs); the p99 and max are the polling reader
//! and the publishing threads waiting for a core while others compile, i.e. the scheduler's
//! 4 ms tick, not iceoryx2.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::*;
use parcelgcs_actors::bus::MocapPose;
use parcelgcs_actors::iox::{self, PoseSample};
use parcelgcs_actors::supervisor::ActorCtx;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::Iceoryx2Config;
use tokio_util::sync::CancellationToken;

/// Samples sent before the timed ones: the publisher meets the new subscriber on a send, and
/// the first samples also pay for page faults in fresh shared memory.
const WARMUP: usize = 20;

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

fn settings(prefix: &str) -> Iceoryx2Config {
    Iceoryx2Config {
        service_prefix: prefix.into(),
        // Deep enough that a reader descheduled for a few ms at 1 kHz loses nothing.
        subscriber_buffer: 256,
        ..Iceoryx2Config::default()
    }
}

fn main() {
    set_log_level_from_env_or(iox::DEFAULT_LOG_LEVEL);
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--subscriber") {
        subscriber(&args[2], args[3].parse().unwrap());
        return;
    }
    let full = args.iter().any(|a| a == "--bench");
    let runs: &[(&str, f64, usize)] = if full {
        &[
            ("iceoryx2", 60.0, 600),
            ("iceoryx2", 1000.0, 5000),
            ("daemon", 60.0, 600),
            ("daemon", 1000.0, 5000),
        ]
    } else {
        &[("iceoryx2", 1000.0, 50), ("daemon", 1000.0, 50)]
    };
    println!(
        "iceoryx2 pose sample latency, publish -> receive in another process (polling reader)"
    );
    println!(
        "{:>9} {:>8} {:>7} {:>9} {:>9} {:>9} {:>6}",
        "path", "rate Hz", "n", "p50 µs", "p99 µs", "max µs", "lost"
    );
    for (i, &(path, rate, n)) in runs.iter().enumerate() {
        let prefix = format!("parcelgcs-bench/{}-{i}", std::process::id());
        let lat = run(path, &prefix, rate, n);
        let lost = n - lat.len();
        let mut sorted = lat;
        sorted.sort_unstable();
        let pct = |p: f64| {
            sorted
                .get(((sorted.len() as f64 - 1.0) * p).round() as usize)
                .map(|ns| *ns as f64 / 1000.0)
                .unwrap_or(f64::NAN)
        };
        println!(
            "{path:>9} {rate:>8.0} {n:>7} {:>9.1} {:>9.1} {:>9.1} {lost:>6}",
            pct(0.5),
            pct(0.99),
            pct(1.0)
        );
    }
}

/// One measurement: starts the subscriber, sends `n` timed samples at `rate`, returns the
/// latencies (ns) the subscriber saw.
fn run(path: &str, prefix: &str, rate: f64, n: usize) -> Vec<u64> {
    let service = iox::service_name(prefix, "bench", iox::POSE_SERVICE);
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(exe)
        .args(["--subscriber", &service, &(n + WARMUP).to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // The reader creates the service if it is first (open_or_create on both sides).
    assert_eq!(lines.next().unwrap().unwrap(), "ready");
    let period = Duration::from_secs_f64(1.0 / rate);
    let cfg = settings(prefix);
    let total = n + WARMUP;
    let line = if path == "iceoryx2" {
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let name: ServiceName = service.as_str().try_into().unwrap();
        let publisher = open(&node, &cfg, &name)
            .publisher_builder()
            .create()
            .unwrap();
        let start = std::time::Instant::now();
        for k in 0..total {
            let due = start + period * k as u32;
            std::thread::sleep(due.saturating_duration_since(std::time::Instant::now()));
            let sample = publisher.loan_uninit().unwrap();
            let sample = sample.write_payload(PoseSample {
                capture_wall_ns: wall_ns(),
                frame_number: k as i32,
                ..PoseSample::default()
            });
            sample.send().unwrap();
        }
        lines.next().unwrap().unwrap()
    } else {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let clock = Clock::new();
            let bus = Bus::new(clock, BusCapacity::default());
            let cancel = CancellationToken::new();
            let ctx = ActorCtx {
                name: iox::NAME,
                bus: bus.clone(),
                cancel: cancel.clone(),
                restarts: 0,
            };
            let actor = tokio::spawn(iox::run(ctx, cfg.clone(), "bench".into()));
            // The reader's report comes once it has every sample (or gave up).
            let report = tokio::task::spawn_blocking(move || lines.next().unwrap().unwrap());
            let mut tick = tokio::time::interval(period);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
            for k in 0..total {
                tick.tick().await;
                bus.publish(MocapPose {
                    body: "bench".into(),
                    body_id: 1,
                    frame_number: k as i32,
                    capture_ns: clock.now(),
                    latency_ns: 0,
                    position_ned_m: [0.0; 3],
                    orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
                    mean_error_m: 0.0,
                });
            }
            let line = report.await.unwrap();
            cancel.cancel();
            actor.await.unwrap().unwrap();
            line
        })
    };
    drop(child.stdin.take());
    let _ = child.wait();
    let mut lat: Vec<(i32, u64)> = line
        .split_whitespace()
        .filter_map(|w| {
            let (k, ns) = w.split_once(':')?;
            Some((k.parse().ok()?, ns.parse().ok()?))
        })
        .collect();
    lat.retain(|(k, _)| *k as usize >= WARMUP);
    lat.into_iter().map(|(_, ns)| ns).collect()
}

fn open(
    node: &Node<ipc::Service>,
    cfg: &Iceoryx2Config,
    name: &ServiceName,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, PoseSample, ()> {
    node.service_builder(name)
        .publish_subscribe::<PoseSample>()
        .history_size(cfg.history_size)
        .subscriber_max_buffer_size(cfg.subscriber_buffer)
        .max_subscribers(cfg.max_subscribers)
        .max_publishers(iox::MAX_PUBLISHERS)
        .enable_safe_overflow(true)
        .open_or_create()
        .unwrap()
}

/// The reader: receives `count` samples (or gives up 10 s after the last), then prints
/// `frame:latency_ns` pairs on one line.
fn subscriber(service: &str, count: usize) {
    let prefix = service
        .rsplitn(3, '/')
        .nth(2)
        .unwrap_or("parcelgcs")
        .to_owned();
    let cfg = settings(&prefix);
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name: ServiceName = service.try_into().unwrap();
    let sub = open(&node, &cfg, &name)
        .subscriber_builder()
        .create()
        .unwrap();
    println!("ready");
    std::io::stdout().flush().unwrap();
    let mut out = Vec::with_capacity(count);
    let mut last = std::time::Instant::now();
    while out.len() < count && last.elapsed() < Duration::from_secs(10) {
        match sub.receive().unwrap() {
            Some(s) => {
                let now = wall_ns();
                let p = s.payload();
                out.push(format!(
                    "{}:{}",
                    p.frame_number,
                    now.saturating_sub(p.capture_wall_ns)
                ));
                last = std::time::Instant::now();
            }
            None => std::thread::yield_now(),
        }
    }
    println!("{}", out.join(" "));
}
