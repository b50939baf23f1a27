//! The vehicle link's priority lane: how latency-critical messages (ODOMETRY from the mocap actor,
//! GPS_RTCM_DATA from the RTK relay) reach the autopilot ahead of bulk traffic, without the task
//! hop through the link's mailbox.
//!
//! Why: the mailbox costs a second task wake-up between the producer and the socket. On the
//! shared 2-core machines that wake-up (often a thread hop between tokio workers) was what put
//! NatNet-in → ODOMETRY-out at 1.44× the floor relay (issue 6). The lane removes it for UDP and
//! puts priority traffic in front of the mailbox for byte streams.
//!
//! What it owns: the link's one MAVLink [`Encoder`] (sequence numbers and signing timestamps),
//! behind a `std` mutex that the link's own loop and every lane caller take to encode *and*
//! send. Encoding and the datagram write happen under the same lock, so frames leave in the
//! order of their sequence numbers and signing timestamps — a signed receiver rejects a
//! timestamp older than one it has seen, so the two must never be reordered on the wire.
//!
//! - UDP runs: [`Lane::send`] encodes and writes the datagram straight to the transport socket
//!   from the caller's task (`try_send_to`: a loopback or Wi-Fi send never waits in practice).
//!   Only if the socket buffer is full (`WouldBlock`) does the message go to the priority queue,
//!   where the link waits for the socket to become writable.
//! - TCP and serial runs: the stream belongs to the link's loop (two writers would interleave
//!   bytes of two frames), so the message goes to a small priority queue that the loop empties
//!   before anything else, each turn.
//! - No run (the supervisor is restarting the link): the priority queue holds it for the next run.
//!
//! Every frame sent is published on the bus as a [`MavlinkFrame`] after the write, so the
//! loggers' firehose still sees it without ever being on the path.
//!
//! Known limits: a frame encoded and then refused with `WouldBlock` leaves a gap in the sequence
//! numbers (the message itself is re-encoded and sent later); PX4 counts that as one lost packet.

use std::io;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use parcelgcs_protocols::mav::Encoder;
use parcelgcs_protocols::mav::common::MavMessage;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use crate::bus::{Bus, Direction, MavlinkFrame, Stamped};

use super::LinkError;

/// Priority queue depth: a few 60–360 Hz poses and one epoch of RTCM fragments (≤ 4 per frame,
/// ~5 frames a second) while the link is restarting or a stream write is slow.
pub(super) const PRIORITY_QUEUE: usize = 64;

/// Counters of frames the link encoded (lane and loop alike), shared across tasks.
#[derive(Debug, Default)]
pub(super) struct SentCounters {
    pub frames_out: AtomicU64,
    pub bytes_out: AtomicU64,
    pub send_errors: AtomicU64,
}

impl SentCounters {
    fn reset(&self) {
        self.frames_out.store(0, Ordering::Relaxed);
        self.bytes_out.store(0, Ordering::Relaxed);
        self.send_errors.store(0, Ordering::Relaxed);
    }
}

/// The UDP socket of a run and the peer it sends to (learned from the vehicle on `udpin`).
#[derive(Debug)]
pub(super) struct UdpTx {
    pub sock: Arc<UdpSocket>,
    pub peer: Option<SocketAddr>,
}

/// What one run of the link installs: its encoder, its socket when it is UDP, and where sent
/// frames are published.
#[derive(Debug)]
pub(super) struct RunTx {
    pub encoder: Encoder,
    pub udp: Option<UdpTx>,
    pub bus: Bus,
    pub system_id: u8,
    pub component_id: u8,
}

/// The outcome of one encode-and-write on a UDP run.
#[derive(Debug)]
pub(super) enum UdpSend {
    /// Written, counted and published for the loggers.
    Sent,
    /// `udpin` before the vehicle has spoken: nobody to send to, dropped (as the loop does).
    NoPeer,
    /// The socket buffer is full; nothing went out.
    WouldBlock,
    /// The kernel refused the datagram (counted).
    Failed(io::Error),
}

/// Shared between the handle(s) and the link's runs.
#[derive(Debug)]
pub struct Lane {
    tx: Mutex<Option<RunTx>>,
    counters: SentCounters,
    priority: mpsc::Sender<Box<MavMessage>>,
    /// false: UDP runs queue too, as streams do (to measure the direct write against the
    /// queue; see [`super::VehicleLink::set_direct_lane`]).
    direct: AtomicBool,
}

impl Lane {
    pub(super) fn new(priority: mpsc::Sender<Box<MavMessage>>) -> Self {
        Self {
            tx: Mutex::new(None),
            counters: SentCounters::default(),
            priority,
            direct: AtomicBool::new(true),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Option<RunTx>> {
        // A panic while holding the lock cannot leave the encoder half-updated in a way that
        // matters (the worst is one skipped sequence number), so a poisoned lock is used as is.
        self.tx.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(super) fn set_direct(&self, direct: bool) {
        self.direct.store(direct, Ordering::Relaxed);
    }

    pub(super) fn counters(&self) -> &SentCounters {
        &self.counters
    }

    /// A run starts: its encoder and socket become the lane's.
    pub(super) fn install(&self, run: RunTx) {
        self.counters.reset();
        *self.lock() = Some(run);
    }

    /// A run ends: the lane queues until the next one.
    pub(super) fn uninstall(&self) {
        *self.lock() = None;
    }

    /// `udpin`: the vehicle spoke from `peer`; later frames go there.
    pub(super) fn set_peer(&self, peer: SocketAddr) {
        if let Some(RunTx { udp: Some(u), .. }) = self.lock().as_mut() {
            u.peer = Some(peer);
        }
    }

    /// Encodes `msg` with the run's encoder and sends it, under one lock; a frame that went out
    /// is published for the loggers after the lock is released. Only for UDP runs; `None` when
    /// the run is not UDP (or there is no run).
    pub(super) fn udp_send(&self, msg: &MavMessage) -> Option<UdpSend> {
        let (bytes, bus, sys, comp) = {
            let mut guard = self.lock();
            let run = guard.as_mut()?;
            let udp = run.udp.as_ref()?;
            let Some(peer) = udp.peer else {
                return Some(UdpSend::NoPeer);
            };
            let bytes = run.encoder.encode(msg, super::wall_us());
            match udp.sock.try_send_to(&bytes, peer) {
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    return Some(UdpSend::WouldBlock);
                }
                Err(e) => {
                    // A refused datagram (nobody listening yet) is not fatal for UDP; count it.
                    self.counters.send_errors.fetch_add(1, Ordering::Relaxed);
                    return Some(UdpSend::Failed(e));
                }
            }
            (bytes, run.bus.clone(), run.system_id, run.component_id)
        };
        self.counters.frames_out.fetch_add(1, Ordering::Relaxed);
        self.counters
            .bytes_out
            .fetch_add(bytes.len() as u64, Ordering::Relaxed);
        publish_sent(&bus, sys, comp, msg, bytes);
        Some(UdpSend::Sent)
    }

    /// Encodes `msg` for a stream run (the caller writes the bytes; the loop is the stream's
    /// only writer, so encoding order is wire order). `None` without a run.
    pub(super) fn encode(&self, msg: &MavMessage) -> Option<Vec<u8>> {
        let mut guard = self.lock();
        let run = guard.as_mut()?;
        Some(run.encoder.encode(msg, super::wall_us()))
    }

    /// Sends a latency-critical message ahead of the mailbox: straight to the socket on a UDP
    /// run, else at the head of the link's queue. Never waits.
    pub fn send(&self, msg: MavMessage) -> Result<(), LinkError> {
        if !self.direct.load(Ordering::Relaxed) {
            return self.queue(msg);
        }
        match self.udp_send(&msg) {
            Some(UdpSend::Sent | UdpSend::NoPeer | UdpSend::Failed(_)) => Ok(()),
            Some(UdpSend::WouldBlock) | None => self.queue(msg),
        }
    }

    fn queue(&self, msg: MavMessage) -> Result<(), LinkError> {
        self.priority.try_send(Box::new(msg)).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => LinkError::Busy,
            mpsc::error::TrySendError::Closed(_) => LinkError::NotRunning,
        })
    }
}

/// Publishes a frame the link sent, for the loggers (non-blocking: the bus never waits).
pub(super) fn publish_sent(bus: &Bus, sys: u8, comp: u8, msg: &MavMessage, bytes: Vec<u8>) {
    bus.publish_stamped(Stamped {
        stamp_ns: bus.clock().now(),
        msg: MavlinkFrame {
            link: "vehicle".into(),
            direction: Direction::Out,
            system_id: sys,
            component_id: comp,
            msg_id: parcelgcs_protocols::mav::message_id(msg),
            bytes,
        },
    });
}

/// Removes the run's state from the lane when the run ends, however it ends.
pub(super) struct Installed<'a>(pub &'a Lane);

impl Drop for Installed<'_> {
    fn drop(&mut self) {
        self.0.uninstall();
    }
}
