//! Vehicle link throughput: MAVLink decode + publish, the work the link does per received frame.
//!
//! Two rows:
//! - `in-process`: bytes of a realistic telemetry mix through the framer (CRC, decode), the link
//!   logic (telemetry to SI bus messages) and the bus (typed channel + firehose with a
//!   subscriber, as when the loggers run), on one thread, no sockets;
//! - `udp loopback`: a sender thread blasts single-frame datagrams at the running actor over
//!   127.0.0.1 as fast as it can; the actor decodes and publishes, a subscriber counts the frames
//!   that reached the bus. UDP may drop under overload: the table shows sent vs received.
//!
//!     cargo bench -p parcelgcs-actors --bench vehicle_link
//!
//! Without `--bench` (as `cargo test --benches` runs it) it does one short pass of each.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use parcelgcs_actors::bus::{Attitude, MavlinkFrame};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::vehicle::logic::{LinkLogic, LinkParams, Output, Publish};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, VehicleConfig};
use parcelgcs_protocols::mav::common::*;
use parcelgcs_protocols::mav::{Encoder, Framer};

fn telemetry_mix() -> Vec<Vec<u8>> {
    let mut enc = Encoder::new(1, 1, None);
    let msgs = [
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1234,
            roll: 0.01,
            pitch: -0.02,
            yaw: 1.5,
            rollspeed: 0.1,
            pitchspeed: 0.2,
            yawspeed: 0.3,
        }),
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1234,
            x: 1.0,
            y: 2.0,
            z: -2.0,
            vx: 0.1,
            vy: 0.2,
            vz: 0.0,
        }),
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            lat: 465_190_000,
            lon: 65_660_000,
            alt: 400_000,
            relative_alt: 2000,
            ..Default::default()
        }),
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            voltage_battery: 16000,
            ..Default::default()
        }),
    ];
    msgs.iter().map(|m| enc.encode(m, 0)).collect()
}

fn in_process(frames: u64) -> (u64, f64) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let bus = Bus::new(Clock::new(), BusCapacity::default());
        let mut all = bus.subscribe_all();
        let mix = telemetry_mix();
        let mut framer = Framer::new(None);
        let mut logic = LinkLogic::new(LinkParams::default(), 0);
        let t0 = Instant::now();
        let mut published = 0u64;
        for i in 0..frames {
            let bytes = &mix[(i % mix.len() as u64) as usize];
            for f in framer.decode_datagram(bytes).into_iter().flatten() {
                bus.publish(MavlinkFrame {
                    link: "vehicle".into(),
                    direction: parcelgcs_actors::bus::Direction::In,
                    system_id: f.system_id,
                    component_id: f.component_id,
                    msg_id: f.msg_id,
                    bytes: f.raw.clone(),
                });
                for o in logic.on_frame(&f, i) {
                    if let Output::Publish(Publish::Attitude(a)) = o {
                        bus.publish::<Attitude>(a);
                    }
                    published += 1;
                }
            }
            // Keep the firehose subscriber drained, as a logger would.
            while all.try_recv().is_some() {}
        }
        (published, t0.elapsed().as_secs_f64())
    })
}

/// Offers `frames` datagrams at `rate` per second (bursts of 20, paced), returns what reached the
/// bus.
fn udp_loopback(frames: u64, rate: u64) -> (u64, u64, f64) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let bus = Bus::new(
            Clock::new(),
            BusCapacity {
                per_topic: 1 << 16,
                firehose: 1 << 10,
            },
        );
        let mut cfg = VehicleConfig::new(MavAddress::UdpIn(([127, 0, 0, 1], 0).into()));
        cfg.timesync_rate_hz = 0.0;
        let (link, handle) = VehicleLink::new(cfg, Vec::new());
        let link = Arc::new(link);
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        sup.spawn("vehicle", Stage::Link, Restart::Never, false, move |ctx| {
            let link = link.clone();
            async move { link.run(ctx).await }
        });
        let addr = handle.local_addr().await.unwrap();
        let mut sub = bus.subscribe::<MavlinkFrame>();
        let mix = telemetry_mix();
        let sender = std::thread::spawn(move || {
            let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            let start = Instant::now();
            for i in 0..frames {
                if i % 20 == 0 {
                    let due = start + Duration::from_secs_f64(i as f64 / rate as f64);
                    while Instant::now() < due {
                        std::thread::yield_now();
                    }
                }
                let _ = s.send_to(&mix[(i % mix.len() as u64) as usize], addr);
            }
        });
        let t0 = Instant::now();
        let mut got = 0u64;
        while got < frames {
            match tokio::time::timeout(Duration::from_millis(500), sub.recv()).await {
                Ok(Ok(_)) => got += 1,
                _ => break,
            }
        }
        let secs = t0.elapsed().as_secs_f64();
        sender.join().unwrap();
        sup.shutdown(Duration::from_secs(1)).await;
        (frames, got, secs)
    })
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let n = if full { 2_000_000 } else { 20_000 };
    println!("| path | frames | seconds | frames/s |");
    println!("|---|---|---|---|");
    let (published, secs) = in_process(n);
    println!(
        "| in-process decode + publish | {n} | {secs:.3} | {:.0} |",
        n as f64 / secs
    );
    assert!(published > 0);
    let rates: &[u64] = if full {
        &[1_000, 10_000, 50_000, 100_000, 200_000]
    } else {
        &[1_000]
    };
    for &rate in rates {
        let m = if full { rate * 3 } else { 200 };
        let (sent, got, secs) = udp_loopback(m, rate);
        println!(
            "| udp loopback, offered {rate}/s: received {got} of {sent} ({} lost) | {got} | {secs:.3} | {:.0} |",
            sent - got,
            got as f64 / secs
        );
    }
}
