//! The offboard experiment's decisions, sans-IO: when to stream, when to ask for OFFBOARD, when
//! to arm, which Table 2 point to send, and what to do when something goes wrong.
//!
//! [`OffboardLogic::step`] takes one [`Input`] and the daemon's monotonic time and returns what
//! to do ([`Output`]): setpoints to send, commands to issue, phase events to publish. The actor
//! only moves messages between the bus, the vehicle link and this struct.
//!
//! The sequence (PX4's offboard rules): stream setpoints for `warmup_s` at `rate_hz` (PX4 only
//! accepts OFFBOARD once a stream faster than 2 Hz is alive), then either request OFFBOARD
//! (engage by command) or wait for the operator to switch to it on the RC (the paper's way);
//! once the vehicle reports OFFBOARD, arm; once armed, start the flight clock and stream Table 2.
//! On operator abort, mocap dropout, vehicle link loss or a battery safety event that asks for
//! an action, streaming of new points stops and the configured hold or land is commanded — unless
//! the battery actor already commanded something, which is never overridden. If the vehicle
//! leaves OFFBOARD mid-flight the operator has taken over: streaming stops and nothing is
//! commanded. At the end of the landing the vehicle is put in AUTO.LAND, which disarms on the
//! ground.
//!
//! Known limits: one flight per instance (a new flight is a new [`OffboardLogic`]).

use parcelgcs_airframe::trajectory::{Phase, Setpoint, Trajectory};
use parcelgcs_protocols::mav::px4_mode::Px4Mode;

/// How OFFBOARD is entered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engage {
    /// The actor requests OFFBOARD with DO_SET_MODE.
    Command,
    /// The operator switches to OFFBOARD on the RC; the actor waits for it (paper, §IV.C.3).
    RcSwitch,
}

/// What to command when the experiment is aborted in flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AbortAction {
    /// AUTO.LOITER: hold position where it is.
    Hold,
    /// AUTO.LAND: land where it is.
    Land,
}

impl AbortAction {
    pub fn mode(self) -> Px4Mode {
        match self {
            AbortAction::Hold => Px4Mode::AutoLoiter,
            AbortAction::Land => Px4Mode::AutoLand,
        }
    }
}

/// The logic's settings (from the `[offboard]` config section).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardParams {
    /// Setpoint stream rate. Must exceed PX4's 2 Hz proof-of-life; 50 Hz by default.
    pub rate_hz: f64,
    /// How long the stream runs before OFFBOARD is requested (or awaited).
    pub warmup_s: f64,
    pub engage: Engage,
    /// How long to wait for OFFBOARD (after the request, or for the operator) and for arming.
    pub engage_timeout_s: f64,
    pub on_abort: AbortAction,
}

/// PX4's offboard proof-of-life: a setpoint stream slower than this is "lost" (COM_OF_LOSS_T
/// aside, PX4 requires more than 2 Hz; PX4 user guide, Offboard mode).
pub const PX4_MIN_STREAM_HZ: f64 = 2.0;

impl Default for OffboardParams {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            // One second of stream: MAVROS's and PX4's offboard examples send for about that
            // long (100 points at 20 Hz / 10 points) before switching.
            warmup_s: 1.0,
            engage: Engage::Command,
            engage_timeout_s: 10.0,
            on_abort: AbortAction::Land,
        }
    }
}

/// A command for the vehicle link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleCommand {
    SetMode(Px4Mode),
    Arm,
}

/// Why the experiment stopped early.
#[derive(Debug, Clone, PartialEq)]
pub enum AbortCause {
    Operator(String),
    MocapDropout,
    LinkLost,
    /// A battery safety event: its kind and what the battery actor commanded itself, if anything.
    Safety {
        kind: String,
        commanded: Option<String>,
    },
    /// The vehicle left OFFBOARD in flight (the operator took over on the RC).
    ModeChanged(String),
    /// OFFBOARD or arming did not happen in time, or was refused.
    Engage(String),
    /// The pre-flight check failed.
    Preflight(String),
}

impl AbortCause {
    pub fn describe(&self) -> String {
        match self {
            AbortCause::Operator(r) => format!("operator abort: {r}"),
            AbortCause::MocapDropout => "mocap dropout".into(),
            AbortCause::LinkLost => "vehicle link lost".into(),
            AbortCause::Safety { kind, commanded } => match commanded {
                Some(c) => format!("battery safety event {kind} (battery actor commanded {c})"),
                None => format!("battery safety event {kind}"),
            },
            AbortCause::ModeChanged(m) => format!("vehicle left OFFBOARD for {m}"),
            AbortCause::Engage(r) => r.clone(),
            AbortCause::Preflight(r) => format!("pre-flight check failed: {r}"),
        }
    }
}

/// Everything the logic reacts to.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// The stream timer fired (every 1 / rate_hz).
    Tick,
    /// The operator asked to fly; the pre-flight check passed (`Ok`) or failed (`Err(why)`).
    Start(Result<(), String>),
    /// The vehicle's state (heartbeat).
    Vehicle {
        armed: bool,
        mode: String,
    },
    LinkUp(bool),
    MocapLost(bool),
    Safety {
        kind: String,
        action: String,
        commanded: Option<String>,
    },
    Abort(String),
    /// A command finished; `accepted` false means denied, failed or timed out (`detail`).
    CommandDone {
        command: VehicleCommand,
        accepted: bool,
        detail: String,
    },
}

/// Where the experiment is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Idle,
    /// Streaming the ground point before OFFBOARD.
    Warmup,
    /// OFFBOARD requested or awaited from the RC.
    AwaitOffboard,
    /// Arm requested.
    Arming,
    /// Flying Table 2.
    Flying,
    Done,
    Aborted,
}

/// What the logic wants done.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Send this point as SET_POSITION_TARGET_LOCAL_NED.
    Setpoint(Setpoint),
    Command(VehicleCommand),
    /// A phase change for the bus and the log: the phase name, flight time, detail.
    Event {
        phase: String,
        t_s: f64,
        detail: String,
    },
}

/// The offboard experiment's state machine.
#[derive(Debug, Clone)]
pub struct OffboardLogic {
    p: OffboardParams,
    traj: Trajectory,
    stage: Stage,
    /// When the current stage began, ns.
    stage_ns: u64,
    /// Flight-time zero (armed), ns.
    t0_ns: Option<u64>,
    last_phase: Option<Phase>,
    mode: String,
    armed: bool,
    sent: u64,
}

fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

impl OffboardLogic {
    pub fn new(p: OffboardParams, traj: Trajectory) -> Self {
        Self {
            p,
            traj,
            stage: Stage::Idle,
            stage_ns: 0,
            t0_ns: None,
            last_phase: None,
            mode: String::new(),
            armed: false,
            sent: 0,
        }
    }

    pub fn stage(&self) -> Stage {
        self.stage
    }

    pub fn trajectory(&self) -> &Trajectory {
        &self.traj
    }

    /// Setpoints produced so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// The stream period the actor's timer must use: never slower than PX4's proof-of-life.
    pub fn period_s(&self) -> f64 {
        1.0 / self.p.rate_hz.max(PX4_MIN_STREAM_HZ * 1.5)
    }

    /// Flight time at `now_ns`, once armed.
    pub fn flight_time_s(&self, now_ns: u64) -> Option<f64> {
        self.t0_ns.map(|t0| secs(now_ns.saturating_sub(t0)))
    }

    fn streaming(&self) -> bool {
        matches!(
            self.stage,
            Stage::Warmup | Stage::AwaitOffboard | Stage::Arming | Stage::Flying
        )
    }

    fn enter(&mut self, stage: Stage, now_ns: u64) {
        self.stage = stage;
        self.stage_ns = now_ns;
    }

    fn event(&self, phase: &str, now_ns: u64, detail: impl Into<String>) -> Output {
        Output::Event {
            phase: phase.into(),
            t_s: self.flight_time_s(now_ns).unwrap_or(0.0),
            detail: detail.into(),
        }
    }

    fn abort(&mut self, cause: AbortCause, now_ns: u64) -> Vec<Output> {
        if matches!(self.stage, Stage::Done | Stage::Aborted) {
            return Vec::new();
        }
        let airborne = self.armed || matches!(self.stage, Stage::Flying);
        let mut out = vec![self.event("aborted", now_ns, cause.describe())];
        let command = match &cause {
            // The operator holds the sticks, or the battery actor already chose: leave it be.
            AbortCause::ModeChanged(_)
            | AbortCause::Safety {
                commanded: Some(_), ..
            } => None,
            _ if airborne => Some(self.p.on_abort.mode()),
            _ => None,
        };
        if let Some(mode) = command {
            out.push(Output::Command(VehicleCommand::SetMode(mode)));
        }
        self.enter(Stage::Aborted, now_ns);
        out
    }

    /// One step of the state machine.
    pub fn step(&mut self, input: Input, now_ns: u64) -> Vec<Output> {
        match input {
            Input::Start(check) => {
                if self.stage != Stage::Idle {
                    return Vec::new();
                }
                if let Err(why) = check {
                    return self.abort(AbortCause::Preflight(why), now_ns);
                }
                self.enter(Stage::Warmup, now_ns);
                vec![self.event(
                    "warmup",
                    now_ns,
                    "streaming the ground point before OFFBOARD",
                )]
            }
            Input::Tick => self.tick(now_ns),
            Input::Vehicle { armed, mode } => self.vehicle(armed, mode, now_ns),
            Input::LinkUp(true) => Vec::new(),
            Input::LinkUp(false) => self.abort_if_active(AbortCause::LinkLost, now_ns),
            Input::MocapLost(true) => self.abort_if_active(AbortCause::MocapDropout, now_ns),
            Input::MocapLost(false) => Vec::new(),
            Input::Safety {
                kind,
                action,
                commanded,
            } => {
                // "none" and "warn" ask for nothing; anything else ends the experiment.
                if matches!(action.as_str(), "none" | "warn") {
                    Vec::new()
                } else {
                    self.abort_if_active(AbortCause::Safety { kind, commanded }, now_ns)
                }
            }
            Input::Abort(reason) => self.abort_if_active(AbortCause::Operator(reason), now_ns),
            Input::CommandDone {
                command,
                accepted,
                detail,
            } => {
                if accepted {
                    return Vec::new();
                }
                match (command, self.stage) {
                    (VehicleCommand::SetMode(Px4Mode::Offboard), Stage::AwaitOffboard)
                    | (VehicleCommand::Arm, Stage::Arming) => self.abort(
                        AbortCause::Engage(format!("{command:?} refused: {detail}")),
                        now_ns,
                    ),
                    _ => Vec::new(),
                }
            }
        }
    }

    fn abort_if_active(&mut self, cause: AbortCause, now_ns: u64) -> Vec<Output> {
        if self.streaming() {
            self.abort(cause, now_ns)
        } else {
            Vec::new()
        }
    }

    fn vehicle(&mut self, armed: bool, mode: String, now_ns: u64) -> Vec<Output> {
        let was_armed = self.armed;
        self.armed = armed;
        self.mode = mode;
        let offboard = self.mode == Px4Mode::Offboard.name();
        let mut out = Vec::new();
        match self.stage {
            Stage::AwaitOffboard if offboard => {
                out.push(self.event("offboard", now_ns, "vehicle in OFFBOARD"));
                if armed {
                    out.extend(self.start_flight(now_ns));
                } else {
                    self.enter(Stage::Arming, now_ns);
                    out.push(Output::Command(VehicleCommand::Arm));
                }
            }
            Stage::Arming if armed && offboard => out.extend(self.start_flight(now_ns)),
            Stage::Arming | Stage::Flying if !offboard => {
                out.extend(self.abort(AbortCause::ModeChanged(self.mode.clone()), now_ns));
            }
            Stage::Flying if was_armed && !armed => {
                out.extend(self.abort(AbortCause::Operator("vehicle disarmed".into()), now_ns));
            }
            _ => {}
        }
        out
    }

    fn start_flight(&mut self, now_ns: u64) -> Vec<Output> {
        self.enter(Stage::Flying, now_ns);
        self.t0_ns = Some(now_ns);
        self.last_phase = None;
        Vec::new()
    }

    fn tick(&mut self, now_ns: u64) -> Vec<Output> {
        let mut out = Vec::new();
        let waited = secs(now_ns.saturating_sub(self.stage_ns));
        match self.stage {
            Stage::Idle | Stage::Done | Stage::Aborted => return out,
            Stage::Warmup if waited >= self.p.warmup_s => {
                self.enter(Stage::AwaitOffboard, now_ns);
                match self.p.engage {
                    Engage::Command => {
                        out.push(Output::Command(VehicleCommand::SetMode(Px4Mode::Offboard)));
                        out.push(self.event("engage", now_ns, "OFFBOARD requested"));
                    }
                    Engage::RcSwitch => out.push(self.event(
                        "engage",
                        now_ns,
                        "waiting for the operator to switch to OFFBOARD on the RC",
                    )),
                }
            }
            Stage::AwaitOffboard | Stage::Arming if waited >= self.p.engage_timeout_s => {
                let what = if self.stage == Stage::Arming {
                    "arming"
                } else {
                    "OFFBOARD"
                };
                return self.abort(
                    AbortCause::Engage(format!("no {what} within {} s", self.p.engage_timeout_s)),
                    now_ns,
                );
            }
            _ => {}
        }
        let t = self.flight_time_s(now_ns).unwrap_or(0.0);
        let sp = self.traj.sample(t);
        if self.stage == Stage::Flying && self.last_phase != Some(sp.phase) {
            self.last_phase = Some(sp.phase);
            if sp.phase == Phase::Done {
                self.enter(Stage::Done, now_ns);
                out.push(self.event("done", now_ns, "Table 2 flown; AUTO.LAND to disarm"));
                out.push(Output::Command(VehicleCommand::SetMode(Px4Mode::AutoLand)));
                return out;
            }
            out.push(self.event(sp.phase.as_str(), now_ns, ""));
        }
        self.sent += 1;
        out.push(Output::Setpoint(sp));
        out
    }
}

#[cfg(test)]
#[path = "logic_tests.rs"]
mod tests;
