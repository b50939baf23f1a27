//! Missions over the vehicle link: upload, clear, start in AUTO.MISSION, and follow.
//!
//! [`MissionClient`] drives the sans-IO [`logic::Transaction`] over a [`VehicleHandle`]: it sends
//! through the handle and hears the vehicle through the bus's raw [`MavlinkFrame`]s (decoded
//! here, so the vehicle link needs no mission-specific code). [`follow`] is a small actor that
//! publishes [`MissionEvent`]s from MISSION_CURRENT and MISSION_ITEM_REACHED. [`plan`] builds the
//! paper's outdoor flight.
//!
//! Entry points for the daemon: `MissionClient::new(handle, bus, target)`, then `upload`,
//! `clear`, `start`; `follow(bus, total, cancel)` as a supervised task; `home_from_vehicle` to
//! take the vehicle's position as home.
//!
//! Known limits: frames on a signed link are decoded without the key (the vehicle link already
//! checked them); one transaction at a time per client.

pub mod logic;
pub mod plan;

use parcelgcs_protocols::mav::Framer;
use parcelgcs_protocols::mav::common::{MISSION_ITEM_INT_DATA, MavCmd, MavMessage};
use parcelgcs_protocols::mav::px4_mode::Px4Mode;
use tokio_util::sync::CancellationToken;

use crate::bus::{Bus, Direction, GlobalPosition, MavlinkFrame, MissionEvent, Subscriber};
use crate::vehicle::VehicleHandle;
use crate::vehicle::logic::CommandRequest;
use logic::{
    DEFAULT_RETRIES, DEFAULT_TIMEOUT_NS, Follower, MissionError, Progress, Target, Transaction,
};
use plan::Home;

/// Decodes the vehicle's frames from the bus.
struct Incoming {
    frames: Subscriber<MavlinkFrame>,
    framer: Framer,
    system: u8,
}

impl Incoming {
    fn new(bus: &Bus, system: u8) -> Self {
        Self {
            frames: bus.subscribe::<MavlinkFrame>(),
            framer: Framer::new(None),
            system,
        }
    }

    /// The next message from the target system; None when the bus closed.
    async fn next(&mut self) -> Option<MavMessage> {
        loop {
            let f = self.frames.recv().await.ok()?;
            if f.msg.direction != Direction::In || f.msg.system_id != self.system {
                continue;
            }
            for r in self.framer.decode_datagram(&f.msg.bytes) {
                if let Ok(frame) = r
                    && let Some(m) = frame.message
                {
                    return Some(m);
                }
            }
        }
    }
}

/// The client side of the MISSION protocol, plus the commands that start a mission.
#[derive(Debug, Clone)]
pub struct MissionClient {
    vehicle: VehicleHandle,
    bus: Bus,
    target: Target,
    /// Per-message timeout, ns.
    pub timeout_ns: u64,
    pub retries: u32,
}

impl MissionClient {
    pub fn new(vehicle: VehicleHandle, bus: Bus, target: Target) -> Self {
        Self {
            vehicle,
            bus,
            target,
            timeout_ns: DEFAULT_TIMEOUT_NS,
            retries: DEFAULT_RETRIES,
        }
    }

    fn send(&self, msg: MavMessage) -> Result<(), MissionError> {
        self.vehicle.send(msg).map_err(|_| MissionError::LinkDown)
    }

    async fn transact(
        &self,
        incoming: &mut Incoming,
        mut t: Transaction,
        first: MavMessage,
    ) -> Result<(), MissionError> {
        let clock = *self.bus.clock();
        self.send(first)?;
        loop {
            if let Some(r) = t.result() {
                return r.clone();
            }
            let deadline = t.deadline().map(|d| clock.instant_of(d));
            let out = tokio::select! {
                m = incoming.next() => {
                    let Some(m) = m else { return Err(MissionError::LinkDown) };
                    t.on_message(&m, clock.now())
                }
                _ = async {
                    match deadline {
                        Some(d) => tokio::time::sleep_until(d).await,
                        None => std::future::pending().await,
                    }
                } => t.tick(clock.now()),
            };
            if let Some(m) = out {
                self.send(m)?;
            }
        }
    }

    /// Uploads `items` (renumbered from 0); the vehicle's MISSION_ACK ends it.
    pub async fn upload(&self, items: Vec<MISSION_ITEM_INT_DATA>) -> Result<(), MissionError> {
        let total = items.len() as u16;
        let mut incoming = Incoming::new(&self.bus, self.target.system);
        let now = self.bus.clock().now();
        let r = match Transaction::upload(self.target, items, self.timeout_ns, self.retries, now) {
            Ok((t, first)) => self.transact(&mut incoming, t, first).await,
            Err(e) => Err(e),
        };
        self.bus.publish(MissionEvent {
            kind: if r.is_ok() {
                "uploaded"
            } else {
                "upload_failed"
            }
            .into(),
            seq: total,
            total,
            detail: r.as_ref().err().map(|e| e.to_string()).unwrap_or_default(),
        });
        r
    }

    /// Clears the vehicle's mission.
    pub async fn clear(&self) -> Result<(), MissionError> {
        let mut incoming = Incoming::new(&self.bus, self.target.system);
        let now = self.bus.clock().now();
        let (t, first) = Transaction::clear(self.target, self.timeout_ns, self.retries, now);
        let r = self.transact(&mut incoming, t, first).await;
        if r.is_ok() {
            self.bus.publish(MissionEvent {
                kind: "cleared".into(),
                seq: 0,
                total: 0,
                detail: String::new(),
            });
        }
        r
    }

    async fn command(&self, command: MavCmd, params: [f32; 7]) -> Result<(), MissionError> {
        let outcome = self
            .vehicle
            .command(CommandRequest {
                command,
                params,
                requested_by: "mission".into(),
            })
            .await
            .map_err(|_| MissionError::LinkDown)?;
        if outcome.result == "accepted" {
            Ok(())
        } else {
            Err(MissionError::Refused {
                result: format!("{command:?}: {}", outcome.result),
            })
        }
    }

    /// Arms and switches to AUTO.MISSION (PX4 then flies from the first item, take-off included).
    pub async fn start(&self) -> Result<(), MissionError> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await?;
        let (p1, p2, p3) = Px4Mode::AutoMission.do_set_mode_params();
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
        )
        .await?;
        self.bus.publish(MissionEvent {
            kind: "started".into(),
            seq: 0,
            total: 0,
            detail: "armed, AUTO.MISSION".into(),
        });
        Ok(())
    }
}

/// Publishes the progress of a mission of `total` items until cancelled or the last item is
/// reached. Returns the items reached, in order.
pub async fn follow(bus: Bus, system: u8, total: u16, cancel: CancellationToken) -> Vec<u16> {
    let mut incoming = Incoming::new(&bus, system);
    let mut follower = Follower::new(total);
    loop {
        let m = tokio::select! {
            _ = cancel.cancelled() => return follower.reached().to_vec(),
            m = incoming.next() => m,
        };
        let Some(m) = m else {
            return follower.reached().to_vec();
        };
        for p in follower.on_message(&m) {
            let (kind, seq) = match p {
                Progress::Current(s) => ("current", s),
                Progress::Reached(s) => ("reached", s),
                Progress::Finished => ("finished", total.saturating_sub(1)),
            };
            bus.publish(MissionEvent {
                kind: kind.into(),
                seq,
                total,
                detail: String::new(),
            });
            if p == Progress::Finished {
                return follower.reached().to_vec();
            }
        }
    }
}

/// The vehicle's position as home: the next GLOBAL_POSITION_INT from the vehicle on the bus.
pub async fn home_from_vehicle(bus: &Bus) -> Option<Home> {
    let mut sub = bus.subscribe::<GlobalPosition>();
    let g = sub.recv().await.ok()?;
    Some(Home {
        lat_deg: g.msg.lat_deg,
        lon_deg: g.msg.lon_deg,
        alt_msl_m: f64::from(g.msg.alt_msl_m),
    })
}

#[cfg(test)]
mod tests;
