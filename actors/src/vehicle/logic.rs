//! The vehicle link's decisions, sans-IO: heartbeat tracking, the TIMESYNC exchange, commands
//! with ACK wait and retries, and the decoding of telemetry into bus messages.
//!
//! `LinkLogic` is fed frames and ticks with the time (monotonic ns) and returns what to send and
//! what to publish; the actor in `mod.rs` only moves bytes. Commands: one COMMAND_LONG per command
//! id in flight (a second request of the same command waits its turn, as PX4's command queue
//! expects); each is re-sent with `confirmation` incremented every `command_timeout` until
//! `command_retries` retries are spent; MAV_RESULT_IN_PROGRESS extends the wait without a
//! re-send.

use std::collections::{HashMap, VecDeque};

use parcelgcs_protocols::mav::common::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult,
    MavState, MavType, TIMESYNC_DATA,
};
use parcelgcs_protocols::mav::{Frame, Px4Mode, TimesyncEstimator, TimesyncUpdate};

use crate::bus::{
    Attitude, CommandAckEvent, CommandOutcome, GlobalPosition, GpsRaw, LinkEvent, LocalPosition,
    ParamValueEvent, StatusText, SysStatus, TimesyncEstimate, VehicleBattery, VehicleState,
};
use crate::clock::MonoNs;

const MS: u64 = 1_000_000;

/// The link's settings, from `[vehicle]`.
#[derive(Debug, Clone)]
pub struct LinkParams {
    pub target_system: u8,
    pub target_component: u8,
    pub heartbeat_period_ns: u64,
    pub link_timeout_ns: u64,
    /// 0 disables our own TIMESYNC exchange (answers are always given).
    pub timesync_period_ns: u64,
    pub timesync_max_rtt_ns: u64,
    pub command_timeout_ns: u64,
    pub command_retries: u32,
}

impl Default for LinkParams {
    fn default() -> Self {
        Self {
            target_system: 1,
            target_component: 1,
            heartbeat_period_ns: 1000 * MS,
            link_timeout_ns: 3000 * MS,
            timesync_period_ns: 100 * MS,
            timesync_max_rtt_ns: 10 * MS,
            command_timeout_ns: 1000 * MS,
            command_retries: 3,
        }
    }
}

/// A command the daemon wants the vehicle to execute.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandRequest {
    pub command: MavCmd,
    pub params: [f32; 7],
    /// Who asked (an actor's name, "cli", "zenoh:<user>"): logged with the outcome.
    pub requested_by: String,
}

/// An opaque id the actor uses to route a command's outcome back to its caller.
pub type ReplyId = u64;

/// What the logic wants done.
// Outputs live for one loop turn in a short Vec; boxing the large MavMessage would cost an
// allocation per frame sent for no gain.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    Send(MavMessage),
    Publish(Publish),
    /// A command finished (accepted, refused, or given up on).
    Reply(ReplyId, CommandOutcome),
}

/// Bus messages the logic produces.
#[derive(Debug, Clone, PartialEq)]
pub enum Publish {
    Link(LinkEvent),
    State(VehicleState),
    SysStatus(SysStatus),
    Attitude(Attitude),
    LocalPosition(LocalPosition),
    GlobalPosition(GlobalPosition),
    GpsRaw(GpsRaw),
    Battery(VehicleBattery),
    StatusText(StatusText),
    CommandAck(CommandAckEvent),
    ParamValue(ParamValueEvent),
    Timesync(TimesyncEstimate),
    CommandOutcome(CommandOutcome),
}

#[derive(Debug)]
struct InFlight {
    reply: ReplyId,
    request: CommandRequest,
    attempts: u32,
    deadline: MonoNs,
}

#[derive(Debug)]
pub struct LinkLogic {
    p: LinkParams,
    up: bool,
    last_heartbeat: Option<MonoNs>,
    next_heartbeat: MonoNs,
    next_timesync: MonoNs,
    timesync: TimesyncEstimator,
    in_flight: HashMap<u32, InFlight>,
    waiting: VecDeque<(ReplyId, CommandRequest)>,
}

fn result_name(r: MavResult) -> &'static str {
    match r {
        MavResult::MAV_RESULT_ACCEPTED => "accepted",
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => "temporarily_rejected",
        MavResult::MAV_RESULT_DENIED => "denied",
        MavResult::MAV_RESULT_UNSUPPORTED => "unsupported",
        MavResult::MAV_RESULT_FAILED => "failed",
        MavResult::MAV_RESULT_IN_PROGRESS => "in_progress",
        MavResult::MAV_RESULT_CANCELLED => "cancelled",
        _ => "other",
    }
}

impl LinkLogic {
    pub fn new(p: LinkParams, now: MonoNs) -> Self {
        let timesync = TimesyncEstimator::new(
            p.timesync_max_rtt_ns,
            parcelgcs_protocols::mav::timesync::CONVERGENCE_WINDOW,
        );
        Self {
            p,
            up: false,
            last_heartbeat: None,
            next_heartbeat: now,
            next_timesync: now,
            timesync,
            in_flight: HashMap::new(),
            waiting: VecDeque::new(),
        }
    }

    pub fn is_up(&self) -> bool {
        self.up
    }

    pub fn timesync(&self) -> &TimesyncEstimator {
        &self.timesync
    }

    /// The earliest time `tick` has something to do.
    pub fn next_deadline(&self) -> MonoNs {
        let mut t = self.next_heartbeat;
        if self.p.timesync_period_ns > 0 {
            t = t.min(self.next_timesync);
        }
        if let (true, Some(last)) = (self.up, self.last_heartbeat) {
            t = t.min(last + self.p.link_timeout_ns);
        }
        for f in self.in_flight.values() {
            t = t.min(f.deadline);
        }
        t
    }

    /// Periodic work: our heartbeat, our timesync request, link timeout, command retries.
    pub fn tick(&mut self, now: MonoNs) -> Vec<Output> {
        let mut out = Vec::new();
        if now >= self.next_heartbeat {
            out.push(Output::Send(gcs_heartbeat()));
            self.next_heartbeat = now + self.p.heartbeat_period_ns;
        }
        if self.p.timesync_period_ns > 0 && now >= self.next_timesync {
            let (tc1, ts1) = TimesyncEstimator::request(now.max(1));
            out.push(Output::Send(MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1,
                ts1,
                target_system: self.p.target_system,
                target_component: self.p.target_component,
            })));
            self.next_timesync = now + self.p.timesync_period_ns;
        }
        if let (true, Some(last)) = (self.up, self.last_heartbeat)
            && now >= last + self.p.link_timeout_ns
        {
            self.up = false;
            out.push(Output::Publish(Publish::Link(LinkEvent {
                up: false,
                system_id: self.p.target_system,
                reason: format!("no heartbeat for {} ms", self.p.link_timeout_ns / MS),
            })));
        }
        let due: Vec<u32> = self
            .in_flight
            .iter()
            .filter(|(_, f)| now >= f.deadline)
            .map(|(&c, _)| c)
            .collect();
        for cmd in due {
            let Some(f) = self.in_flight.get_mut(&cmd) else {
                continue;
            };
            if f.attempts > self.p.command_retries {
                let f = self.in_flight.remove(&cmd);
                if let Some(f) = f {
                    out.extend(self.finish(f, "timeout"));
                }
                out.extend(self.start_waiting(cmd, now));
            } else {
                f.attempts += 1;
                f.deadline = now + self.p.command_timeout_ns;
                let msg = command_long(&self.p, &f.request, (f.attempts - 1) as u8);
                out.push(Output::Send(msg));
            }
        }
        out
    }

    /// A command from a caller.
    pub fn command(&mut self, reply: ReplyId, request: CommandRequest, now: MonoNs) -> Vec<Output> {
        let id = request.command as u32;
        if self.in_flight.contains_key(&id) {
            self.waiting.push_back((reply, request));
            return Vec::new();
        }
        self.launch(reply, request, now)
    }

    fn launch(&mut self, reply: ReplyId, request: CommandRequest, now: MonoNs) -> Vec<Output> {
        let id = request.command as u32;
        let msg = command_long(&self.p, &request, 0);
        self.in_flight.insert(
            id,
            InFlight {
                reply,
                request,
                attempts: 1,
                deadline: now + self.p.command_timeout_ns,
            },
        );
        vec![Output::Send(msg)]
    }

    fn start_waiting(&mut self, cmd: u32, now: MonoNs) -> Vec<Output> {
        let Some(pos) = self
            .waiting
            .iter()
            .position(|(_, r)| r.command as u32 == cmd)
        else {
            return Vec::new();
        };
        match self.waiting.remove(pos) {
            Some((reply, request)) => self.launch(reply, request, now),
            None => Vec::new(),
        }
    }

    fn finish(&self, f: InFlight, result: &str) -> Vec<Output> {
        let outcome = CommandOutcome {
            command: f.request.command as u16,
            result: result.into(),
            attempts: f.attempts,
            requested_by: f.request.requested_by.clone(),
        };
        vec![
            Output::Publish(Publish::CommandOutcome(outcome.clone())),
            Output::Reply(f.reply, outcome),
        ]
    }

    /// A frame from the vehicle link.
    pub fn on_frame(&mut self, frame: &Frame, now: MonoNs) -> Vec<Output> {
        let Some(msg) = &frame.message else {
            return Vec::new();
        };
        let mut out = Vec::new();
        let from_target = frame.system_id == self.p.target_system;
        match msg {
            MavMessage::TIMESYNC(ts) => {
                if let Some((tc1, ts1)) = TimesyncEstimator::answer(ts.tc1, ts.ts1, now.max(1)) {
                    out.push(Output::Send(MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1,
                        ts1,
                        target_system: frame.system_id,
                        target_component: frame.component_id,
                    })));
                } else if from_target {
                    let u = self.timesync.update(ts.tc1, ts.ts1, now);
                    if matches!(
                        u,
                        TimesyncUpdate::Used { .. } | TimesyncUpdate::HighRtt { .. }
                    ) {
                        out.push(Output::Publish(Publish::Timesync(TimesyncEstimate {
                            offset_ns: self.timesync.offset_ns(),
                            rtt_ns: match u {
                                TimesyncUpdate::Used { rtt_ns, .. }
                                | TimesyncUpdate::HighRtt { rtt_ns } => rtt_ns,
                                _ => 0,
                            },
                            converged: self.timesync.converged(),
                            discarded_high_rtt: self.timesync.discarded_high_rtt(),
                        })));
                    }
                }
            }
            _ if !from_target => {}
            MavMessage::HEARTBEAT(hb) => {
                // Only the autopilot's heartbeat counts for the link (not a camera's or a GCS's).
                if hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID {
                    self.last_heartbeat = Some(now);
                    if !self.up {
                        self.up = true;
                        out.push(Output::Publish(Publish::Link(LinkEvent {
                            up: true,
                            system_id: frame.system_id,
                            reason: "heartbeat received".into(),
                        })));
                    }
                    out.push(Output::Publish(Publish::State(vehicle_state(frame, hb))));
                }
            }
            MavMessage::COMMAND_ACK(ack) => {
                let id = ack.command as u32;
                out.push(Output::Publish(Publish::CommandAck(CommandAckEvent {
                    command: ack.command as u16,
                    result: ack.result as u8,
                    progress: ack.progress,
                })));
                if ack.result == MavResult::MAV_RESULT_IN_PROGRESS {
                    if let Some(f) = self.in_flight.get_mut(&id) {
                        f.deadline = now + self.p.command_timeout_ns;
                    }
                } else if let Some(f) = self.in_flight.remove(&id) {
                    out.extend(self.finish(f, result_name(ack.result)));
                    out.extend(self.start_waiting(id, now));
                }
            }
            other => {
                if let Some(p) = telemetry(other) {
                    out.push(Output::Publish(p));
                }
            }
        }
        out
    }
}

/// Our HEARTBEAT as a ground station (MAV_TYPE_GCS, no autopilot).
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn command_long(p: &LinkParams, r: &CommandRequest, confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: r.params[0],
        param2: r.params[1],
        param3: r.params[2],
        param4: r.params[3],
        param5: r.params[4],
        param6: r.params[5],
        param7: r.params[6],
        command: r.command,
        target_system: p.target_system,
        target_component: p.target_component,
        confirmation,
    })
}

fn vehicle_state(frame: &Frame, hb: &HEARTBEAT_DATA) -> VehicleState {
    let custom = hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED);
    let mode = if hb.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 && custom {
        Px4Mode::from_custom_mode(hb.custom_mode).name()
    } else {
        format!("CUSTOM({})", hb.custom_mode)
    };
    VehicleState {
        system_id: frame.system_id,
        component_id: frame.component_id,
        armed: hb
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        mode,
        custom_mode: hb.custom_mode,
        base_mode: hb.base_mode.bits(),
        system_status: hb.system_status as u8,
        autopilot: hb.autopilot as u8,
        vehicle_type: hb.mavtype as u8,
    }
}

fn text(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// Telemetry messages as bus messages, in SI units.
fn telemetry(msg: &MavMessage) -> Option<Publish> {
    Some(match msg {
        MavMessage::SYS_STATUS(s) => Publish::SysStatus(SysStatus {
            voltage_battery_v: f32::from(s.voltage_battery) / 1000.0,
            current_battery_a: f32::from(s.current_battery) / 100.0,
            battery_remaining_pct: s.battery_remaining,
            load_pct: f32::from(s.load) / 10.0,
            drop_rate_comm_pct: f32::from(s.drop_rate_comm) / 100.0,
            errors_comm: s.errors_comm,
            sensors_present: s.onboard_control_sensors_present.bits(),
            sensors_enabled: s.onboard_control_sensors_enabled.bits(),
            sensors_health: s.onboard_control_sensors_health.bits(),
        }),
        MavMessage::ATTITUDE(a) => Publish::Attitude(Attitude {
            time_boot_ms: a.time_boot_ms,
            roll_rad: a.roll,
            pitch_rad: a.pitch,
            yaw_rad: a.yaw,
            rollspeed_rad_s: a.rollspeed,
            pitchspeed_rad_s: a.pitchspeed,
            yawspeed_rad_s: a.yawspeed,
        }),
        MavMessage::LOCAL_POSITION_NED(l) => Publish::LocalPosition(LocalPosition {
            time_boot_ms: l.time_boot_ms,
            x_m: l.x,
            y_m: l.y,
            z_m: l.z,
            vx_m_s: l.vx,
            vy_m_s: l.vy,
            vz_m_s: l.vz,
        }),
        MavMessage::GLOBAL_POSITION_INT(g) => Publish::GlobalPosition(GlobalPosition {
            time_boot_ms: g.time_boot_ms,
            lat_deg: f64::from(g.lat) * 1e-7,
            lon_deg: f64::from(g.lon) * 1e-7,
            alt_msl_m: g.alt as f32 / 1000.0,
            relative_alt_m: g.relative_alt as f32 / 1000.0,
            vx_m_s: f32::from(g.vx) / 100.0,
            vy_m_s: f32::from(g.vy) / 100.0,
            vz_m_s: f32::from(g.vz) / 100.0,
            heading_deg: (g.hdg != u16::MAX).then(|| f32::from(g.hdg) / 100.0),
        }),
        MavMessage::GPS_RAW_INT(g) => Publish::GpsRaw(GpsRaw {
            time_usec: g.time_usec,
            fix_type: g.fix_type as u8,
            lat_deg: f64::from(g.lat) * 1e-7,
            lon_deg: f64::from(g.lon) * 1e-7,
            alt_msl_m: g.alt as f32 / 1000.0,
            eph_m: (g.eph != u16::MAX).then(|| f32::from(g.eph) / 100.0),
            epv_m: (g.epv != u16::MAX).then(|| f32::from(g.epv) / 100.0),
            satellites_visible: (g.satellites_visible != u8::MAX).then_some(g.satellites_visible),
        }),
        MavMessage::BATTERY_STATUS(b) => Publish::Battery(VehicleBattery {
            id: b.id,
            cell_voltages_v: b
                .voltages
                .iter()
                .chain(b.voltages_ext.iter())
                .take_while(|&&v| v != u16::MAX && v != 0)
                .map(|&v| f32::from(v) / 1000.0)
                .collect(),
            current_a: (b.current_battery != -1).then(|| f32::from(b.current_battery) / 100.0),
            remaining_pct: (b.battery_remaining != -1).then_some(b.battery_remaining),
            temperature_c: (b.temperature != i16::MAX).then(|| f32::from(b.temperature) / 100.0),
            current_consumed_mah: (b.current_consumed != -1).then_some(b.current_consumed),
        }),
        MavMessage::STATUSTEXT(s) => Publish::StatusText(StatusText {
            severity: s.severity as u8,
            text: text(&s.text[..]),
        }),
        MavMessage::PARAM_VALUE(p) => Publish::ParamValue(ParamValueEvent {
            name: text(&p.param_id[..]),
            value: p.param_value,
            param_type: p.param_type as u8,
            index: p.param_index,
            count: p.param_count,
        }),
        _ => return None,
    })
}

#[cfg(test)]
mod tests;
