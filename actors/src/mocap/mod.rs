//! The mocap actor: OptiTrack Motive's NatNet stream in, this vehicle's pose out — as ODOMETRY to
//! PX4 through the vehicle link, stamped with its capture time, and on the bus as
//! [`MocapPose`](crate::bus::MocapPose), a [`MocapPrediction`](crate::bus::MocapPrediction) to
//! "now", [`MocapDropout`](crate::bus::MocapDropout) events and once-a-second
//! [`MocapStatus`](crate::bus::MocapStatus) telemetry.
//!
//! Sockets: a command socket on an ephemeral port of `local_address` sends NAT_CONNECT, MODELDEF
//! requests and keep-alives to Motive's command port; in unicast mode Motive streams frames back
//! to it. In multicast mode a second socket binds the data port (SO_REUSEADDR, so other NatNet
//! clients on the host can share it) and joins the group on `local_address`'s interface.
//!
//! The control path (datagram → [`logic::MocapLogic::step`] → `VehicleHandle::send_priority`)
//! never waits and has one task wake-up, the datagram's: the arrival time is taken as the
//! datagram is read, ODOMETRY is the first output and goes through the vehicle link's priority
//! lane (on a UDP link, written to the vehicle socket from this task; on TCP or serial, queued
//! ahead of the link's mailbox), bus publishing never blocks and nothing is logged per frame.
//!
//! Known limits: IPv4 only (NatNet is); one rigid body per actor.

pub mod logic;

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};

use parcelgcs_config::{MocapConfig, MocapMode};
use parcelgcs_protocols::mav::common::MavMessage;
use tokio::net::UdpSocket;
use tokio::sync::watch;
use tracing::{info, warn};

use crate::bus::{Bus, ParamValueEvent, Stamped, TimesyncEstimate};
use crate::supervisor::{ActorCtx, ActorResult, Restart, Stage, Supervisor};
use crate::vehicle::VehicleHandle;
use logic::{Input, MocapLogic, MocapParams, Output};

/// The sockets an actor run bound, for tests and the daemon's start-up log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MocapAddrs {
    pub command: SocketAddr,
    /// The multicast data socket; `None` in unicast mode.
    pub data: Option<SocketAddr>,
}

/// A running mocap actor's outside view.
#[derive(Debug, Clone)]
pub struct MocapHandle {
    addrs: watch::Receiver<Option<MocapAddrs>>,
}

impl MocapHandle {
    /// The addresses once bound (port 0 in tests).
    pub async fn addrs(&self) -> Option<MocapAddrs> {
        let mut rx = self.addrs.clone();
        rx.wait_for(|a| a.is_some()).await.ok().and_then(|a| *a)
    }
}

/// The actor's state that outlives one run.
#[derive(Debug)]
pub struct MocapActor {
    cfg: MocapConfig,
    params: MocapParams,
    vehicle: Option<VehicleHandle>,
    addrs: watch::Sender<Option<MocapAddrs>>,
}

/// Why a run ended.
#[derive(Debug, thiserror::Error)]
pub enum MocapError {
    #[error("mocap.{key} `{value}` is not an IPv4 address")]
    Address { key: &'static str, value: String },
    #[error("mocap socket {what}: {source}")]
    Socket {
        what: &'static str,
        source: std::io::Error,
    },
}

fn sock(what: &'static str) -> impl FnOnce(std::io::Error) -> MocapError {
    move |source| MocapError::Socket { what, source }
}

/// Datagram buffer: the largest UDP payload (a 32-body frame is ~1.2 kB, but a full skeleton
/// and marker stream can reach tens of kB).
const DATAGRAM_MAX: usize = 65_536;

impl MocapActor {
    /// `vehicle` receives ODOMETRY and the parameter traffic; `target_system`/`target_component`
    /// address PX4 (the `[vehicle]` section's targets).
    pub fn new(
        cfg: MocapConfig,
        vehicle: Option<VehicleHandle>,
        target_system: u8,
        target_component: u8,
    ) -> (Self, MocapHandle) {
        let params = MocapParams::from_config(&cfg, target_system, target_component);
        let (tx, rx) = watch::channel(None);
        (
            Self {
                cfg,
                params,
                vehicle,
                addrs: tx,
            },
            MocapHandle { addrs: rx },
        )
    }

    /// One run, until cancelled or a socket fails.
    pub async fn run(&self, ctx: ActorCtx) -> ActorResult {
        let bus = ctx.bus.clone();
        let clock = *bus.clock();
        let ip = |key: &'static str, value: &str| {
            value.parse::<Ipv4Addr>().map_err(|_| MocapError::Address {
                key,
                value: value.to_owned(),
            })
        };
        let server = SocketAddr::V4(SocketAddrV4::new(
            ip("server", &self.cfg.server)?,
            self.cfg.command_port,
        ));
        let local = ip("local_address", &self.cfg.local_address)?;
        let cmd = UdpSocket::bind(SocketAddr::from((local, 0)))
            .await
            .map_err(sock("command bind"))?;
        let data = match self.cfg.mode {
            MocapMode::Multicast => Some(multicast_socket(
                ip("multicast_group", &self.cfg.multicast_group)?,
                local,
                self.cfg.data_port,
            )?),
            MocapMode::Unicast => None,
        };
        let addrs = MocapAddrs {
            command: cmd.local_addr().map_err(sock("command address"))?,
            data: match &data {
                Some(d) => Some(d.local_addr().map_err(sock("data address"))?),
                None => None,
            },
        };
        self.addrs.send_replace(Some(addrs));
        info!(?addrs, %server, body = %self.cfg.rigid_body, "mocap sockets bound");
        let mut timesync = bus.subscribe::<TimesyncEstimate>();
        let mut params = bus.subscribe::<ParamValueEvent>();
        let mut logic = MocapLogic::new(self.params.clone(), clock.now());
        let mut out = Vec::with_capacity(8);
        let mut buf = vec![0u8; DATAGRAM_MAX];
        let mut data_buf = vec![0u8; DATAGRAM_MAX];
        // Nothing runs before the first step: NAT_CONNECT goes out at once.
        logic.step(Input::Tick, clock.now(), &mut out);
        loop {
            self.dispatch(&bus, &cmd, server, &mut logic, &mut out, clock.now())
                .await;
            let deadline = clock.instant_of(logic.next_deadline());
            tokio::select! {
                biased;
                _ = ctx.cancel.cancelled() => return Ok(()),
                r = cmd.recv_from(&mut buf) => {
                    let now = clock.now();
                    match r {
                        Ok((n, _)) => logic.step(Input::Datagram(buf.get(..n).unwrap_or(&[])), now, &mut out),
                        // ICMP port-unreachable from an absent Motive surfaces here on Linux;
                        // the socket itself is fine and NAT_CONNECT is retried.
                        Err(_) => logic.step(Input::Tick, now, &mut out),
                    }
                }
                r = recv_opt(data.as_ref(), &mut data_buf) => {
                    let now = clock.now();
                    let n = r.map_err(sock("data receive"))?;
                    logic.step(Input::Datagram(data_buf.get(..n).unwrap_or(&[])), now, &mut out);
                }
                m = timesync.recv() => {
                    if let Ok(Stamped { msg, .. }) = m {
                        logic.step(Input::Timesync { converged: msg.converged }, clock.now(), &mut out);
                    }
                }
                m = params.recv() => {
                    if let Ok(Stamped { msg, .. }) = m {
                        logic.step(Input::Param { name: &msg.name, value: msg.value, param_type: msg.param_type }, clock.now(), &mut out);
                    }
                }
                _ = tokio::time::sleep_until(deadline) => logic.step(Input::Tick, clock.now(), &mut out),
            }
        }
    }

    /// Carries out the logic's outputs in their order (ODOMETRY comes first for a pose).
    async fn dispatch(
        &self,
        bus: &Bus,
        cmd: &UdpSocket,
        server: SocketAddr,
        logic: &mut MocapLogic,
        out: &mut Vec<Output>,
        now: u64,
    ) {
        for o in out.drain(..) {
            match o {
                Output::Vehicle(m) => {
                    // ODOMETRY takes the link's priority lane (written to the vehicle socket from
                    // this task on UDP); parameter traffic is bulk and goes through the mailbox.
                    // A parameter request the mailbox refuses is retried by the logic's own
                    // timer; only a refused pose is counted as one.
                    let Some(v) = &self.vehicle else { continue };
                    if matches!(*m, MavMessage::ODOMETRY(_)) {
                        if v.send_priority(*m).is_err() {
                            logic.odometry_refused();
                        }
                    } else {
                        let _ = v.send(*m);
                    }
                }
                Output::Command(bytes) => {
                    // An absent Motive is not an error of ours: NAT_CONNECT is retried.
                    let _ = cmd.send_to(&bytes, server).await;
                }
                Output::Pose(p) => bus.publish_stamped(Stamped {
                    stamp_ns: now,
                    msg: p,
                }),
                Output::Prediction(p) => bus.publish_stamped(Stamped {
                    stamp_ns: now,
                    msg: p,
                }),
                Output::Dropout(d) => {
                    if d.lost {
                        warn!(body = %d.body, since_ms = d.since_last_valid_ms, "mocap dropout");
                    } else {
                        info!(body = %d.body, after_ms = d.since_last_valid_ms, "mocap pose back");
                    }
                    bus.publish(d);
                }
                Output::Status(s) => {
                    bus.publish(s);
                }
                Output::Warn(text) => warn!("{text}"),
            }
        }
    }
}

async fn recv_opt(sock: Option<&UdpSocket>, buf: &mut [u8]) -> std::io::Result<usize> {
    match sock {
        Some(s) => s.recv(buf).await,
        None => std::future::pending().await,
    }
}

/// The multicast data socket: SO_REUSEADDR (as NatNetClient.py), bound to the data port on the
/// unspecified address (a socket bound to a unicast address receives no group traffic), the
/// group joined on `iface`.
fn multicast_socket(group: Ipv4Addr, iface: Ipv4Addr, port: u16) -> Result<UdpSocket, MocapError> {
    use socket2::{Domain, Protocol, Socket, Type};
    let s =
        Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).map_err(sock("data socket"))?;
    s.set_reuse_address(true).map_err(sock("data reuse"))?;
    s.bind(&SocketAddr::from((Ipv4Addr::UNSPECIFIED, port)).into())
        .map_err(sock("data bind"))?;
    s.join_multicast_v4(&group, &iface)
        .map_err(sock("multicast join"))?;
    s.set_nonblocking(true).map_err(sock("data nonblocking"))?;
    UdpSocket::from_std(s.into()).map_err(sock("data register"))
}

/// Starts the mocap actor under the supervisor: a source, restarted with backoff, not critical
/// (the dropout event tells the control and safety logic that poses stopped).
pub fn spawn(
    supervisor: &mut Supervisor,
    cfg: MocapConfig,
    vehicle: Option<VehicleHandle>,
    target_system: u8,
    target_component: u8,
) -> MocapHandle {
    let (actor, handle) = MocapActor::new(cfg, vehicle, target_system, target_component);
    let actor = std::sync::Arc::new(actor);
    supervisor.spawn(
        "mocap",
        Stage::Source,
        Restart::Backoff,
        false,
        move |ctx| {
            let actor = actor.clone();
            async move { actor.run(ctx).await }
        },
    );
    handle
}

#[cfg(test)]
mod tests;
