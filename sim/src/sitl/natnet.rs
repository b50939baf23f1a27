//! A Motive emulator: what OptiTrack Motive says over NatNet, fed from the simulator's ground
//! truth, so the daemon's mocap path runs exactly as it would against the arena.
//!
//! It answers NAT_CONNECT with SERVERINFO (NatNet 4.1, its clock frequency, the transmission
//! type), serves MODELDEF (the configured rigid bodies), ignores keep-alives, and streams
//! FRAMEOFDATA (NatNet 4.1) at 60–360 Hz (Motive's camera rates) in one of Motive's two modes:
//! - unicast: to every client that connected, from the socket the clients connected to (as
//!   NatNetClient.py receives it);
//! - multicast: to a group and data port ([`EmulatorConfig::multicast`], Motive's default is
//!   239.255.42.99:1511), whether or not anyone connected, from a separate data socket, as Motive
//!   does; SERVERINFO then says multicast, with the group and data port. The data socket is bound
//!   to 127.0.0.1, which makes Linux send the group's datagrams out of the loopback interface
//!   (a bound source address picks the multicast interface when IP_MULTICAST_IF is not set), with
//!   TTL 0 and multicast loop on: they are delivered to this host's members on loopback and never
//!   leave the machine.
//!
//! Timing, honestly stamped: a frame is "exposed" on the rate's grid (the pose source is sampled
//! then), and sent `latency` (+ uniform jitter in `[0, jitter]`) later; its mid-exposure,
//! data-received and transmit tick stamps are those moments in the emulator's clock at
//! `clock_frequency_hz`, so a client that subtracts (transmit − mid-exposure) recovers the exposure
//! time to within the transit. Noise is Gaussian on position and attitude; a dropout draws a
//! frame in which a body is untracked (params 0, pose zero as Motive sends it).
//!
//! Axes: the source gives NED poses of FRD bodies; they are streamed in Motive's Y-up frame
//! (x, −z, y of NED) or Z-up (x, −y, −z), the inverse of what a NatNet client converts.
//!
//! Known limits: multicast on the loopback interface only (a simulator has no arena network);
//! one clock for all bodies; no markers,
//! skeletons or assets in the frames; the pose source is sampled when the frame is due, not
//! interpolated to the exact exposure instant.

use crate::math::Noise;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use parcelgcs_protocols::natnet::{
    self, ConnectionInfo, FrameOfData, FrameParams, Message, ModelDef, RigidBody,
    RigidBodyDescription, ServerInfo, Version,
};
use std::collections::VecDeque;
use std::future::Future;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::time::Instant;

/// Motive's axis convention for the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotiveUp {
    Y,
    Z,
}

/// How the emulator streams.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Local address of the command socket (port 0 for any).
    pub bind: SocketAddr,
    /// Frames per second; Motive's cameras run 30–360 Hz (Prime series), 60–360 here.
    pub rate_hz: f64,
    /// Exposure to transmit, reported in the frame's stamps.
    pub latency: Duration,
    /// Extra uniform delay in `[0, jitter]` per frame, also reported.
    pub jitter: Duration,
    pub position_noise_m: f64,
    pub attitude_noise_rad: f64,
    /// Probability that a body is untracked in a frame.
    pub dropout_probability: f64,
    /// The rigid bodies: streaming id and name, as MODELDEF lists them.
    pub bodies: Vec<(i32, String)>,
    pub up: MotiveUp,
    /// Ticks per second of the emulated high-resolution clock (Windows' QPC: 10 MHz).
    pub clock_frequency_hz: u64,
    pub seed: u64,
    /// `None`: unicast (frames to each connected client). `Some(group:port)`: multicast to that
    /// group and data port on the loopback interface, TTL 0.
    pub multicast: Option<SocketAddrV4>,
}

impl Default for EmulatorConfig {
    /// The paper's arena: 60 Hz, ~50 ms to the ground station, sub-millimetre noise.
    fn default() -> Self {
        Self {
            bind: SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
            rate_hz: 60.0,
            latency: Duration::from_millis(50),
            jitter: Duration::ZERO,
            position_noise_m: 0.0005,
            attitude_noise_rad: 0.002,
            dropout_probability: 0.0,
            bodies: vec![(1, "parcel".to_owned())],
            up: MotiveUp::Y,
            clock_frequency_hz: 10_000_000,
            seed: 1,
            multicast: None,
        }
    }
}

/// One body's true pose at a frame's exposure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    pub id: i32,
    pub position_ned_m: Vector3<f64>,
    /// FRD body to NED.
    pub attitude: UnitQuaternion<f64>,
    /// false: Motive did not solve the body in this frame.
    pub tracked: bool,
}

/// Why the emulator stopped.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("rate {rate_hz} Hz is outside 60..=360")]
    BadRate { rate_hz: f64 },
    #[error("{group} is not an IPv4 multicast group (224.0.0.0/4)")]
    NotMulticast { group: Ipv4Addr },
    #[error("udp socket {addr}: {source}")]
    Socket {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("natnet encoding: {0}")]
    Encode(#[from] natnet::EncodeError),
}

/// NED to Motive's frame (the inverse of a client's conversion).
pub fn ned_to_motive(up: MotiveUp, v: Vector3<f64>) -> [f32; 3] {
    let m = match up {
        MotiveUp::Y => [v.x, -v.z, v.y],
        MotiveUp::Z => [v.x, -v.y, -v.z],
    };
    m.map(|x| x as f32)
}

fn quat_to_motive(up: MotiveUp, q: &UnitQuaternion<f64>) -> [f32; 4] {
    let c = q.coords; // [x, y, z, w]
    let [x, y, z] = ned_to_motive(up, Vector3::new(c.x, c.y, c.z));
    [x, y, z, c.w as f32]
}

/// The frames in flight: exposed, waiting for their send time.
struct Pending {
    send_at: Instant,
    frame: FrameOfData,
}

/// Serves NatNet until `shutdown` completes. `source` is asked for the bodies' poses at each
/// frame's exposure (its argument: the frame number); `on_bound` is told the command address.
pub async fn serve(
    config: EmulatorConfig,
    source: impl FnMut(i32) -> Vec<BodyPose>,
    on_bound: impl FnOnce(SocketAddr),
    shutdown: impl Future<Output = ()>,
) -> Result<(), EmulatorError> {
    let socket = UdpSocket::bind(config.bind)
        .await
        .map_err(|source| EmulatorError::Socket {
            addr: config.bind,
            source,
        })?;
    serve_on(socket, config, source, on_bound, shutdown).await
}

/// [`serve`] on a command socket the caller bound (`config.bind` is then unused): a client can
/// be pointed at the command port before the emulator starts, as at a Motive whose command port
/// is known in advance. NAT_CONNECTs sent before the start wait in the socket and are answered.
pub async fn serve_on(
    socket: UdpSocket,
    config: EmulatorConfig,
    mut source: impl FnMut(i32) -> Vec<BodyPose>,
    on_bound: impl FnOnce(SocketAddr),
    shutdown: impl Future<Output = ()>,
) -> Result<(), EmulatorError> {
    if !(60.0..=360.0).contains(&config.rate_hz) {
        return Err(EmulatorError::BadRate {
            rate_hz: config.rate_hz,
        });
    }
    let local = socket
        .local_addr()
        .map_err(|source| EmulatorError::Socket {
            addr: config.bind,
            source,
        })?;
    let data = match config.multicast {
        Some(to) => Some((multicast_sender(*to.ip()).await?, SocketAddr::V4(to))),
        None => None,
    };
    on_bound(local);
    let mut server_info = Vec::new();
    natnet::encode_server_info(
        &ServerInfo {
            app_name: "Motive".to_owned(),
            app_version: Version::new(3, 1, 0, 0),
            natnet_version: Version::V4_1,
            connection: Some(ConnectionInfo {
                clock_frequency_hz: config.clock_frequency_hz,
                data_port: config.multicast.map_or(local.port(), |m| m.port()),
                multicast: config.multicast.is_some(),
                multicast_group: config
                    .multicast
                    .map_or(natnet::DEFAULT_MULTICAST_GROUP, |m| *m.ip()),
            }),
        },
        &mut server_info,
    )?;
    let mut model_def = Vec::new();
    natnet::encode_model_def(
        &ModelDef {
            rigid_bodies: config
                .bodies
                .iter()
                .map(|(id, name)| RigidBodyDescription {
                    name: name.clone(),
                    id: *id,
                    parent_id: -1,
                    ..RigidBodyDescription::default()
                })
                .collect(),
            ..ModelDef::default()
        },
        Version::V4_1,
        &mut model_def,
    )?;
    let start = Instant::now();
    let ticks = |at: Instant| -> u64 {
        let ns = at.saturating_duration_since(start).as_nanos();
        // +1 tick: a stamp of 0 means "not stamped" to a NatNet client.
        (ns * u128::from(config.clock_frequency_hz) / 1_000_000_000) as u64 + 1
    };
    let period = Duration::from_secs_f64(1.0 / config.rate_hz);
    let mut noise = Noise::new(config.seed);
    let mut clients: Vec<SocketAddr> = Vec::new();
    let mut inflight: VecDeque<Pending> = VecDeque::new();
    let mut frame_number: i32 = 0;
    let mut next_exposure = start + period;
    let mut buf = vec![0u8; 4096];
    let mut out = Vec::with_capacity(2048);
    tokio::pin!(shutdown);
    loop {
        let next_send = inflight.front().map(|p| p.send_at);
        let wake = next_send.map_or(next_exposure, |s| s.min(next_exposure));
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            r = socket.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                match natnet::decode(buf.get(..n).unwrap_or(&[]), Version::V4_1) {
                    Ok(Message::Connect(_)) => {
                        if !clients.contains(&from) {
                            clients.push(from);
                        }
                        let _ = socket.send_to(&server_info, from).await;
                    }
                    Ok(Message::RequestModelDef) => {
                        let _ = socket.send_to(&model_def, from).await;
                    }
                    Ok(Message::Disconnect) => clients.retain(|c| *c != from),
                    // Keep-alives and the rest need no answer.
                    _ => {}
                }
            }
            _ = tokio::time::sleep_until(wake) => {
                let now = Instant::now();
                if now >= next_exposure {
                    let exposed = next_exposure;
                    next_exposure += period;
                    // A late wake-up (a loaded machine) skips frames rather than bursting.
                    if next_exposure < now {
                        next_exposure = now + period;
                    }
                    frame_number = frame_number.wrapping_add(1);
                    let bodies = source(frame_number);
                    let jitter = config.jitter.mul_f64(noise.uniform().clamp(0.0, 1.0));
                    let rigid_bodies = bodies
                        .iter()
                        .map(|b| {
                            let lost = !b.tracked
                                || (config.dropout_probability > 0.0
                                    && noise.uniform() < config.dropout_probability);
                            if lost {
                                return RigidBody {
                                    id: b.id,
                                    orientation: [0.0, 0.0, 0.0, 1.0],
                                    ..RigidBody::default()
                                };
                            }
                            let p = b.position_ned_m
                                + Vector3::new(noise.normal(), noise.normal(), noise.normal())
                                    * config.position_noise_m;
                            let dq = UnitQuaternion::from_scaled_axis(
                                Vector3::new(noise.normal(), noise.normal(), noise.normal())
                                    * config.attitude_noise_rad,
                            );
                            let q = b.attitude * dq;
                            RigidBody {
                                id: b.id,
                                position: ned_to_motive(config.up, p),
                                orientation: quat_to_motive(config.up, &q),
                                mean_error: (config.position_noise_m * 0.8) as f32,
                                params: 1,
                            }
                        })
                        .collect();
                    let send_at = exposed + config.latency + jitter;
                    inflight.push_back(Pending {
                        send_at,
                        frame: FrameOfData {
                            frame_number,
                            rigid_bodies,
                            timestamp_s: exposed.saturating_duration_since(start).as_secs_f64(),
                            camera_mid_exposure_ticks: ticks(exposed),
                            // The camera data reaches Motive's host 1/4 into the latency: a
                            // rough split of Motive's pipeline, only reported, never used.
                            camera_data_received_ticks: ticks(exposed + (config.latency + jitter) / 4),
                            params: FrameParams(0),
                            ..FrameOfData::default()
                        },
                    });
                }
                while inflight.front().is_some_and(|p| p.send_at <= Instant::now()) {
                    let Some(mut p) = inflight.pop_front() else { break };
                    p.frame.transmit_ticks = ticks(Instant::now());
                    out.clear();
                    natnet::encode_frame(&p.frame, Version::V4_1, &mut out)?;
                    match &data {
                        // Nobody joined yet is not an error: the group just has no members.
                        Some((sender, group)) => {
                            let _ = sender.send_to(&out, *group).await;
                        }
                        None => {
                            for c in &clients {
                                let _ = socket.send_to(&out, *c).await;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The multicast data socket: bound to 127.0.0.1 (so the group's datagrams go out of the
/// loopback interface), TTL 0 (never routed off the host), loop on (delivered to local members).
async fn multicast_sender(group: Ipv4Addr) -> Result<UdpSocket, EmulatorError> {
    if !group.is_multicast() {
        return Err(EmulatorError::NotMulticast { group });
    }
    let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, 0));
    let err = |source| EmulatorError::Socket { addr, source };
    let s = UdpSocket::bind(addr).await.map_err(err)?;
    s.set_multicast_ttl_v4(0).map_err(err)?;
    s.set_multicast_loop_v4(true).map_err(err)?;
    Ok(s)
}

/// A body's pose from the simulator's truth (for a `source` closure).
pub fn body_from_truth(id: i32, truth: &crate::Truth) -> BodyPose {
    BodyPose {
        id,
        position_ned_m: truth.position_ned_m,
        attitude: truth.attitude,
        tracked: true,
    }
}

/// Motive's orientation of a NatNet rigid body back to an FRD-in-NED quaternion (for tests).
pub fn motive_to_ned_attitude(up: MotiveUp, q: [f32; 4]) -> UnitQuaternion<f64> {
    let [x, y, z, w] = q.map(f64::from);
    let v = match up {
        MotiveUp::Y => [x, z, -y],
        MotiveUp::Z => [x, -y, -z],
    };
    UnitQuaternion::from_quaternion(Quaternion::new(w, v[0], v[1], v[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Motive's multicast mode on loopback: SERVERINFO names the group and data port, and the
    /// frames reach a socket that joined the group on 127.0.0.1 (TTL 0: nothing leaves the host).
    #[tokio::test]
    async fn multicast_mode_streams_frames_to_the_group_on_loopback_and_says_so_in_serverinfo() {
        let group = natnet::DEFAULT_MULTICAST_GROUP;
        let member = std::net::UdpSocket::bind((Ipv4Addr::UNSPECIFIED, 0)).unwrap();
        member
            .join_multicast_v4(&group, &Ipv4Addr::LOCALHOST)
            .unwrap();
        member.set_nonblocking(true).unwrap();
        let member = UdpSocket::from_std(member).unwrap();
        let port = member.local_addr().unwrap().port();
        let (tx, rx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(serve(
            EmulatorConfig {
                multicast: Some(SocketAddrV4::new(group, port)),
                latency: Duration::from_millis(2),
                ..EmulatorConfig::default()
            },
            |_| {
                vec![BodyPose {
                    id: 1,
                    position_ned_m: Vector3::new(1.0, 2.0, -3.0),
                    attitude: UnitQuaternion::identity(),
                    tracked: true,
                }]
            },
            move |a| {
                let _ = tx.send(a);
            },
            async move {
                let _ = stop_rx.await;
            },
        ));
        let command = rx.await.unwrap();
        let client = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).await.unwrap();
        let mut hello = Vec::new();
        natnet::encode_connect(&natnet::ConnectRequest::ping(Version::V4_1), &mut hello).unwrap();
        client.send_to(&hello, command).await.unwrap();
        let mut buf = vec![0u8; 4096];
        let wait = Duration::from_secs(10);
        let n = tokio::time::timeout(wait, client.recv(&mut buf))
            .await
            .unwrap()
            .unwrap();
        let Ok(Message::ServerInfo(info)) = natnet::decode(&buf[..n], Version::V4_1) else {
            panic!("SERVERINFO answers NAT_CONNECT");
        };
        let c = info.connection.unwrap();
        assert!(c.multicast);
        assert_eq!(c.multicast_group, group);
        assert_eq!(c.data_port, port);
        // Frames come to the group whether or not the member connected.
        let (n, from) = tokio::time::timeout(wait, member.recv_from(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert!(from.ip().is_loopback(), "sent from loopback: {from}");
        let Ok(Message::FrameOfData(f)) = natnet::decode(&buf[..n], Version::V4_1) else {
            panic!("a FRAMEOFDATA on the group");
        };
        assert!(f.frame_number >= 1);
        assert_eq!(f.rigid_bodies.len(), 1);
        // NED (1, 2, -3) in Motive Y-up is (1, 3, 2), within the default sub-millimetre noise.
        let p = f.rigid_bodies[0].position;
        for (got, want) in p.iter().zip([1.0f32, 3.0, 2.0]) {
            assert!((got - want).abs() < 0.01, "{p:?}");
        }
        stop_tx.send(()).unwrap();
        server.await.unwrap().unwrap();
    }

    #[test]
    fn a_unicast_address_is_refused_as_a_multicast_group() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let r = rt.block_on(serve(
            EmulatorConfig {
                multicast: Some(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 1511)),
                ..EmulatorConfig::default()
            },
            |_| Vec::new(),
            |_| {},
            std::future::pending(),
        ));
        assert!(matches!(
            r,
            Err(EmulatorError::NotMulticast { group }) if group == Ipv4Addr::LOCALHOST
        ));
    }

    #[test]
    fn ned_poses_go_to_motive_axes_and_back() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        for up in [MotiveUp::Y, MotiveUp::Z] {
            let m = quat_to_motive(up, &q);
            let back = motive_to_ned_attitude(up, m);
            assert!(back.angle_to(&q) < 1e-6, "{up:?}");
        }
        assert_eq!(
            ned_to_motive(MotiveUp::Y, Vector3::new(1.0, 2.0, -3.0)),
            [1.0, 3.0, 2.0],
            "NED (north 1, east 2, 3 up) is Motive Y-up (1, 3 up, 2)"
        );
    }
}
