//! Probes of the performance report (`benches/report.rs`): each plays both ends of a relay that
//! runs in another process, and times what goes through it on its own monotonic clock.
//!
//! - [`mocap_probe`] plays Motive (answers NAT_CONNECT and MODELDEF, streams NatNet 4.1
//!   FRAMEOFDATA at a rate with one rigid body, "parcel", id 1) and the vehicle (receives
//!   ODOMETRY). Frame k carries k in the body's x; the relay's ODOMETRY x names the frame, so
//!   each answer is matched to its frame whatever the relay's order or losses.
//! - [`forward_probe`] sends MAVLink ATTITUDE frames (k in `time_boot_ms`) to a forwarder's input
//!   and receives them at its output.
//!
//! Both send warm-up frames until the first answer comes back (the relay is up and its path
//! open), then measure the next `frames`; answers still missing 300 ms after the last send are
//! lost. Known limit: the relay's input port must be known before the relay starts for
//! [`forward_probe`], so [`free_udp_port`] picks one by binding port 0 and closing it — a port
//! another process could take in between (a bench, not a test, so a rare retry is acceptable).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use parcelgcs_protocols::mav::common::{ATTITUDE_DATA, MavMessage};
use parcelgcs_protocols::mav::{Encoder, Framer};
use parcelgcs_protocols::natnet::{
    self, ConnectionInfo, FrameOfData, FrameParams, Message, ModelDef, RigidBody,
    RigidBodyDescription, ServerInfo, Version,
};
use tokio::net::UdpSocket;

/// How long the probe sends warm-up frames before it gives the relay up as not working.
pub const WARMUP_LIMIT: Duration = Duration::from_secs(30);

/// Time after the last measured frame that an answer may still arrive before it counts as lost.
const GRACE: Duration = Duration::from_millis(300);

/// Latency through a relay, microseconds, over the measured frames.
#[derive(Debug, Clone, Copy)]
pub struct Latency {
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Measured frames that got no answer.
    pub lost: u64,
    /// Measured frames.
    pub frames: u64,
}

impl Latency {
    fn from(
        sent: &[Option<Instant>],
        got: &[Option<Instant>],
        first: usize,
        frames: usize,
    ) -> Self {
        let mut lat = Vec::with_capacity(frames);
        let mut lost = 0;
        for j in first..first + frames {
            match (
                sent.get(j).copied().flatten(),
                got.get(j).copied().flatten(),
            ) {
                (Some(s), Some(g)) => lat.push(g.saturating_duration_since(s).as_secs_f64() * 1e6),
                (Some(_), None) => lost += 1,
                _ => {}
            }
        }
        lat.sort_by(f64::total_cmp);
        let pct = |p: f64| {
            if lat.is_empty() {
                f64::NAN
            } else {
                lat[((lat.len() - 1) as f64 * p).round() as usize]
            }
        };
        Self {
            p50_us: pct(0.5),
            p99_us: pct(0.99),
            max_us: pct(1.0),
            lost,
            frames: frames as u64,
        }
    }
}

/// A free UDP port on 127.0.0.1, by binding port 0 and closing the socket (see the module's
/// known limit).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn current_thread() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// Plays Motive and the vehicle. `start(motive_command, vehicle)` starts the relay (Motive's
/// command address to connect to, the vehicle's MAVLink address to send ODOMETRY to); the probe
/// then streams `frames` measured frames at `rate_hz` after the warm-up. `None` when the relay
/// never answered within [`WARMUP_LIMIT`].
pub fn mocap_probe(
    rate_hz: f64,
    frames: usize,
    start: impl FnOnce(SocketAddr, SocketAddr),
) -> Option<Latency> {
    current_thread().block_on(async move {
        let natnet_sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
        let mav_sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut info = Vec::new();
        natnet::encode_server_info(
            &ServerInfo {
                app_name: "Motive".into(),
                app_version: Version::new(3, 1, 0, 0),
                natnet_version: Version::V4_1,
                connection: Some(ConnectionInfo {
                    clock_frequency_hz: 10_000_000,
                    data_port: 0,
                    multicast: false,
                    multicast_group: natnet::DEFAULT_MULTICAST_GROUP,
                }),
            },
            &mut info,
        )
        .unwrap();
        let mut def = Vec::new();
        natnet::encode_model_def(
            &ModelDef {
                rigid_bodies: vec![RigidBodyDescription {
                    name: "parcel".into(),
                    id: 1,
                    parent_id: -1,
                    ..RigidBodyDescription::default()
                }],
                ..ModelDef::default()
            },
            Version::V4_1,
            &mut def,
        )
        .unwrap();
        start(
            natnet_sock.local_addr().unwrap(),
            mav_sock.local_addr().unwrap(),
        );
        // Commands: the client that connected last gets the frames (unicast).
        let (client_tx, mut client_rx) = tokio::sync::watch::channel(None::<SocketAddr>);
        let cmd = natnet_sock.clone();
        let commands = tokio::spawn(async move {
            let mut buf = vec![0u8; 4096];
            loop {
                let Ok((n, from)) = cmd.recv_from(&mut buf).await else {
                    return;
                };
                match natnet::decode(&buf[..n], Version::V4_1) {
                    Ok(Message::Connect(_)) => {
                        client_tx.send_replace(Some(from));
                        let _ = cmd.send_to(&info, from).await;
                    }
                    Ok(Message::RequestModelDef) => {
                        let _ = cmd.send_to(&def, from).await;
                    }
                    _ => {}
                }
            }
        });
        let connected = tokio::time::timeout(WARMUP_LIMIT, client_rx.wait_for(|c| c.is_some()))
            .await
            .ok()
            .and_then(|r| r.ok().and_then(|c| *c));
        let client = connected?;
        let t0 = Instant::now();
        let ticks = move || (t0.elapsed().as_nanos() / 100) as u64 + 1_000_000;
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let warmup_max = (WARMUP_LIMIT.as_secs_f64() * rate_hz) as usize;
        let total = frames + warmup_max + 2;
        let mut sent_at: Vec<Option<Instant>> = vec![None; total + 1];
        let mut got_at: Vec<Option<Instant>> = vec![None; total + 1];
        let mut ticker = tokio::time::interval(period);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut framer = Framer::new(None);
        let mut mbuf = vec![0u8; 65_536];
        let mut out = Vec::with_capacity(512);
        let mut k = 0usize;
        let mut first: Option<usize> = None;
        let mut done: Option<Instant> = None;
        loop {
            tokio::select! {
                _ = ticker.tick(), if done.is_none() => {
                    k += 1;
                    let t = ticks();
                    let f = FrameOfData {
                        frame_number: k as i32,
                        rigid_bodies: vec![RigidBody {
                            id: 1,
                            position: [k as f32, 1.0, 0.5],
                            orientation: [0.0, 0.0, 0.0, 1.0],
                            mean_error: 0.0003,
                            params: 1,
                        }],
                        camera_mid_exposure_ticks: t.saturating_sub(10_000),
                        camera_data_received_ticks: t.saturating_sub(5_000),
                        transmit_ticks: t,
                        params: FrameParams(0),
                        ..FrameOfData::default()
                    };
                    out.clear();
                    natnet::encode_frame(&f, Version::V4_1, &mut out).unwrap();
                    if let Some(slot) = sent_at.get_mut(k) {
                        *slot = Some(Instant::now());
                    }
                    let _ = natnet_sock.send_to(&out, client).await;
                    if first.is_some_and(|f| k >= f + frames) || k >= total {
                        done = Some(Instant::now());
                    }
                }
                r = mav_sock.recv(&mut mbuf) => {
                    let now = Instant::now();
                    let Ok(n) = r else { continue };
                    for fr in framer.decode_datagram(&mbuf[..n]).into_iter().flatten() {
                        if let Some(MavMessage::ODOMETRY(o)) = fr.message.as_ref() {
                            // A NaN or negative x saturates to 0, which names no frame.
                            let j = o.x as usize;
                            if let Some(slot) = got_at.get_mut(j) && slot.is_none() {
                                *slot = Some(now);
                            }
                            first.get_or_insert(k + 1);
                        }
                    }
                }
                _ = tokio::time::sleep(GRACE), if done.is_some() => break,
            }
            if done.is_some_and(|t| t.elapsed() > GRACE) {
                break;
            }
        }
        commands.abort();
        let first = first?;
        Some(Latency::from(&sent_at, &got_at, first, frames))
    })
}

/// Sends ATTITUDE at `rate_hz` to `input` (the forwarder's input, from the vehicle's side, as
/// system 1 component 1) and receives at its output. `start(output)` starts the forwarder: the
/// probe's receiving address, where it must send what comes in on `input`.
pub fn forward_probe(
    rate_hz: f64,
    frames: usize,
    input: SocketAddr,
    start: impl FnOnce(SocketAddr),
) -> Option<Latency> {
    current_thread().block_on(async move {
        let tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        start(rx.local_addr().unwrap());
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let warmup_max = (WARMUP_LIMIT.as_secs_f64() * rate_hz) as usize;
        let total = frames + warmup_max + 2;
        let mut sent_at: Vec<Option<Instant>> = vec![None; total + 1];
        let mut got_at: Vec<Option<Instant>> = vec![None; total + 1];
        let mut ticker = tokio::time::interval(period);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut encoder = Encoder::new(1, 1, None);
        let mut framer = Framer::new(None);
        let mut buf = vec![0u8; 65_536];
        let mut drain = vec![0u8; 65_536];
        let mut k = 0usize;
        let mut first: Option<usize> = None;
        let mut done: Option<Instant> = None;
        loop {
            tokio::select! {
                _ = ticker.tick(), if done.is_none() => {
                    k += 1;
                    let msg = MavMessage::ATTITUDE(ATTITUDE_DATA {
                        time_boot_ms: k as u32,
                        roll: 0.01,
                        pitch: -0.02,
                        yaw: 1.5,
                        ..ATTITUDE_DATA::default()
                    });
                    let bytes = encoder.encode(&msg, 0);
                    if let Some(slot) = sent_at.get_mut(k) {
                        *slot = Some(Instant::now());
                    }
                    // Refused until the forwarder listens: that is the warm-up.
                    let _ = tx.send_to(&bytes, input).await;
                    if first.is_some_and(|f| k >= f + frames) || k >= total {
                        done = Some(Instant::now());
                    }
                }
                r = rx.recv(&mut buf) => {
                    let now = Instant::now();
                    let Ok(n) = r else { continue };
                    for fr in framer.decode_datagram(&buf[..n]).into_iter().flatten() {
                        if let Some(MavMessage::ATTITUDE(a)) = fr.message.as_ref() {
                            let j = a.time_boot_ms as usize;
                            if let Some(slot) = got_at.get_mut(j) && slot.is_none() {
                                *slot = Some(now);
                            }
                            first.get_or_insert(k + 1);
                        }
                    }
                }
                // What the forwarder sends back to the vehicle's side (its heartbeats): drained.
                _ = tx.recv(&mut drain) => {}
                _ = tokio::time::sleep(GRACE), if done.is_some() => break,
            }
            if done.is_some_and(|t| t.elapsed() > GRACE) {
                break;
            }
        }
        let first = first?;
        Some(Latency::from(&sent_at, &got_at, first, frames))
    })
}

/// The floor relay: one blocking socket, one thread; connects to Motive at `motive`, copies the
/// first body's x of each FRAMEOFDATA into an ODOMETRY and sends it to `vehicle`. Nothing else
/// (no parsing beyond the one field, no bus, no task hop): the machine's own cost of a wake-up
/// and two UDP hops. Runs until the socket fails.
pub fn floor_relay(motive: SocketAddr, vehicle: SocketAddr) {
    /// Offset of the first rigid body's x in a NatNet 4.1 FRAMEOFDATA with no marker sets and no
    /// legacy markers: header (4), frame number (4), marker-set count and size (8), legacy
    /// count and size (8), rigid-body count and size (8), the body's id (4).
    const FIRST_BODY_X: usize = 36;
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut hello = Vec::new();
    natnet::encode_connect(&natnet::ConnectRequest::ping(Version::V4_1), &mut hello).unwrap();
    sock.send_to(&hello, motive).unwrap();
    let mut encoder = Encoder::new(255, 190, None);
    let mut buf = vec![0u8; 65_536];
    loop {
        let Ok(n) = sock.recv(&mut buf) else {
            return;
        };
        let Some(x) = buf
            .get(FIRST_BODY_X..FIRST_BODY_X + 4)
            .filter(|_| n >= FIRST_BODY_X + 4 && buf.first() == Some(&7))
        else {
            continue;
        };
        let x = f32::from_le_bytes([x[0], x[1], x[2], x[3]]);
        let msg = MavMessage::ODOMETRY(parcelgcs_protocols::mav::common::ODOMETRY_DATA {
            x,
            ..Default::default()
        });
        if sock.send_to(&encoder.encode(&msg, 0), vehicle).is_err() {
            return;
        }
    }
}
