//! The vehicle link actor: MAVLink 2 to the autopilot over UDP, TCP or serial, and the router
//! that lets ground-control stations (QGroundControl) share the link.
//!
//! What it does each turn of its one `select!` loop: reads frames from the vehicle (decoding
//! telemetry onto the bus through [`logic::LinkLogic`], answering TIMESYNC at once), sends what
//! the logic and the mailbox ask for, forwards the vehicle's frames to every route and the
//! routes' frames to the vehicle (raw, byte-exact, filtered per route by message id, as
//! mavlink-router does), and publishes every frame it reads or writes on the vehicle link as a
//! [`MavlinkFrame`] so a flight can be replayed from the log. Routes run in their own tasks with
//! bounded queues: a slow or dead GCS endpoint loses frames (counted), never the vehicle link.
//!
//! Latency-critical messages (ODOMETRY, GPS_RTCM_DATA) take the [`lane`] instead of the mailbox
//! ([`VehicleHandle::send_priority`]): on UDP they are written to the socket from the caller's
//! task, on streams they are queued ahead of everything else. The lane and the loop share one
//! encoder, so sequence numbers and signing timestamps stay in wire order.

pub mod lane;
pub mod logic;
pub mod transport;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use parcelgcs_config::{MavAddress, RouteConfig, VehicleConfig};
use parcelgcs_protocols::mav::common::MavMessage;
use parcelgcs_protocols::mav::{Encoder, Frame, FrameStats, Framer, SigningKey};
use tokio::sync::{Mutex, mpsc, oneshot, watch};
use tracing::{debug, info, warn};

use crate::bus::{Bus, CommandOutcome, Direction, LinkStats, MavlinkFrame};
use crate::supervisor::{ActorCtx, ActorResult};
use logic::{CommandRequest, LinkLogic, LinkParams, Output, Publish, ReplyId};
use transport::{Chunk, Transport};

/// What can go wrong for a caller of the handle.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    #[error("vehicle link actor is not running")]
    NotRunning,
    #[error("vehicle link mailbox is full")]
    Busy,
}

enum Request {
    Command(CommandRequest, oneshot::Sender<CommandOutcome>),
    Send(Box<MavMessage>),
}

/// The way in: cloneable, bounded.
#[derive(Debug, Clone)]
pub struct VehicleHandle {
    tx: mpsc::Sender<Request>,
    lane: Arc<lane::Lane>,
    local_addr: watch::Receiver<Option<SocketAddr>>,
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Request::Command(c, _) => write!(f, "Command({:?})", c.command),
            Request::Send(m) => write!(f, "Send({})", parcelgcs_protocols::mav::message_name(m)),
        }
    }
}

impl VehicleHandle {
    /// Sends a COMMAND_LONG and waits for its outcome (accepted, denied, failed, timeout, ...).
    pub async fn command(&self, request: CommandRequest) -> Result<CommandOutcome, LinkError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Request::Command(request, tx))
            .await
            .map_err(|_| LinkError::NotRunning)?;
        rx.await.map_err(|_| LinkError::NotRunning)
    }

    /// Queues a message for the vehicle without waiting (setpoints, odometry); fails when the
    /// mailbox is full rather than blocking the caller's control loop.
    pub fn send(&self, msg: MavMessage) -> Result<(), LinkError> {
        self.tx
            .try_send(Request::Send(Box::new(msg)))
            .map_err(|e| match e {
                mpsc::error::TrySendError::Full(_) => LinkError::Busy,
                mpsc::error::TrySendError::Closed(_) => LinkError::NotRunning,
            })
    }

    /// Sends a latency-critical message (ODOMETRY, GPS_RTCM_DATA) ahead of the mailbox: on a UDP
    /// link the datagram is written from the caller's task before this returns; on TCP or serial
    /// it is queued in front of everything in the mailbox. Never waits; fails only when the
    /// priority queue is full (the link restarting for long) or the link is gone.
    pub fn send_priority(&self, msg: MavMessage) -> Result<(), LinkError> {
        self.lane.send(msg)
    }

    /// The vehicle socket's local address once bound (port 0 in tests).
    pub async fn local_addr(&self) -> Option<SocketAddr> {
        let mut rx = self.local_addr.clone();
        rx.wait_for(|a| a.is_some()).await.ok().and_then(|a| *a)
    }
}

/// The actor's state that outlives one run: the mailbox, handed from a run to the next when
/// the supervisor restarts the link.
#[derive(Debug)]
pub struct VehicleLink {
    cfg: VehicleConfig,
    routes: Vec<RouteConfig>,
    mailbox: Arc<Mutex<mpsc::Receiver<Request>>>,
    priority: Arc<Mutex<mpsc::Receiver<Box<MavMessage>>>>,
    lane: Arc<lane::Lane>,
    local_addr: watch::Sender<Option<SocketAddr>>,
}

/// Mailbox depth: room for bursts of setpoints and odometry between two loop turns.
const MAILBOX: usize = 256;
/// Frames queued per route before a slow GCS loses them.
const ROUTE_QUEUE: usize = 1024;

impl VehicleLink {
    pub fn new(cfg: VehicleConfig, routes: Vec<RouteConfig>) -> (Self, VehicleHandle) {
        let (tx, rx) = mpsc::channel(MAILBOX);
        let (prio_tx, prio_rx) = mpsc::channel(lane::PRIORITY_QUEUE);
        let lane = Arc::new(lane::Lane::new(prio_tx));
        let (addr_tx, addr_rx) = watch::channel(None);
        let link = Self {
            cfg,
            routes,
            mailbox: Arc::new(Mutex::new(rx)),
            priority: Arc::new(Mutex::new(prio_rx)),
            lane: lane.clone(),
            local_addr: addr_tx,
        };
        (
            link,
            VehicleHandle {
                tx,
                lane,
                local_addr: addr_rx,
            },
        )
    }

    /// Whether the priority lane writes UDP datagrams from the caller's task (`true`, the
    /// default) or queues them for the link's loop like on TCP and serial (`false`: one task
    /// hop more; what `benches/mocap.rs` compares the direct write against).
    pub fn set_direct_lane(&self, direct: bool) {
        self.lane.set_direct(direct);
    }

    /// One run of the link, until cancelled or the transport fails.
    pub async fn run(&self, ctx: ActorCtx) -> ActorResult {
        let Ok(mut mailbox) = self.mailbox.clone().try_lock_owned() else {
            return Err("another run of the vehicle link still holds the mailbox".into());
        };
        let Ok(mut priority) = self.priority.clone().try_lock_owned() else {
            return Err("another run of the vehicle link still holds the priority queue".into());
        };
        let bus = ctx.bus.clone();
        let clock = *bus.clock();
        let mut vehicle = Transport::open(&self.cfg.address)
            .await
            .map_err(|e| format!("open {}: {e}", self.cfg.address))?;
        let _ = self.local_addr.send(vehicle.local_addr());
        info!(address = %self.cfg.address, "vehicle link open");

        let signing = match &self.cfg.signing {
            Some(s) => Some(SigningKey {
                key: s.try_key().map_err(|e| format!("signing key: {e}"))?,
                link_id: s.link_id,
                accept_unsigned: s.accept_unsigned,
            }),
            None => None,
        };
        let mut framer = Framer::new(signing.clone());
        self.lane.install(lane::RunTx {
            encoder: Encoder::new(self.cfg.system_id, self.cfg.component_id, signing),
            udp: vehicle.udp().map(|(sock, peer)| lane::UdpTx { sock, peer }),
            bus: bus.clone(),
            system_id: self.cfg.system_id,
            component_id: self.cfg.component_id,
        });
        let _installed = lane::Installed(&self.lane);
        let mut peer = vehicle.udp_peer();
        let mut logic = LinkLogic::new(link_params(&self.cfg), clock.now());

        // Routes: a task each, frames in through one bounded queue, out through one per route.
        let (from_routes_tx, mut from_routes) = mpsc::channel::<Frame>(ROUTE_QUEUE);
        let mut routes = Vec::new();
        for (i, r) in self.routes.iter().enumerate() {
            let (tx, rx) = mpsc::channel::<Arc<[u8]>>(ROUTE_QUEUE);
            let task = tokio::spawn(run_route(
                r.clone(),
                rx,
                from_routes_tx.clone(),
                bus.clone(),
                ctx.cancel.clone(),
                i,
            ));
            routes.push(RouteSlot {
                cfg: r.clone(),
                tx,
                dropped: 0,
                _task: AbortOnDrop(task),
            });
        }
        drop(from_routes_tx);

        let mut replies: std::collections::HashMap<ReplyId, oneshot::Sender<CommandOutcome>> =
            Default::default();
        let mut next_reply: ReplyId = 0;
        let mut stats = Counters::default();
        let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
        let mut buf = vec![0u8; 65_536];

        loop {
            // Priority first, every turn: whatever woke the loop, queued ODOMETRY and RTCM go out
            // before the mailbox is looked at again.
            while let Ok(m) = priority.try_recv() {
                self.send_encoded(&bus, &mut vehicle, &m).await;
            }
            let deadline = clock.instant_of(logic.next_deadline());
            let outputs = tokio::select! {
                _ = ctx.cancel.cancelled() => {
                    info!("vehicle link stopping");
                    return Ok(());
                }
                chunk = vehicle.recv(&mut buf) => {
                    let now = clock.now();
                    let chunk = chunk.map_err(|e| format!("vehicle link receive: {e}"))?;
                    let now_peer = vehicle.udp_peer();
                    if now_peer != peer && let Some(p) = now_peer {
                        // `udpin`: the lane sends where the vehicle last spoke from, as we do.
                        self.lane.set_peer(p);
                        peer = now_peer;
                    }
                    let frames = match chunk {
                        Chunk::Datagram(n) => framer.decode_datagram(&buf[..n]),
                        Chunk::Stream(n) => {
                            framer.push(&buf[..n]);
                            std::iter::from_fn(|| framer.next_frame()).collect()
                        }
                    };
                    let mut out = Vec::new();
                    for r in frames {
                        match r {
                            Ok(frame) => {
                                publish_frame(&bus, "vehicle", Direction::In, &frame.raw, &frame, now);
                                let raw: Arc<[u8]> = frame.raw.as_slice().into();
                                for route in routes.iter_mut() {
                                    route.offer(frame.msg_id, &raw);
                                }
                                out.extend(logic.on_frame(&frame, now));
                            }
                            Err(e) => debug!(error = %e, "dropped a malformed frame"),
                        }
                    }
                    out
                }
                Some(frame) = from_routes.recv() => {
                    // A GCS's frame: to the vehicle as it came, and to the other routes.
                    send_raw(&mut vehicle, &frame.raw, &mut stats).await;
                    publish_frame(&bus, "vehicle", Direction::Out, &frame.raw, &frame, clock.now());
                    Vec::new()
                }
                Some(m) = priority.recv() => {
                    self.send_encoded(&bus, &mut vehicle, &m).await;
                    Vec::new()
                }
                Some(req) = mailbox.recv() => {
                    let now = clock.now();
                    match req {
                        Request::Command(c, reply) => {
                            next_reply += 1;
                            replies.insert(next_reply, reply);
                            logic.command(next_reply, c, now)
                        }
                        Request::Send(m) => vec![Output::Send(*m)],
                    }
                }
                _ = tokio::time::sleep_until(deadline) => logic.tick(clock.now()),
                _ = stats_tick.tick() => {
                    let c = self.lane.counters();
                    let all = Counters {
                        frames_out: stats.frames_out + c.frames_out.load(Ordering::Relaxed),
                        bytes_out: stats.bytes_out + c.bytes_out.load(Ordering::Relaxed),
                        send_errors: stats.send_errors + c.send_errors.load(Ordering::Relaxed),
                    };
                    publish_stats(&bus, "vehicle", framer.stats(), &all);
                    for r in &routes {
                        if r.dropped > 0 {
                            warn!(route = %r.cfg.name, dropped = r.dropped, "route queue full");
                        }
                    }
                    Vec::new()
                }
            };
            for o in outputs {
                match o {
                    Output::Send(msg) => self.send_encoded(&bus, &mut vehicle, &msg).await,
                    Output::Publish(p) => publish(&bus, p),
                    Output::Reply(id, outcome) => {
                        if let Some(tx) = replies.remove(&id) {
                            // A caller that stopped waiting is normal, not an error.
                            let _ = tx.send(outcome);
                        }
                    }
                }
            }
        }
    }
}

impl VehicleLink {
    /// Encodes with the lane's encoder and sends from the loop: on UDP under the lane's lock
    /// (waiting for the socket outside it when the buffer is full), on streams as the stream's
    /// only writer. Publishes what went out.
    async fn send_encoded(&self, bus: &Bus, vehicle: &mut Transport, msg: &MavMessage) {
        loop {
            match self.lane.udp_send(msg) {
                Some(lane::UdpSend::Sent | lane::UdpSend::NoPeer) => return,
                Some(lane::UdpSend::Failed(e)) => {
                    debug!(error = %e, "send failed");
                    return;
                }
                Some(lane::UdpSend::WouldBlock) => {
                    let Some((sock, _)) = vehicle.udp() else {
                        return;
                    };
                    if sock.writable().await.is_err() {
                        return;
                    }
                }
                None => break,
            }
        }
        let Some(bytes) = self.lane.encode(msg) else {
            return;
        };
        let mut c = Counters::default();
        let sent = send_raw(vehicle, &bytes, &mut c).await;
        let counters = self.lane.counters();
        counters
            .frames_out
            .fetch_add(c.frames_out, Ordering::Relaxed);
        counters.bytes_out.fetch_add(c.bytes_out, Ordering::Relaxed);
        counters
            .send_errors
            .fetch_add(c.send_errors, Ordering::Relaxed);
        if sent {
            lane::publish_sent(bus, self.cfg.system_id, self.cfg.component_id, msg, bytes);
        }
    }
}

struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

struct RouteSlot {
    cfg: RouteConfig,
    tx: mpsc::Sender<Arc<[u8]>>,
    dropped: u64,
    _task: AbortOnDrop,
}

impl RouteSlot {
    fn offer(&mut self, msg_id: u32, raw: &Arc<[u8]>) {
        if self.cfg.forwards(msg_id) && self.tx.try_send(raw.clone()).is_err() {
            self.dropped += 1;
        }
    }
}

#[derive(Debug, Default)]
struct Counters {
    frames_out: u64,
    bytes_out: u64,
    send_errors: u64,
}

async fn send_raw(t: &mut Transport, bytes: &[u8], c: &mut Counters) -> bool {
    match t.send(bytes).await {
        Ok(true) => {
            c.frames_out += 1;
            c.bytes_out += bytes.len() as u64;
            true
        }
        Ok(false) => false,
        Err(e) => {
            // A refused datagram (nobody listening yet) is not fatal for UDP; count it.
            c.send_errors += 1;
            debug!(error = %e, "send failed");
            false
        }
    }
}

/// One GCS endpoint: reads its frames (to the vehicle, filtered) and writes the vehicle's.
async fn run_route(
    cfg: RouteConfig,
    mut to_gcs: mpsc::Receiver<Arc<[u8]>>,
    to_vehicle: mpsc::Sender<Frame>,
    bus: Bus,
    cancel: tokio_util::sync::CancellationToken,
    _index: usize,
) {
    let mut attempt = 0u32;
    loop {
        let mut t = match Transport::open(&cfg.address).await {
            Ok(t) => t,
            Err(e) => {
                // A route is not the vehicle: retry it quietly with backoff, forever.
                let delay = Duration::from_millis(200u64.saturating_mul(1 << attempt.min(6)));
                warn!(route = %cfg.name, error = %e, ?delay, "route open failed");
                attempt += 1;
                tokio::select! {
                    _ = cancel.cancelled() => return,
                    _ = tokio::time::sleep(delay) => continue,
                }
            }
        };
        attempt = 0;
        let mut framer = Framer::new(None);
        let mut c = Counters::default();
        let mut buf = vec![0u8; 65_536];
        let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = cancel.cancelled() => return,
                Some(raw) = to_gcs.recv() => { send_raw(&mut t, &raw, &mut c).await; }
                r = t.recv(&mut buf) => {
                    let frames = match r {
                        Ok(Chunk::Datagram(n)) => framer.decode_datagram(&buf[..n]),
                        Ok(Chunk::Stream(n)) => {
                            framer.push(&buf[..n]);
                            std::iter::from_fn(|| framer.next_frame()).collect()
                        }
                        Err(e) => {
                            warn!(route = %cfg.name, error = %e, "route closed; reopening");
                            break;
                        }
                    };
                    for f in frames.into_iter().flatten() {
                        if cfg.forwards(f.msg_id) {
                            let _ = to_vehicle.try_send(f);
                        }
                    }
                }
                _ = stats_tick.tick() => publish_stats(&bus, &cfg.name, framer.stats(), &c),
            }
        }
    }
}

fn link_params(cfg: &VehicleConfig) -> LinkParams {
    let period = |hz: f64| if hz > 0.0 { (1e9 / hz) as u64 } else { 0 };
    LinkParams {
        target_system: cfg.target_system,
        target_component: cfg.target_component,
        heartbeat_period_ns: period(cfg.heartbeat_rate_hz),
        link_timeout_ns: cfg.link_timeout_ms * 1_000_000,
        timesync_period_ns: period(cfg.timesync_rate_hz),
        timesync_max_rtt_ns: cfg.timesync_max_rtt_ms * 1_000_000,
        command_timeout_ns: cfg.command_timeout_ms * 1_000_000,
        command_retries: cfg.command_retries,
    }
}

fn wall_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

fn publish_frame(bus: &Bus, link: &str, direction: Direction, raw: &[u8], f: &Frame, now: u64) {
    bus.publish_stamped(crate::bus::Stamped {
        stamp_ns: now,
        msg: MavlinkFrame {
            link: link.into(),
            direction,
            system_id: f.system_id,
            component_id: f.component_id,
            msg_id: f.msg_id,
            bytes: raw.to_vec(),
        },
    });
}

fn publish_stats(bus: &Bus, link: &str, s: FrameStats, c: &Counters) {
    bus.publish(LinkStats {
        link: link.into(),
        frames_in: s.frames,
        frames_out: c.frames_out,
        bytes_in: s.bytes,
        bytes_out: c.bytes_out,
        bad_crc: s.bad_crc,
        bad_signature: s.bad_signature + s.unsigned_refused,
        unknown_message: s.unknown_message,
        garbage_bytes: s.garbage_bytes + s.bad_payload + s.bad_flags,
        filtered: 0,
        send_errors: c.send_errors,
    });
}

fn publish(bus: &Bus, p: Publish) {
    match p {
        Publish::Link(m) => {
            if m.up {
                info!(system = m.system_id, "vehicle link up");
            } else {
                warn!(system = m.system_id, reason = %m.reason, "vehicle link down");
            }
            bus.publish(m);
        }
        Publish::State(m) => {
            bus.publish(m);
        }
        Publish::SysStatus(m) => {
            bus.publish(m);
        }
        Publish::Attitude(m) => {
            bus.publish(m);
        }
        Publish::LocalPosition(m) => {
            bus.publish(m);
        }
        Publish::GlobalPosition(m) => {
            bus.publish(m);
        }
        Publish::GpsRaw(m) => {
            bus.publish(m);
        }
        Publish::Battery(m) => {
            bus.publish(m);
        }
        Publish::StatusText(m) => {
            info!(severity = m.severity, text = %m.text, "vehicle says");
            bus.publish(m);
        }
        Publish::CommandAck(m) => {
            bus.publish(m);
        }
        Publish::ParamValue(m) => {
            bus.publish(m);
        }
        Publish::Timesync(m) => {
            bus.publish(m);
        }
        Publish::CommandOutcome(m) => {
            info!(command = m.command, result = %m.result, attempts = m.attempts, "command done");
            bus.publish(m);
        }
    }
}

/// Is this address one the daemon listens on (so a test can learn its bound port)?
pub fn listens(addr: &MavAddress) -> bool {
    matches!(addr, MavAddress::UdpIn(_) | MavAddress::TcpIn(_))
}

#[cfg(test)]
mod tests;
