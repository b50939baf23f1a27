//! The SITL vehicle's I/O: one UDP socket, MAVLink 2 frames through the protocols crate's framer
//! and encoder, and a pacer that advances simulated time with the wall clock (times `speed`).
//!
//! Addressing, like PX4 SITL's `-o` remote port: with a fixed peer (`udpout:HOST:PORT`) all
//! telemetry goes there; without one, to whoever sent the last datagram (so a test can bind port 0
//! and let the ground station speak first). Nothing is sent before a peer is known.
//!
//! Known limits: one peer at a time; no MAVLink signing; when the CPU cannot keep up with `speed`
//! the simulation falls behind rather than skipping (each pacer tick advances at most 100 ms of
//! simulated time).

use super::logic::{SitlConfig, SitlVehicle};
use crate::lockstep::SimError;
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_protocols::mav::{Encoder, Framer};
use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::net::UdpSocket;

/// How the SITL vehicle is served.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeOptions {
    /// Local address to bind (port 0 for any).
    pub bind: SocketAddr,
    /// Fixed peer (`udpout:` target); `None` answers whoever spoke last.
    pub peer: Option<SocketAddr>,
    /// Simulated seconds per wall second (1 = real time).
    pub speed: f64,
    /// Pacer period, wall time.
    pub tick: Duration,
    /// Serial port or pty of the modules' power boards (SLCAN, [`super::power`]).
    pub slcan: Option<std::path::PathBuf>,
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            peer: None,
            speed: 1.0,
            tick: Duration::from_millis(4),
            slcan: None,
        }
    }
}

/// Why serving stopped.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    #[error("cannot build the simulated vehicle: {0}")]
    Sim(#[from] SimError),
    #[error("udp socket {addr}: {source}")]
    Socket {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("speed {speed} must be positive and finite")]
    BadSpeed { speed: f64 },
    #[error("power boards: {0}")]
    Power(#[from] super::power::PowerError),
    #[error(transparent)]
    Slcan(#[from] super::power::SlcanPortError),
}

/// Run the SITL vehicle until `shutdown` completes. `on_bound` is told the bound address first
/// (the CLI prints it; tests pass it to the ground station).
pub async fn serve(
    drone: &AssembledDrone,
    config: SitlConfig,
    options: ServeOptions,
    on_bound: impl FnOnce(SocketAddr),
    shutdown: impl Future<Output = ()>,
) -> Result<(), SitlError> {
    serve_observed(drone, config, options, on_bound, |_| {}, shutdown).await
}

/// [`serve`], with `observe` shown the vehicle after every pacer step (its truth for a mocap
/// emulator, its state for a test). `observe` runs on the pacer's task: it must not block.
pub async fn serve_observed(
    drone: &AssembledDrone,
    config: SitlConfig,
    options: ServeOptions,
    on_bound: impl FnOnce(SocketAddr),
    mut observe: impl FnMut(&SitlVehicle),
    shutdown: impl Future<Output = ()>,
) -> Result<(), SitlError> {
    if !(options.speed.is_finite() && options.speed > 0.0) {
        return Err(SitlError::BadSpeed {
            speed: options.speed,
        });
    }
    let mut vehicle = SitlVehicle::new(drone, config)?;
    let mut slcan = options
        .slcan
        .as_deref()
        .map(super::power::SlcanPort::open)
        .transpose()?;
    let socket = UdpSocket::bind(options.bind)
        .await
        .map_err(|source| SitlError::Socket {
            addr: options.bind,
            source,
        })?;
    let local = socket.local_addr().map_err(|source| SitlError::Socket {
        addr: options.bind,
        source,
    })?;
    on_bound(local);
    let mut framer = Framer::new(None);
    let mut encoder = Encoder::new(vehicle.system_id(), vehicle.component_id(), None);
    let mut peer = options.peer;
    let mut buf = vec![0u8; 65_536];
    let mut ticker = tokio::time::interval(options.tick);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let start = tokio::time::Instant::now();
    let sim_start = vehicle.sim().time_s();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            r = super::power::read_port(&mut slcan) => super::power::exchange(vehicle.power_mut(), &mut slcan, &r?)?,
            received = socket.recv_from(&mut buf) => {
                let (n, from) = match received {
                    Ok(x) => x,
                    // ICMP port-unreachable from a vanished peer surfaces here on Linux; the
                    // socket itself is fine.
                    Err(_) => continue,
                };
                if options.peer.is_none() {
                    peer = Some(from);
                }
                let datagram = buf.get(..n).unwrap_or(&[]);
                for frame in framer.decode_datagram(datagram).into_iter().flatten() {
                    let Some(msg) = frame.message.as_ref() else { continue };
                    let replies = vehicle.handle(frame.system_id, frame.component_id, msg);
                    for r in replies {
                        let bytes = encoder.encode(&r, 0);
                        let _ = socket.send_to(&bytes, from).await;
                    }
                }
            }
            _ = ticker.tick() => {
                let target = sim_start + start.elapsed().as_secs_f64() * options.speed;
                let behind = (target - vehicle.sim().time_s()).clamp(0.0, 0.1);
                if behind <= 0.0 {
                    continue;
                }
                let out = vehicle.advance(behind);
                super::power::flush(vehicle.power_mut(), &mut slcan)?;
                observe(&vehicle);
                if let Some(to) = peer {
                    for m in out {
                        let bytes = encoder.encode(&m, 0);
                        let _ = socket.send_to(&bytes, to).await;
                    }
                }
            }
        }
    }
}
