//! Bus → Zenoh → subscriber: the latency of the bridge's telemetry on loopback at 60 Hz (the
//! mocap rate of the paper's arena).
//!
//! The bridge (a Zenoh peer listening on TCP 127.0.0.1) and an operator's subscriber (a second
//! peer in the same process, connected to it; multicast scouting off) share the daemon's clock.
//! Each sample is an `OffboardSetpoint` whose `t_s` carries the clock reading just before it is
//! published on the bus; the subscriber parses the JSON and takes the clock again. So the
//! latency covers the bus's firehose, the bridge's JSON serialization, Zenoh's put, TCP on
//! loopback, Zenoh's delivery and the subscriber's JSON parse. A second stream at 1 kHz beside
//! it shows what the bridge does when the bus is busy (the vehicle's ATTITUDE, IMU-rate topics).
//!
//! Measured (release, 2 shared cores at load average about 4 from other builds; 60 s each):
//! setpoint 60 Hz p50 0.35 ms, p99 4.1 ms, max 13 ms, none lost; with a 1 kHz attitude stream
//! beside it p50 0.31 ms, p99 4.5 ms, max 30 ms, none lost.
//!
//! `cargo bench -p parcelgcs-actors --bench zenoh` runs 60 s at 60 Hz (3600 samples) and prints
//! percentiles; without `--bench` (as `cargo test --benches` runs it) a 2 s pass checks that the
//! path works. "lost" counts sequence numbers missing between the first and the last sample
//! received (the bridge's lag and Zenoh's drop-on-congestion together). Zenoh's stable API does not report the port of a `:0` listener, so the bridge
//! listens on a port the OS handed out a moment before.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use parcelgcs_actors::bus::{Attitude, OffboardSetpoint};
use parcelgcs_actors::supervisor::ActorCtx;
use parcelgcs_actors::zenoh_bridge::client::Remote;
use parcelgcs_actors::zenoh_bridge::{CommandTargets, ZenohBridge, session_config};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{ZenohConfig, ZenohMode};
use tokio_util::sync::CancellationToken;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A `[zenoh]` section as the daemon would have it (the file turns multicast scouting off).
fn config(listen: Option<u16>, connect: Option<u16>) -> ZenohConfig {
    let dir = std::env::temp_dir().join(format!("parcelgcs-zenoh-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{}.json5", listen.is_some()));
    std::fs::write(&file, r#"{ scouting: { multicast: { enabled: false } } }"#).unwrap();
    let endpoint = |p: u16| vec![format!("tcp/127.0.0.1:{p}")];
    ZenohConfig {
        mode: Some(ZenohMode::Peer),
        connect: connect.map(endpoint).unwrap_or_default(),
        listen: listen.map(endpoint).unwrap_or_default(),
        config_file: Some(file),
        vehicle_name: None,
    }
}

async fn run(rate_hz: f64, seconds: f64, busy_khz: bool) -> (Vec<f64>, usize) {
    let clock = Clock::new();
    let bus = Bus::new(clock, BusCapacity::default());
    let port = free_port();
    let bridge = ZenohBridge::new(
        "bench",
        session_config(&config(Some(port), None)).unwrap(),
        CommandTargets::default(),
    );
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "zenoh",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let bridge_task = tokio::spawn(async move { bridge.run(ctx).await.map_err(|e| e.to_string()) });
    let remote = Remote::open(session_config(&config(None, Some(port))).unwrap())
        .await
        .unwrap();
    remote
        .wait_alive("bench", "daemon", Duration::from_secs(10))
        .await
        .unwrap();
    let mut watch = remote.watch("bench", "/offboard/setpoint").await.unwrap();

    let total = (rate_hz * seconds).round() as usize;
    let publisher = {
        let bus = bus.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            // Runs until aborted, with a bound in case the reader stopped early.
            let mut sent = 0usize;
            loop {
                tick.tick().await;
                let t_s = clock.now() as f64 / 1e9;
                bus.publish(OffboardSetpoint {
                    t_s,
                    phase: "bench".into(),
                    position_ned_m: [1.0, 2.0, -3.0],
                    velocity_ned_m_s: [0.1, 0.2, 0.3],
                    acceleration_ned_m_s2: [0.0; 3],
                    yaw_rad: 0.5,
                    // The sequence number, exact in an f64: what tells a lost sample.
                    yaw_rate_rad_s: sent as f64,
                });
                sent += 1;
                if sent > total + 10 * rate_hz as usize {
                    return;
                }
            }
        })
    };
    let busy = busy_khz.then(|| {
        let bus = bus.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(1));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tick.tick().await;
                bus.publish(Attitude {
                    time_boot_ms: 0,
                    roll_rad: 0.01,
                    pitch_rad: 0.02,
                    yaw_rad: 0.03,
                    rollspeed_rad_s: 0.0,
                    pitchspeed_rad_s: 0.0,
                    yawspeed_rad_s: 0.0,
                });
            }
        })
    });

    let mut latencies_ms = Vec::with_capacity(total);
    let mut first_seq = None;
    let mut last_seq = 0.0;
    while latencies_ms.len() < total {
        let sample = tokio::time::timeout(Duration::from_secs(10), watch.next())
            .await
            .expect("a sample within 10 s")
            .expect("the session is open");
        let now_s = clock.now() as f64 / 1e9;
        let t_s = sample.json["t_s"].as_f64().unwrap();
        let seq = sample.json["yaw_rate_rad_s"].as_f64().unwrap();
        first_seq.get_or_insert(seq);
        last_seq = seq;
        latencies_ms.push((now_s - t_s) * 1e3);
    }
    let expected = (last_seq - first_seq.unwrap_or(last_seq)) as usize + 1;
    let lost = expected.saturating_sub(latencies_ms.len());
    publisher.abort();
    if let Some(b) = busy {
        b.abort();
    }
    cancel.cancel();
    bridge_task.await.unwrap().unwrap();
    remote.close().await.unwrap();
    latencies_ms.sort_by(|a, b| a.total_cmp(b));
    (latencies_ms, lost)
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let seconds = if full { 60.0 } else { 2.0 };
    println!(
        "Zenoh telemetry latency, bus publish -> subscriber JSON parsed, TCP 127.0.0.1, {seconds} s each"
    );
    println!(
        "{:<34} {:>8} {:>9} {:>9} {:>9} {:>6}",
        "stream", "samples", "p50 ms", "p99 ms", "max ms", "lost"
    );
    for (name, busy) in [
        ("setpoint 60 Hz", false),
        ("setpoint 60 Hz + attitude 1 kHz", true),
    ] {
        let (lat, lost) = run(60.0, seconds, busy).await;
        println!(
            "{:<34} {:>8} {:>9.3} {:>9.3} {:>9.3} {:>6}",
            name,
            lat.len(),
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            lat.last().copied().unwrap_or(f64::NAN),
            lost
        );
    }
}
