//! The offboard actor: flies the paper's indoor experiment (Table 2) by streaming
//! SET_POSITION_TARGET_LOCAL_NED (position, velocity, acceleration, yaw and yaw rate) to PX4.
//!
//! It owns the experiment's run: the pre-flight check when the operator starts it
//! ([`preflight`]), the stream timer, the commands (OFFBOARD, arm, hold/land) and the bus events
//! of every phase. The decisions are [`logic::OffboardLogic`]'s; this loop only feeds it the bus
//! (vehicle state, link, mocap dropout, battery safety events), its mailbox (start, abort) and
//! the stream timer, and carries out what it returns. Commands run in their own tasks so that
//! waiting for an ACK never pauses the stream. Every streamed point is also published as
//! [`OffboardSetpoint`] so the analysis can compare the flight against exactly what was sent.
//!
//! Known limits: one flight per actor run; the pre-flight's parameter item compares the
//! parameters the caller lists against PARAM_VALUEs the vehicle has sent (the actor requests
//! each with PARAM_REQUEST_READ when started and waits for them up to `param_wait`).

pub mod logic;
pub mod preflight;

use std::collections::BTreeMap;
use std::time::Duration;

use parcelgcs_airframe::trajectory::{Geofence, Setpoint, Table2, Trajectory};
use parcelgcs_config::{OffboardAbort, OffboardConfig, OffboardEngage};
use parcelgcs_protocols::mav::common::{
    self, MavCmd, MavFrame, MavMessage, PositionTargetTypemask,
};
use tokio::sync::{mpsc, oneshot};
use tokio::time::{Instant, MissedTickBehavior};
use tracing::{info, warn};

use crate::bus::{
    BatteryModule, Bus, LinkEvent, LocalPosition, MocapDropout, MocapPose, MocapStatus,
    OffboardEvent, OffboardSetpoint, ParamValueEvent, PreflightReport, SafetyEvent, VehicleState,
};
use crate::supervisor::{ActorCtx, ActorResult};
use crate::vehicle::VehicleHandle;
use crate::vehicle::logic::CommandRequest;
use logic::{Input, OffboardLogic, OffboardParams, Output, VehicleCommand};
use preflight::{PreflightInputs, PreflightLimits};

/// How the operator (CLI, demo, Zenoh) drives the actor.
#[derive(Debug)]
enum Request {
    Start(oneshot::Sender<PreflightReport>),
    Abort(String),
}

/// The way in: cloneable, bounded.
#[derive(Debug, Clone)]
pub struct OffboardHandle {
    tx: mpsc::Sender<Request>,
}

/// The actor is gone.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("offboard actor is not running")]
pub struct NotRunning;

impl OffboardHandle {
    /// Runs the pre-flight check and, if it passes, starts the experiment; returns the report.
    pub async fn start(&self) -> Result<PreflightReport, NotRunning> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Request::Start(tx))
            .await
            .map_err(|_| NotRunning)?;
        rx.await.map_err(|_| NotRunning)
    }

    /// Stops streaming new points and commands the configured hold or land.
    pub async fn abort(&self, reason: impl Into<String>) -> Result<(), NotRunning> {
        self.tx
            .send(Request::Abort(reason.into()))
            .await
            .map_err(|_| NotRunning)
    }
}

/// What the actor needs besides the trajectory.
#[derive(Debug, Clone)]
pub struct OffboardSettings {
    pub params: OffboardParams,
    pub geofence: Geofence,
    pub limits: PreflightLimits,
    /// The plan's parameters the vehicle must hold (name, value).
    pub expected_params: Vec<(String, f32)>,
    /// Modules the plan has (0: unknown).
    pub modules_expected: u32,
    /// How long a start waits for the PARAM_VALUE answers before judging the parameters.
    pub param_wait: Duration,
}

impl OffboardSettings {
    /// The settings and the Table 2 parameters an `[offboard]` section asks for (the start at
    /// the local origin, heading North; the plan's parameters and module count are the caller's).
    pub fn from_config(c: &OffboardConfig) -> (Self, Table2) {
        let params = OffboardParams {
            rate_hz: c.rate_hz,
            warmup_s: c.warmup_ms as f64 / 1000.0,
            engage: match c.engage {
                OffboardEngage::Command => logic::Engage::Command,
                OffboardEngage::RcSwitch => logic::Engage::RcSwitch,
            },
            engage_timeout_s: c.engage_timeout_ms as f64 / 1000.0,
            on_abort: match c.on_abort {
                OffboardAbort::Hold => logic::AbortAction::Hold,
                OffboardAbort::Land => logic::AbortAction::Land,
            },
        };
        let table2 = Table2 {
            altitude_m: c.altitude_m,
            takeoff_s: c.takeoff_s,
            hold_before_s: c.hold_before_s,
            lissajous_s: c.lissajous_s,
            hold_after_s: c.hold_after_s,
            land_s: c.land_s,
            amplitude_m: [c.amplitude_north_m, c.amplitude_east_m, c.amplitude_down_m],
            ramp_s: c.ramp_s,
            ..Table2::default()
        };
        // The fence reaches a little below the start so the take-off point itself is inside.
        let geofence = Geofence {
            min_ned_m: [-c.fence_north_m, -c.fence_east_m, -c.fence_ceiling_m],
            max_ned_m: [c.fence_north_m, c.fence_east_m, FENCE_FLOOR_MARGIN_M],
        };
        let limits = PreflightLimits {
            mocap_min_rate_hz: c.mocap_min_rate_hz,
            estimator_tolerance_m: c.estimator_tolerance_m,
            battery_min_pct: c.battery_min_pct,
            skip: c.preflight_skip.clone(),
            ..PreflightLimits::default()
        };
        let settings = Self {
            params,
            geofence,
            limits,
            expected_params: Vec::new(),
            modules_expected: 0,
            param_wait: Duration::from_secs(2),
        };
        (settings, table2)
    }
}

/// How far below the start the fence reaches: 0.3 m, room for the estimate's noise on the ground.
const FENCE_FLOOR_MARGIN_M: f64 = 0.3;

/// The actor.
#[derive(Debug)]
pub struct OffboardActor {
    settings: OffboardSettings,
    traj: Trajectory,
    vehicle: VehicleHandle,
    rx: mpsc::Receiver<Request>,
}

/// A command's outcome on its way back to the loop.
#[derive(Debug)]
struct Done {
    command: VehicleCommand,
    accepted: bool,
    detail: String,
}

/// The MAVLink message for one trajectory point: every field used (position, velocity,
/// acceleration as feed-forward, yaw and yaw rate), local NED.
pub fn setpoint_message(sp: &Setpoint, target_system: u8, time_boot_ms: u32) -> MavMessage {
    let f = |x: f64| x as f32;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(common::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        target_system,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: PositionTargetTypemask::empty(),
        x: f(sp.position_ned_m[0]),
        y: f(sp.position_ned_m[1]),
        z: f(sp.position_ned_m[2]),
        vx: f(sp.velocity_ned_m_s[0]),
        vy: f(sp.velocity_ned_m_s[1]),
        vz: f(sp.velocity_ned_m_s[2]),
        afx: f(sp.acceleration_ned_m_s2[0]),
        afy: f(sp.acceleration_ned_m_s2[1]),
        afz: f(sp.acceleration_ned_m_s2[2]),
        yaw: f(sp.yaw_rad),
        yaw_rate: f(sp.yaw_rate_rad_s),
    })
}

/// The bus copy of a streamed point.
pub fn bus_setpoint(sp: &Setpoint) -> OffboardSetpoint {
    OffboardSetpoint {
        t_s: sp.t_s,
        phase: sp.phase.as_str().into(),
        position_ned_m: sp.position_ned_m,
        velocity_ned_m_s: sp.velocity_ned_m_s,
        acceleration_ned_m_s2: sp.acceleration_ned_m_s2,
        yaw_rad: sp.yaw_rad,
        yaw_rate_rad_s: sp.yaw_rate_rad_s,
    }
}

fn command_request(c: VehicleCommand) -> CommandRequest {
    let (command, params) = match c {
        VehicleCommand::SetMode(mode) => {
            let (p1, p2, p3) = mode.do_set_mode_params();
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
            )
        }
        VehicleCommand::Arm => (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    };
    CommandRequest {
        command,
        params,
        requested_by: "offboard".into(),
    }
}

/// Mailbox depth: a start and an abort or two.
const MAILBOX: usize = 8;

impl OffboardActor {
    pub fn new(
        settings: OffboardSettings,
        traj: Trajectory,
        vehicle: VehicleHandle,
    ) -> (Self, OffboardHandle) {
        let (tx, rx) = mpsc::channel(MAILBOX);
        (
            Self {
                settings,
                traj,
                vehicle,
                rx,
            },
            OffboardHandle { tx },
        )
    }

    /// One flight, until it is done or aborted and the operator's handle is dropped, or until
    /// cancelled.
    pub async fn run(mut self, ctx: ActorCtx) -> ActorResult {
        let bus = ctx.bus.clone();
        let mut logic = OffboardLogic::new(self.settings.params, self.traj);
        let period = Duration::from_secs_f64(logic.period_s());
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut state_rx = bus.subscribe::<VehicleState>();
        let mut link_rx = bus.subscribe::<LinkEvent>();
        let mut dropout_rx = bus.subscribe::<MocapDropout>();
        let mut safety_rx = bus.subscribe::<SafetyEvent>();
        let mut mstatus_rx = bus.subscribe::<MocapStatus>();
        let mut pose_rx = bus.subscribe::<MocapPose>();
        let mut lpos_rx = bus.subscribe::<LocalPosition>();
        let mut param_rx = bus.subscribe::<ParamValueEvent>();
        let mut batt_rx = bus.subscribe::<BatteryModule>();
        let (done_tx, mut done_rx) = mpsc::channel::<Done>(8);
        let mut seen = PreflightInputs {
            expected_params: self.settings.expected_params.clone(),
            modules_expected: self.settings.modules_expected,
            vehicle_params: BTreeMap::new(),
            ..PreflightInputs::default()
        };
        let mut target_system = 1u8;
        // A start waiting for the parameters to come back: (reply, deadline).
        let mut pending: Option<(oneshot::Sender<PreflightReport>, Instant)> = None;
        let started = Instant::now();
        let mut mailbox_open = true;
        loop {
            let now = bus.clock().now();
            let mut outputs = Vec::new();
            tokio::select! {
                _ = ctx.cancel.cancelled() => {
                    outputs.extend(logic.step(Input::Abort("daemon shutting down".into()), now));
                    self.carry_out(&bus, &mut logic, outputs, target_system, started, &done_tx);
                    return Ok(());
                }
                req = self.rx.recv(), if mailbox_open => match req {
                    None => mailbox_open = false,
                    Some(Request::Abort(reason)) => outputs.extend(logic.step(Input::Abort(reason), now)),
                    Some(Request::Start(reply)) => {
                        for (name, _) in &seen.expected_params {
                            let _ = self.vehicle.send(param_request(name, target_system));
                        }
                        let wait = if seen.expected_params.is_empty() { Duration::ZERO } else { self.settings.param_wait };
                        pending = Some((reply, Instant::now() + wait));
                    }
                },
                _ = tick.tick() => {
                    if let Some((_, deadline)) = &pending {
                        let all_in = seen.expected_params.iter().all(|(n, _)| seen.vehicle_params.contains_key(n));
                        if (all_in || Instant::now() >= *deadline)
                            && let Some((reply, _)) = pending.take() {
                                let report = self.preflight(&seen, &logic, now);
                                bus.publish(report.clone());
                                let verdict = if report.passed { Ok(()) } else { Err(failed_items(&report)) };
                                info!(passed = report.passed, "offboard pre-flight check");
                                outputs.extend(logic.step(Input::Start(verdict), now));
                                let _ = reply.send(report);
                            }
                    }
                    outputs.extend(logic.step(Input::Tick, now));
                }
                Ok(m) = state_rx.recv() => {
                    target_system = m.msg.system_id;
                    seen.last_heartbeat_ns = Some(m.stamp_ns);
                    outputs.extend(logic.step(Input::Vehicle { armed: m.msg.armed, mode: m.msg.mode }, now));
                }
                Ok(m) = link_rx.recv() => outputs.extend(logic.step(Input::LinkUp(m.msg.up), now)),
                Ok(m) = dropout_rx.recv() => outputs.extend(logic.step(Input::MocapLost(m.msg.lost), now)),
                Ok(m) = safety_rx.recv() => outputs.extend(logic.step(Input::Safety {
                    kind: m.msg.kind, action: m.msg.action, commanded: m.msg.commanded,
                }, now)),
                Ok(m) = mstatus_rx.recv() => seen.mocap_status = Some(m.msg),
                Ok(m) = pose_rx.recv() => seen.mocap_pose = Some(m.msg),
                Ok(m) = lpos_rx.recv() => seen.local_position = Some(m.msg),
                Ok(m) = param_rx.recv() => { seen.vehicle_params.insert(m.msg.name, m.msg.value); }
                Ok(m) = batt_rx.recv() => { seen.batteries.insert(m.msg.motor, m.msg); }
                Some(d) = done_rx.recv() => {
                    if !d.accepted {
                        warn!(command = ?d.command, detail = %d.detail, "offboard command not accepted");
                    }
                    outputs.extend(logic.step(Input::CommandDone { command: d.command, accepted: d.accepted, detail: d.detail }, now));
                }
            }
            self.carry_out(&bus, &mut logic, outputs, target_system, started, &done_tx);
            if matches!(logic.stage(), logic::Stage::Done | logic::Stage::Aborted) && !mailbox_open
            {
                return Ok(());
            }
        }
    }

    fn preflight(
        &self,
        seen: &PreflightInputs,
        logic: &OffboardLogic,
        now: u64,
    ) -> PreflightReport {
        let (passed, items) = preflight::check(
            seen,
            logic.trajectory(),
            &self.settings.geofence,
            logic.period_s(),
            &self.settings.limits,
            now,
        );
        PreflightReport { passed, items }
    }

    fn carry_out(
        &self,
        bus: &Bus,
        _logic: &mut OffboardLogic,
        outputs: Vec<Output>,
        target_system: u8,
        started: Instant,
        done_tx: &mpsc::Sender<Done>,
    ) {
        for o in outputs {
            match o {
                Output::Setpoint(sp) => {
                    let boot_ms = started.elapsed().as_millis().min(u128::from(u32::MAX)) as u32;
                    if let Err(e) = self
                        .vehicle
                        .send(setpoint_message(&sp, target_system, boot_ms))
                    {
                        warn!(error = %e, "offboard setpoint not queued");
                    }
                    bus.publish(bus_setpoint(&sp));
                }
                Output::Event { phase, t_s, detail } => {
                    info!(phase = %phase, t_s, detail = %detail, "offboard phase");
                    bus.publish(OffboardEvent { phase, t_s, detail });
                }
                Output::Command(command) => {
                    let vehicle = self.vehicle.clone();
                    let tx = done_tx.clone();
                    tokio::spawn(async move {
                        let done = match vehicle.command(command_request(command)).await {
                            Ok(o) => Done {
                                command,
                                accepted: o.result == "accepted",
                                detail: o.result,
                            },
                            Err(e) => Done {
                                command,
                                accepted: false,
                                detail: e.to_string(),
                            },
                        };
                        let _ = tx.send(done).await;
                    });
                }
            }
        }
    }
}

fn failed_items(r: &PreflightReport) -> String {
    r.items
        .iter()
        .filter(|i| {
            matches!(
                i.status,
                preflight::Status::Fail | preflight::Status::Unavailable
            )
        })
        .map(|i| format!("{}: {}", i.name, i.detail))
        .collect::<Vec<_>>()
        .join("; ")
}

fn param_request(name: &str, target_system: u8) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(common::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system,
        target_component: 1,
        param_id: name.into(),
    })
}

#[cfg(test)]
mod tests;
