//! NatNet datagram in → ODOMETRY datagram out, timed from outside.
//!
//! A separate probe process (this binary re-run with `--probe`) plays Motive: it answers
//! NAT_CONNECT and MODELDEF, streams FRAMEOFDATA (NatNet 4.1) at a rate with a number of rigid
//! bodies, and listens as the vehicle for the ODOMETRY that comes back, matching each to its
//! frame by the frame number carried in the selected body's x coordinate. Latency is the probe's
//! send to the probe's receipt, both on its own monotonic clock.
//!
//! The daemon side is the real path: the mocap actor and the vehicle link under the supervisor,
//! on a two-worker tokio runtime as the daemon runs, with the bus and its firehose subscribed (as
//! the loggers would be). In the same run, on the same runtime, a minimal floor relay (receive a
//! frame, copy one number into an ODOMETRY datagram, send; nothing else) gives the machine's own
//! cost of two wake-ups and two UDP hops, and the daemon is reported as a ratio to it.
//! CPU and RSS of this process are sampled over the 60 Hz daemon phase.
//!
//! Each scenario runs three variants: the floor relay, the daemon as it runs (ODOMETRY through the
//! vehicle link's priority lane, written to the vehicle socket from the mocap task), and the
//! daemon with the lane forced to queue for the link's loop (`set_direct_lane(false)`: the task
//! hop the lane removes, kept to compare against). The variants run in interleaved rounds and
//! each variant's samples are pooled, so all three see the same mix of the machine's load.
//!
//! `cargo bench -p parcelgcs-actors --bench mocap -- --bench` runs the full measurement (4 rounds
//! of 5 s per variant); without `--bench` in the arguments (`cargo test --benches`) one quick
//! pass checks it works.
//!
//! Measured (release, 2-core machine shared with other builds, load average ~3.5):
//!
//! | scenario | variant | p50 µs | p99 µs | max µs | p50 × | p99 × | lost |
//! |---|---|---|---|---|---|---|---|
//! | 60 Hz × 1 | floor relay | 79.2 | 631.1 | 23238.9 | 1.00 | 1.00 | 0 |
//! | 60 Hz × 1 | daemon (direct lane) | 88.1 | 675.5 | 1623.7 | 1.11 | 1.07 | 0 |
//! | 60 Hz × 1 | daemon, queued lane | 126.3 | 956.5 | 3492.6 | 1.60 | 1.52 | 0 |
//! | 1 kHz × 32 | floor relay | 38.0 | 398.3 | 7632.2 | 1.00 | 1.00 | 0 |
//! | 1 kHz × 32 | daemon (direct lane) | 47.2 | 431.7 | 6431.3 | 1.24 | 1.08 | 0 |
//! | 1 kHz × 32 | daemon, queued lane | 65.5 | 583.3 | 5415.5 | 1.73 | 1.46 | 0 |
//!
//! At 60 Hz the daemon process used 0.76 % of one core, RSS 22.3 MB. The direct write wins: the
//! queued lane has the same task hop as the mailbox path before the lane existed (whose binary,
//! run in the same session, gave 1.73× at 60 Hz p50). Max values are scheduling noise of the
//! shared machine; before the rounds were interleaved, single 20 s runs of the direct lane gave
//! 1.10× to 1.40× at 60 Hz p50, so one run's ratio is not to be read to the second decimal.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use parcelgcs_actors::mocap::MocapActor;
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, MocapConfig, MocapMode, VehicleConfig};
use parcelgcs_protocols::mav::common::{MavMessage, ODOMETRY_DATA};
use parcelgcs_protocols::mav::{Encoder, Framer};
use parcelgcs_protocols::natnet::{
    self, ConnectionInfo, FrameOfData, FrameParams, Message, ModelDef, RigidBody,
    RigidBodyDescription, ServerInfo, Version,
};
use tokio::net::UdpSocket;

/// Offset of the first rigid body's x in a NatNet 4.1 FRAMEOFDATA datagram with no marker sets
/// and no legacy markers: header (4), frame number (4), marker-set count and size (8), legacy
/// count and size (8), rigid-body count and size (8), the body's id (4).
const FIRST_BODY_X: usize = 36;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--probe") {
        let rate: f64 = args[2].parse().unwrap();
        let bodies: usize = args[3].parse().unwrap();
        let frames: usize = args[4].parse().unwrap();
        probe(rate, bodies, frames);
        return;
    }
    let full = args.iter().any(|a| a == "--bench");
    // Per variant and scenario: `rounds` rounds of `secs`, interleaved (floor, daemon, queued lane,
    // floor, ...) so that all three see the same mix of the machine's changing load; the
    // samples of a variant's rounds are pooled before the percentiles are taken.
    let (secs, rounds) = if full { (5.0, 4) } else { (0.5, 1) };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    println!(
        "mocap: NatNet datagram in → ODOMETRY datagram out, probe process playing Motive \
         ({rounds} interleaved rounds of {secs} s per variant)"
    );
    println!(
        "{:<36} {:>10} {:>10} {:>10} {:>7} {:>8} {:>8}",
        "scenario", "p50 µs", "p99 µs", "max µs", "lost", "p50 ×", "p99 ×"
    );
    for (rate, bodies) in [(60.0, 1usize), (1000.0, 32)] {
        let frames = ((rate * secs) as usize).max(20);
        let (mut floor, mut direct, mut queued) =
            (Samples::default(), Samples::default(), Samples::default());
        let (mut cpu_s, mut wall) = (0.0, 0.0);
        for _ in 0..rounds {
            floor.add(rt.block_on(run_floor(rate, bodies, frames)));
            let cpu0 = cpu_ticks();
            let t0 = Instant::now();
            direct.add(rt.block_on(run_daemon(rate, bodies, frames, true)));
            cpu_s += (cpu_ticks() - cpu0) as f64 / clock_ticks_per_s();
            wall += t0.elapsed().as_secs_f64();
            queued.add(rt.block_on(run_daemon(rate, bodies, frames, false)));
        }
        let (floor, direct, queued) = (floor.latency(), direct.latency(), queued.latency());
        let name = format!("{rate} Hz × {bodies}");
        for (label, r) in [
            ("floor relay", &floor),
            ("daemon", &direct),
            ("daemon queued lane", &queued),
        ] {
            let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
            let (x50, x99) = if label == "floor relay" {
                (1.0, 1.0)
            } else {
                (ratio(r.p50, floor.p50), ratio(r.p99, floor.p99))
            };
            println!(
                "{:<36} {:>10.1} {:>10.1} {:>10.1} {:>7} {:>8.2} {:>8.2}",
                format!("{name} {label}"),
                r.p50,
                r.p99,
                r.max,
                r.lost,
                x50,
                x99
            );
        }
        if rate == 60.0 {
            println!(
                "  daemon process at 60 Hz: CPU {:.2} % of one core over {:.1} s (incl. start-up), RSS {} kB (peak {} kB)",
                100.0 * cpu_s / wall,
                wall,
                status_kb("VmRSS:"),
                status_kb("VmHWM:")
            );
        }
    }
}

/// Percentiles of a variant's pooled samples.
#[derive(Debug, Clone, Copy, Default)]
struct Latency {
    p50: f64,
    p99: f64,
    max: f64,
    lost: u64,
}

/// What the probe measured in one round: each frame's latency in µs and the frames lost.
#[derive(Debug, Clone, Default)]
struct Samples {
    us: Vec<f64>,
    lost: u64,
}

impl Samples {
    fn add(&mut self, other: Samples) {
        self.us.extend(other.us);
        self.lost += other.lost;
    }

    fn latency(mut self) -> Latency {
        self.us.sort_by(f64::total_cmp);
        let pct = |p: f64| {
            if self.us.is_empty() {
                f64::NAN
            } else {
                self.us[((self.us.len() - 1) as f64 * p).round() as usize]
            }
        };
        Latency {
            p50: pct(0.5),
            p99: pct(0.99),
            max: pct(1.0),
            lost: self.lost,
        }
    }
}

struct Probe {
    child: std::process::Child,
    natnet: SocketAddr,
    mav: SocketAddr,
}

fn start_probe(rate: f64, bodies: usize, frames: usize) -> Probe {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--probe",
            &rate.to_string(),
            &bodies.to_string(),
            &frames.to_string(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    Probe {
        child,
        natnet: v["natnet"].as_str().unwrap().parse().unwrap(),
        mav: v["mav"].as_str().unwrap().parse().unwrap(),
    }
}

fn finish_probe(mut p: Probe) -> Samples {
    let mut line = String::new();
    BufReader::new(p.child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    p.child.wait().unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    Samples {
        us: v["us"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect(),
        lost: v["lost"].as_u64().unwrap(),
    }
}

/// The floor: one socket, one task; copies the first body's x into an ODOMETRY and sends it.
async fn run_floor(rate: f64, bodies: usize, frames: usize) -> Samples {
    let probe = start_probe(rate, bodies, frames);
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut hello = Vec::new();
    natnet::encode_connect(&natnet::ConnectRequest::ping(Version::V4_1), &mut hello).unwrap();
    sock.send_to(&hello, probe.natnet).await.unwrap();
    let mav = probe.mav;
    let relay = tokio::spawn(async move {
        let mut encoder = Encoder::new(255, 190, None);
        let mut buf = vec![0u8; 65_536];
        loop {
            let Ok(n) = sock.recv(&mut buf).await else {
                return;
            };
            let Some(x) = buf
                .get(FIRST_BODY_X..FIRST_BODY_X + 4)
                .filter(|_| n >= FIRST_BODY_X + 4 && buf[0] == 7)
            else {
                continue;
            };
            let x = f32::from_le_bytes([x[0], x[1], x[2], x[3]]);
            let msg = MavMessage::ODOMETRY(ODOMETRY_DATA {
                x,
                ..ODOMETRY_DATA::default()
            });
            let _ = sock.send_to(&encoder.encode(&msg, 0), mav).await;
        }
    });
    let r = tokio::task::spawn_blocking(move || finish_probe(probe))
        .await
        .unwrap();
    relay.abort();
    r
}

/// The daemon's path: mocap actor → vehicle link, under the supervisor, loggers' firehose on.
/// `direct`: the priority lane writes ODOMETRY from the mocap task (the daemon's setting);
/// otherwise it queues it for the link's loop (the task hop the lane removes, kept to compare).
async fn run_daemon(rate: f64, bodies: usize, frames: usize, direct: bool) -> Samples {
    let probe = start_probe(rate, bodies, frames);
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    // A logger's subscription: the firehose is fed, as in the daemon.
    let mut all = bus.subscribe_all();
    let drain = tokio::spawn(async move { while all.recv().await.is_ok() {} });
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let (link, handle) = VehicleLink::new(
        VehicleConfig::new(MavAddress::UdpOut(probe.mav)),
        Vec::new(),
    );
    link.set_direct_lane(direct);
    let link = Arc::new(link);
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    let (actor, _h) = MocapActor::new(
        MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: probe.natnet.port(),
            mode: MocapMode::Unicast,
            ..MocapConfig::default()
        },
        Some(handle),
        1,
        1,
    );
    let actor = Arc::new(actor);
    sup.spawn(
        "mocap",
        Stage::Source,
        Restart::Backoff,
        false,
        move |ctx| {
            let actor = actor.clone();
            async move { actor.run(ctx).await }
        },
    );
    let r = tokio::task::spawn_blocking(move || finish_probe(probe))
        .await
        .unwrap();
    let _ = sup.shutdown(Duration::from_secs(2)).await;
    drain.abort();
    r
}

/// The probe: Motive on one socket, the vehicle on another.
fn probe(rate: f64, bodies: usize, frames: usize) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let natnet_sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
        let mav_sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        println!(
            "{}",
            serde_json::json!({
                "natnet": natnet_sock.local_addr().unwrap().to_string(),
                "mav": mav_sock.local_addr().unwrap().to_string(),
            })
        );
        // Commands: wait for the client, answer SERVERINFO and MODELDEF.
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
                rigid_bodies: (0..bodies)
                    .map(|i| RigidBodyDescription {
                        name: if i == 0 {
                            "parcel".into()
                        } else {
                            format!("other{i}")
                        },
                        id: i as i32 + 1,
                        parent_id: -1,
                        ..RigidBodyDescription::default()
                    })
                    .collect(),
                ..ModelDef::default()
            },
            Version::V4_1,
            &mut def,
        )
        .unwrap();
        let (client_tx, mut client_rx) = tokio::sync::watch::channel(None::<SocketAddr>);
        let cmd = natnet_sock.clone();
        tokio::spawn(async move {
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
        let client = client_rx
            .wait_for(|c| c.is_some())
            .await
            .unwrap()
            .unwrap();
        // Frames: number k carries k in the selected body's x; warm-up frames until the first
        // ODOMETRY comes back, then `frames` measured ones.
        let start = Instant::now();
        let clock = move || (start.elapsed().as_nanos() / 100) as u64 + 1_000_000;
        let period = Duration::from_secs_f64(1.0 / rate);
        let total = frames + 100_000;
        let mut sent_at: Vec<Option<Instant>> = vec![None; total + 2];
        let mut got_at: Vec<Option<Instant>> = vec![None; total + 2];
        let mut ticker = tokio::time::interval(period);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut framer = Framer::new(None);
        let mut mbuf = vec![0u8; 65_536];
        let mut out = Vec::with_capacity(2048);
        let mut k: usize = 0;
        let mut first_measured: Option<usize> = None;
        let mut done_sending_at: Option<Instant> = None;
        loop {
            tokio::select! {
                _ = ticker.tick(), if done_sending_at.is_none() => {
                    k += 1;
                    let t = clock();
                    let f = FrameOfData {
                        frame_number: k as i32,
                        rigid_bodies: (0..bodies)
                            .map(|i| RigidBody {
                                id: i as i32 + 1,
                                position: [k as f32, 1.0, 0.5 + i as f32],
                                orientation: [0.0, 0.0, 0.0, 1.0],
                                mean_error: 0.0003,
                                params: 1,
                            })
                            .collect(),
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
                    if let Some(first) = first_measured
                        && k >= first + frames
                    {
                        done_sending_at = Some(Instant::now());
                    }
                    if k >= total {
                        done_sending_at = Some(Instant::now());
                    }
                }
                r = mav_sock.recv(&mut mbuf) => {
                    let now = Instant::now();
                    let Ok(n) = r else { continue };
                    for fr in framer.decode_datagram(&mbuf[..n]).into_iter().flatten() {
                        if let Some(MavMessage::ODOMETRY(o)) = fr.message.as_ref() {
                            let j = o.x as usize;
                            if let Some(slot) = got_at.get_mut(j) && slot.is_none() {
                                *slot = Some(now);
                            }
                            if first_measured.is_none() {
                                // Warm-up: the path is open; measure from the next frame on.
                                first_measured = Some(k + 1);
                            }
                        }
                    }
                }
                _ = tokio::time::sleep(Duration::from_millis(200)), if done_sending_at.is_some() => break,
            }
            if done_sending_at.is_some_and(|t| t.elapsed() > Duration::from_millis(200)) {
                break;
            }
        }
        let first = first_measured.unwrap_or(1);
        let mut lat: Vec<f64> = Vec::new();
        let mut lost = 0u64;
        for j in first..first + frames {
            match (sent_at.get(j).copied().flatten(), got_at.get(j).copied().flatten()) {
                (Some(s), Some(g)) => lat.push(g.saturating_duration_since(s).as_secs_f64() * 1e6),
                (Some(_), None) => lost += 1,
                _ => {}
            }
        }
        println!("{}", serde_json::json!({ "us": lat, "lost": lost }));
    });
}

/// utime + stime of this process, clock ticks.
fn cpu_ticks() -> u64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let get = |i: usize| f.get(i).and_then(|s| s.parse::<u64>().ok()).unwrap_or(0);
    get(11) + get(12)
}

fn clock_ticks_per_s() -> f64 {
    // sysconf(_SC_CLK_TCK) is 100 on every Linux configuration we run on (USER_HZ).
    100.0
}

fn status_kb(key: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}
