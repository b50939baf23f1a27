//! The battery actor: every propulsion module's battery from its UAVCAN power board, the safety
//! policy over all of them, and the commands that policy sends the vehicle.
//!
//! Why it exists: PX4 tracks at most four batteries, and a parcel drone has up to sixteen
//! modules (128 on one CAN bus in theory); the paper's ground station reads them all and acts on
//! the number of discharged ones (issue 9).
//!
//! One `select!` loop moves messages between I/O and the sans-IO [`policy::Policy`]: CAN frames
//! (through [`transport::CanTransport`] and the DroneCAN reassembler) become BatteryInfo and
//! NodeStatus inputs; the vehicle link's [`VehicleBattery`] messages (BATTERY_STATUS) are the
//! second source; a 10 Hz tick finds silent modules. What the policy decides goes out as
//! [`BatteryModule`] states and latched [`SafetyEvent`]s on the bus, each logged with its
//! numbers, and as COMMAND_LONGs through [`VehicleHandle::command`] (the vehicle link waits for
//! the ACK and resends); their outcomes come back to the policy, which falls back from a refused
//! return to land and re-sends a refused land.
//!
//! A CAN transport that fails is reopened here, with the supervisor's backoff, rather than by
//! failing the run: the policy keeps running meanwhile, so a dead adapter makes every module
//! silent and then lost, which is itself the safety event. The policy's state lives in the actor
//! and is handed from one run to the next, so a restart of the run re-sends nothing that was
//! latched.

pub mod policy;
pub mod transport;

/// The actor's name under the supervisor, and the source of its safety events and commands;
/// the daemon recognises the battery watch's escalations by it.
pub const NAME: &str = "battery";

#[cfg(test)]
mod tests;

use std::sync::Arc;
use std::time::Duration;

use parcelgcs_config::{BatteryAction, BatteryConfig};
use parcelgcs_protocols::dronecan::{Message, Reassembler, ReassemblerConfig, known_signature};
use parcelgcs_protocols::mav::common::MavCmd;
use tokio::sync::{Mutex, mpsc};
use tokio::time::Instant;
use tracing::{debug, error, info, warn};

use crate::bus::{Bus, CanLinkStats, SafetyEvent, VehicleBattery};
use crate::supervisor::{ActorCtx, ActorResult, Backoff};
use crate::vehicle::VehicleHandle;
use crate::vehicle::logic::CommandRequest;
use policy::{Input, Output, Policy, Reading};
use transport::{CanError, CanTransport};

/// 10 Hz: finds a silent module within a tenth of a second of its `lost_after`, and re-sends a
/// land on time; cheap (one pass over at most 128 modules).
const TICK: Duration = Duration::from_millis(100);
/// A handler that takes longer than this is logged: at 128 modules × 10 Hz a turn of the loop
/// has under a millisecond on average.
const HANDLER_BUDGET: Duration = Duration::from_millis(10);
/// 0 °C in kelvin (BatteryInfo carries kelvin).
const ZERO_CELSIUS_K: f32 = 273.15;

/// The actor. Its policy state outlives a run, so the supervisor may restart it.
#[derive(Debug)]
pub struct BatteryActor {
    cfg: BatteryConfig,
    vehicle: Option<VehicleHandle>,
    backoff: Backoff,
    policy: Arc<Mutex<Policy>>,
}

/// What became of a command, on its way back to the loop.
#[derive(Debug)]
struct Done {
    action: BatteryAction,
    accepted: bool,
    result: String,
}

impl BatteryActor {
    /// The actor for `[battery]`; commands go to `vehicle` (none: events only). A CAN transport
    /// that fails is reopened after `backoff`'s delays.
    pub fn new(cfg: BatteryConfig, vehicle: Option<VehicleHandle>, backoff: Backoff) -> Self {
        let policy = Arc::new(Mutex::new(Policy::from_config(&cfg)));
        Self {
            cfg,
            vehicle,
            backoff,
            policy,
        }
    }

    /// One run, until cancelled.
    pub async fn run(&self, ctx: ActorCtx) -> ActorResult {
        let Ok(mut policy) = self.policy.clone().try_lock_owned() else {
            return Err("another run of the battery actor still holds its policy".into());
        };
        let bus = ctx.bus.clone();
        let clock = *bus.clock();
        let mut autopilot = bus.subscribe::<VehicleBattery>();
        let mut reassembler = Reassembler::new(ReassemblerConfig::default(), known_signature);
        let (done_tx, mut done_rx) = mpsc::channel::<Done>(16);
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
        let mut link = Link::new(&self.cfg, self.backoff);
        let mut decode_errors = 0u64;
        info!(can = %self.cfg.can, modules = self.cfg.module.len(), "battery actor running");

        loop {
            let (wants_open, reopen_at) = (link.wants_open(), link.reopen_at);
            let out = tokio::select! {
                _ = ctx.cancel.cancelled() => {
                    info!("battery actor stopping");
                    return Ok(());
                }
                r = link.recv() => {
                    let started = Instant::now();
                    let now = clock.now();
                    let out = match r {
                        Some(frame) => match reassembler.push(&frame, Duration::from_nanos(now)) {
                            Ok(Some(transfer)) => match Message::decode(&transfer) {
                                Ok(Some(m)) => policy.step(input_of(transfer.id.source_node_id, m), now),
                                Ok(None) => Output::default(),
                                Err(e) => {
                                    decode_errors += 1;
                                    debug!(node = transfer.id.source_node_id, error = %e, "undecodable payload");
                                    Output::default()
                                }
                            },
                            Ok(None) => Output::default(),
                            Err(e) => {
                                debug!(error = %e, "dronecan frame refused");
                                Output::default()
                            }
                        },
                        None => Output::default(),
                    };
                    budget(started, "can frame");
                    out
                }
                _ = tokio::time::sleep_until(reopen_at), if wants_open => {
                    link.open(&bus, &reassembler, decode_errors, policy.stats().unknown).await;
                    Output::default()
                }
                m = autopilot.recv() => match m {
                    Ok(b) => policy.step(
                        Input::Autopilot { battery_id: b.msg.id, reading: reading_of_autopilot(&b.msg) },
                        clock.now(),
                    ),
                    Err(_) => return Err("the bus closed".into()),
                },
                Some(done) = done_rx.recv() => policy.step(
                    Input::CommandDone { action: done.action, accepted: done.accepted, result: done.result },
                    clock.now(),
                ),
                _ = tick.tick() => {
                    let now = clock.now();
                    reassembler.expire(Duration::from_nanos(now));
                    policy.step(Input::Tick, now)
                }
                _ = stats_tick.tick() => {
                    link.publish_stats(&bus, &reassembler, decode_errors, policy.stats().unknown);
                    Output::default()
                }
            };
            self.act(&bus, out, &done_tx);
        }
    }

    fn act(&self, bus: &Bus, out: Output, done_tx: &mpsc::Sender<Done>) {
        for m in out.modules {
            bus.publish(m);
        }
        for e in out.events {
            log_event(&e);
            bus.publish(e);
        }
        for action in out.commands {
            let command = match action {
                BatteryAction::Return => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
                BatteryAction::Land => MavCmd::MAV_CMD_NAV_LAND,
                BatteryAction::None | BatteryAction::Warn => continue,
            };
            let Some(vehicle) = self.vehicle.clone() else {
                let _ = done_tx.try_send(Done {
                    action,
                    accepted: false,
                    result: "no_vehicle_link".into(),
                });
                continue;
            };
            let tx = done_tx.clone();
            // The wait for the ACK (and the link's resends) must not stall the loop.
            tokio::spawn(async move {
                let request = CommandRequest {
                    command,
                    params: command_params(action),
                    requested_by: NAME.into(),
                };
                let done = match vehicle.command(request).await {
                    Ok(o) => Done {
                        action,
                        accepted: o.result == "accepted",
                        result: o.result,
                    },
                    Err(e) => Done {
                        action,
                        accepted: false,
                        result: e.to_string(),
                    },
                };
                let _ = tx.send(done).await;
            });
        }
    }
}

/// The battery watch itself has failed (its actor panicked or lost the bus, and the supervisor
/// escalated it): until it runs again every module is as good as lost. Publishes a safety event
/// of kind "actor_failed" (the offboard actor stops its trajectory on any safety event) and sends
/// `[battery] on_actor_failure` to the vehicle with the link's ACK wait and retries. Whoever
/// receives the escalation calls it, once per run: a watch that keeps failing must not command in
/// a storm. Returns the vehicle's answer ("accepted", "denied", "timeout", "no_vehicle_link"), or
/// `None` when the action commands nothing.
pub async fn fail_safe(
    bus: &Bus,
    vehicle: Option<&VehicleHandle>,
    cfg: &BatteryConfig,
    error: &str,
) -> Option<String> {
    let action = cfg.on_actor_failure;
    let commands = matches!(action, BatteryAction::Return | BatteryAction::Land);
    let modules = u32::try_from(cfg.module.len()).unwrap_or(u32::MAX);
    let event = SafetyEvent {
        source: NAME.into(),
        kind: "actor_failed".into(),
        action: action.name().into(),
        commanded: commands.then(|| action.name().into()),
        message: format!(
            "the battery safety actor failed ({error}); no module is watched: {}",
            action.name()
        ),
        discharged: 0,
        lost: modules,
        modules_total: modules,
        modules: Vec::new(),
    };
    log_event(&event);
    bus.publish(event);
    let command = match action {
        BatteryAction::Return => MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
        BatteryAction::Land => MavCmd::MAV_CMD_NAV_LAND,
        BatteryAction::None | BatteryAction::Warn => return None,
    };
    let Some(vehicle) = vehicle else {
        return Some("no_vehicle_link".into());
    };
    let request = CommandRequest {
        command,
        params: command_params(action),
        requested_by: NAME.into(),
    };
    Some(match vehicle.command(request).await {
        Ok(o) => o.result,
        Err(e) => e.to_string(),
    })
}

/// COMMAND_LONG parameters: RTL has none; for LAND, NaN yaw and position mean "here, as is"
/// (MAVLink's convention for MAV_CMD_NAV_LAND), abort altitude and precision-land mode 0.
fn command_params(action: BatteryAction) -> [f32; 7] {
    match action {
        BatteryAction::Land => [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        _ => [0.0; 7],
    }
}

fn budget(started: Instant, what: &str) {
    let took = started.elapsed();
    if took > HANDLER_BUDGET {
        warn!(
            handler = what,
            took_ms = took.as_millis() as u64,
            "battery handler over budget"
        );
    }
}

/// A decoded DroneCAN message as a policy input.
pub fn input_of(node_id: u8, m: Message) -> Input {
    match m {
        Message::BatteryInfo(b) => Input::Board {
            node_id,
            reading: Reading {
                voltage_v: b.voltage_v,
                current_a: b.current_a,
                temperature_c: b.temperature_k - ZERO_CELSIUS_K,
                // 0..=100 by the DSDL; anything above is a board that does not know.
                state_of_charge_pct: (b.state_of_charge_pct <= 100)
                    .then_some(b.state_of_charge_pct),
                status_flags: b.status_flags.bits(),
            },
        },
        Message::NodeStatus(status) => Input::Status { node_id, status },
    }
}

/// A BATTERY_STATUS as a reading. The pack voltage is the sum of the cells, or cell 0 alone
/// when it is the only one: MAVLink's rule for a battery whose cells are not measured is the
/// whole voltage in cell 0 and the others unset.
pub fn reading_of_autopilot(b: &VehicleBattery) -> Reading {
    let voltage_v = match b.cell_voltages_v.as_slice() {
        [] => f32::NAN,
        [whole] => *whole,
        cells => cells.iter().sum(),
    };
    Reading {
        voltage_v,
        current_a: b.current_a.unwrap_or(f32::NAN),
        temperature_c: b.temperature_c.unwrap_or(f32::NAN),
        state_of_charge_pct: b
            .remaining_pct
            .and_then(|p| u8::try_from(p).ok())
            .filter(|p| *p <= 100),
        status_flags: 0,
    }
}

fn log_event(e: &SafetyEvent) {
    let numbers: Vec<String> = e
        .modules
        .iter()
        .map(|m| {
            format!(
                "motor {} node {}: {:.2} V ({:.3} V/cell), {:.1} A, {} %, flags {:#x}",
                m.motor,
                m.node_id,
                m.voltage_v,
                m.cell_voltage_v,
                m.current_a,
                m.state_of_charge_pct
                    .map_or("?".to_owned(), |s| s.to_string()),
                m.status_flags
            )
        })
        .collect();
    let numbers = numbers.join("; ");
    let commanded = e.commanded.as_deref().unwrap_or("-");
    match e.action.as_str() {
        "land" | "return" => error!(
            kind = %e.kind, action = %e.action, commanded, discharged = e.discharged,
            lost = e.lost, modules = %numbers, "battery safety: {}", e.message
        ),
        _ => warn!(
            kind = %e.kind, action = %e.action, commanded, discharged = e.discharged,
            lost = e.lost, modules = %numbers, "battery safety: {}", e.message
        ),
    }
}

/// The CAN side: the open transport, or when to try again.
struct Link {
    address: parcelgcs_config::CanAddress,
    bitrate_kbps: u32,
    replay_speed: f64,
    backoff: Backoff,
    transport: Option<CanTransport>,
    failures_in_a_row: u32,
    reopens: u32,
    reopen_at: Instant,
    /// A replayed log has ended: nothing to reopen.
    finished: bool,
    totals: transport::TransportStats,
}

impl Link {
    fn new(cfg: &BatteryConfig, backoff: Backoff) -> Self {
        Self {
            address: cfg.can.clone(),
            bitrate_kbps: cfg.bitrate_kbps,
            replay_speed: cfg.replay_speed,
            backoff,
            transport: None,
            failures_in_a_row: 0,
            reopens: 0,
            reopen_at: Instant::now(),
            finished: false,
            totals: Default::default(),
        }
    }

    fn wants_open(&self) -> bool {
        self.transport.is_none() && !self.finished
    }

    async fn open(&mut self, bus: &Bus, r: &Reassembler, decode_errors: u64, unknown: u64) {
        match CanTransport::open(&self.address, self.bitrate_kbps, self.replay_speed).await {
            Ok(t) => {
                info!(can = %self.address, "can link open");
                self.transport = Some(t);
            }
            Err(e) => self.failed(&e),
        }
        self.publish_stats(bus, r, decode_errors, unknown);
    }

    fn failed(&mut self, e: &CanError) {
        let delay = self.backoff.delay(self.failures_in_a_row);
        self.failures_in_a_row = self.failures_in_a_row.saturating_add(1);
        self.reopens = self.reopens.saturating_add(1);
        self.reopen_at = Instant::now() + delay;
        warn!(can = %self.address, error = %e, backoff_ms = delay.as_millis() as u64, "can link failed; reopening");
    }

    /// The next frame; pending while closed.
    async fn recv(&mut self) -> Option<parcelgcs_protocols::dronecan::CanFrame> {
        let Some(t) = self.transport.as_mut() else {
            return std::future::pending().await;
        };
        match t.recv().await {
            Ok(Some(frame)) => {
                self.failures_in_a_row = 0;
                Some(frame)
            }
            Ok(None) => {
                info!(can = %self.address, "candump replay finished");
                self.fold_stats();
                self.transport = None;
                self.finished = true;
                None
            }
            Err(e) => {
                self.fold_stats();
                self.transport = None;
                self.failed(&e);
                None
            }
        }
    }

    fn fold_stats(&mut self) {
        if let Some(t) = &self.transport {
            let s = t.stats();
            self.totals.frames += s.frames;
            self.totals.line_errors += s.line_errors;
            self.totals.not_classic += s.not_classic;
            self.totals.commands_answered += s.commands_answered;
        }
    }

    fn publish_stats(&self, bus: &Bus, r: &Reassembler, decode_errors: u64, unknown: u64) {
        let now = self
            .transport
            .as_ref()
            .map(|t| t.stats())
            .unwrap_or_default();
        let s = r.stats();
        bus.publish(CanLinkStats {
            link: self.address.to_string(),
            open: self.transport.is_some(),
            frames: self.totals.frames + now.frames,
            transfers: s.transfers,
            transfer_errors: s.errors(),
            line_errors: self.totals.line_errors + now.line_errors,
            decode_errors,
            unknown_nodes: unknown,
            reopens: self.reopens,
        });
    }
}
