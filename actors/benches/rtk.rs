//! RTCM byte in → GPS_RTCM_DATA out: the latency of the whole relay path on loopback.
//!
//! A TCP client plays the base station and writes one RTCM3 frame at a time into the relay's
//! `tcpin:` source; the relay frames, checks and fragments it and hands the messages to the real
//! vehicle link, which encodes MAVLink 2 and sends UDP datagrams to a socket playing the vehicle.
//! The latency of a frame is from just before its first byte is written to the arrival of its
//! last GPS_RTCM_DATA datagram. Frame sizes cycle through one epoch of the simulator's base
//! (1005 and four MSM7, 25 to 275 bytes: one to two messages each).
//!
//! `cargo bench -p parcelgcs-actors --bench rtk` runs 5000 frames and prints percentiles; without
//! `--bench` (as `cargo test --benches` runs it) one short pass checks that the path works.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use parcelgcs_actors::rtk::RtkRelay;
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, RtkConfig, RtkSource, VehicleConfig};
use parcelgcs_protocols::rtcm::encode_frame;
use parcelgcs_protocols::rtcm::gps_rtcm::Fragmenter;
use tokio::io::AsyncWriteExt;

/// GPS_RTCM_DATA's message id (common.xml).
const GPS_RTCM_DATA_ID: u32 = 233;

/// Frame sizes of one epoch of `sim::sitl::rtk_base` (1005, GPS/GLONASS/Galileo/BeiDou MSM7).
const EPOCH_FRAME_LENS: [usize; 5] = [25, 275, 206, 228, 206];

fn frame(number: u16, frame_len: usize, salt: usize) -> Vec<u8> {
    let len = frame_len - 6;
    let mut payload: Vec<u8> = (0..len).map(|i| (i * 31 + salt) as u8).collect();
    payload[0] = (number >> 4) as u8;
    payload[1] = (((number & 0x0F) << 4) as u8) | (payload[1] & 0x0F);
    encode_frame(&payload).unwrap()
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let frames_to_send = if full { 5000 } else { 25 };

    let vehicle = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let (link, handle) = VehicleLink::new(
        VehicleConfig::new(MavAddress::UdpOut(vehicle.local_addr().unwrap())),
        Vec::new(),
    );
    let link = Arc::new(link);
    let mut cfg = RtkConfig::new(RtkSource::TcpServer("127.0.0.1:0".parse().unwrap()));
    cfg.reconnect_initial_ms = 10;
    let relay = Arc::new(RtkRelay::new(cfg, Arc::new(handle)));
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let l = link.clone();
        async move { l.run(ctx).await }
    });
    let r = relay.clone();
    sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
        let r = r.clone();
        async move { r.run(ctx).await }
    });
    let addr = relay.local_addr().await.unwrap();
    let mut base = tokio::net::TcpStream::connect(addr).await.unwrap();
    base.set_nodelay(true).unwrap();

    let numbers = [1005u16, 1077, 1087, 1097, 1127];
    let mut latencies = Vec::with_capacity(frames_to_send);
    let mut buf = [0u8; 2048];
    for i in 0..frames_to_send {
        let k = i % EPOCH_FRAME_LENS.len();
        let f = frame(numbers[k], EPOCH_FRAME_LENS[k], i);
        let expected = Fragmenter::message_count(f.len());
        let t0 = Instant::now();
        base.write_all(&f).await.unwrap();
        let mut seen = 0;
        while seen < expected {
            let n = tokio::time::timeout(Duration::from_secs(5), vehicle.recv(&mut buf))
                .await
                .expect("the relay delivers within 5 s")
                .unwrap();
            // MAVLink 2: 0xFD, len, incompat, compat, seq, sys, comp, msgid (3 bytes LE).
            if n >= 10 && buf[0] == 0xFD {
                let id = u32::from(buf[7]) | (u32::from(buf[8]) << 8) | (u32::from(buf[9]) << 16);
                if id == GPS_RTCM_DATA_ID {
                    seen += 1;
                }
            }
        }
        latencies.push(t0.elapsed());
    }
    sup.shutdown(Duration::from_secs(2)).await;

    latencies.sort();
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    println!("rtk relay latency, RTCM frame written -> last GPS_RTCM_DATA datagram received");
    println!("frames  p50_us  p90_us  p99_us  max_us");
    println!(
        "{:>6}  {:>6.0}  {:>6.0}  {:>6.0}  {:>6.0}",
        latencies.len(),
        us(percentile(&latencies, 0.5)),
        us(percentile(&latencies, 0.9)),
        us(percentile(&latencies, 0.99)),
        us(*latencies.last().unwrap()),
    );
}
