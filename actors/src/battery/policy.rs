//! The battery safety policy, sans-IO: module readings, NodeStatus, command outcomes and ticks
//! in, module states, latched safety events and vehicle commands out.
//!
//! Per module it keeps the last reading and decides *discharged* (cell voltage under load or
//! state of charge past its threshold for the hold time, with hysteresis on the way back; a
//! configured BMS flag at once) and *lost* (heard, then silent for `lost_after`, or a NodeStatus
//! saying offline). Over all modules it applies the policy table: the count of discharged modules
//! against each rule, a lost module, a pair (the two modules of a belt) of which one used markedly
//! more charge than the other.
//!
//! Latching: every cause (a rule reached, a module lost, a pair imbalanced, a command refused)
//! yields one [`SafetyEvent`] the first time and never again, however often the readings that
//! caused it come back; a module that recovers does not re-arm it. Commands only escalate: the
//! vehicle is sent `return` or `land` only when stronger than anything sent before, so a storm
//! of causes sends at most two commands. A refused return falls back to land; a refused land is
//! re-sent [`LAND_RETRIES`] times, [`LAND_RETRY_INTERVAL_NS`] apart.
//!
//! Two sources: a module's power board over DroneCAN, and the autopilot's BATTERY_STATUS for a
//! module that `mavlink_battery_id` maps. The second is a fallback: its readings are used only
//! while the board has been silent for `lost_after`, so a module is lost only when both are.
//!
//! Known limits: a module never heard is not counted as lost (the drone may not be powered yet;
//! pre-flight checks are another actor's job); latches last for the life of the actor (one per
//! flight of the daemon); the imbalance check needs state of charge from both modules of a pair.

use std::collections::HashMap;

use parcelgcs_config::{BatteryAction, BatteryConfig};
use parcelgcs_protocols::dronecan::{Health, Mode, NodeStatus};

use crate::bus::{BatteryModule, SafetyEvent};
use crate::clock::MonoNs;

const MS: u64 = 1_000_000;

/// Re-sends of a land command the vehicle refused or never acknowledged.
pub const LAND_RETRIES: u32 = 3;
/// 2 s between land re-sends: after the vehicle link's own resends (3 × 1 s by default) have
/// failed, a refusal is a vehicle state (not armed yet, in a failsafe) that takes a moment to
/// change, not a lost packet.
pub const LAND_RETRY_INTERVAL_NS: u64 = 2000 * MS;

/// The policy's settings, from `[battery]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyParams {
    pub cells_in_series: u32,
    pub discharged_cell_v: f32,
    pub cell_hysteresis_v: f32,
    /// 0 turns the charge criterion off.
    pub discharged_soc_pct: u8,
    pub soc_hysteresis_pct: u8,
    pub discharged_flags: u16,
    pub hold_ns: u64,
    pub lost_after_ns: u64,
    /// (count, action) per rule; a count of 0 is off.
    pub rules: [(u32, BatteryAction); 3],
    pub lost_action: BatteryAction,
    pub imbalance_soc_pct: u8,
    pub imbalance_action: BatteryAction,
}

impl PolicyParams {
    pub fn from_config(c: &BatteryConfig) -> Self {
        Self {
            cells_in_series: c.cells_in_series.max(1),
            discharged_cell_v: c.discharged_cell_v as f32,
            cell_hysteresis_v: c.cell_hysteresis_v as f32,
            discharged_soc_pct: c.discharged_soc_pct,
            soc_hysteresis_pct: c.soc_hysteresis_pct,
            discharged_flags: c.discharged_flag_bits(),
            hold_ns: c.discharged_hold_ms.saturating_mul(MS),
            lost_after_ns: c.lost_after_ms.saturating_mul(MS),
            rules: [
                (c.warn_discharged, BatteryAction::Warn),
                (c.return_discharged, BatteryAction::Return),
                (c.land_discharged, BatteryAction::Land),
            ],
            lost_action: c.lost_action,
            imbalance_soc_pct: c.imbalance_soc_pct,
            imbalance_action: c.imbalance_action,
        }
    }
}

/// Where a reading came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    DroneCan,
    Mavlink,
}

impl Source {
    fn name(self) -> &'static str {
        match self {
            Source::DroneCan => "dronecan",
            Source::Mavlink => "mavlink",
        }
    }
}

/// One battery report. NaN where the source does not know.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub voltage_v: f32,
    pub current_a: f32,
    pub temperature_c: f32,
    pub state_of_charge_pct: Option<u8>,
    /// BatteryInfo status flags (0 from MAVLink).
    pub status_flags: u16,
}

/// What the policy is fed.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A BatteryInfo from a power board.
    Board { node_id: u8, reading: Reading },
    /// A BATTERY_STATUS from the autopilot.
    Autopilot { battery_id: u8, reading: Reading },
    /// A board's NodeStatus.
    Status { node_id: u8, status: NodeStatus },
    /// What became of a command the policy asked for; `result` as the vehicle link names it.
    CommandDone {
        action: BatteryAction,
        accepted: bool,
        result: String,
    },
    /// Time passes: lost modules, retries.
    Tick,
}

/// What the policy wants done.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Output {
    /// Module states to publish.
    pub modules: Vec<BatteryModule>,
    /// Safety events to publish and log.
    pub events: Vec<SafetyEvent>,
    /// Commands for the vehicle: `Return` or `Land`.
    pub commands: Vec<BatteryAction>,
}

#[derive(Debug, Clone)]
struct Module {
    motor: u32,
    belt: u32,
    node_id: u8,
    mavlink_id: Option<u8>,
    reading: Option<Reading>,
    source: Option<Source>,
    last_board_ns: Option<MonoNs>,
    last_seen_ns: Option<MonoNs>,
    health: Option<Health>,
    first_soc: Option<u8>,
    /// Since when a voltage or charge threshold has been crossed, while not yet discharged.
    low_since: Option<MonoNs>,
    discharged: bool,
    discharged_reason: Option<String>,
    lost: bool,
    lost_reported: bool,
}

impl Module {
    fn used_pct(&self) -> Option<f32> {
        let now = self.reading.and_then(|r| r.state_of_charge_pct)?;
        Some(f32::from(self.first_soc?) - f32::from(now))
    }
}

/// Counters of what the policy could not place.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PolicyStats {
    /// Reports from node ids (or battery ids) no module has.
    pub unknown: u64,
    /// Autopilot readings set aside because the board is being heard.
    pub fallback_unused: u64,
}

/// The policy.
#[derive(Debug)]
pub struct Policy {
    p: PolicyParams,
    modules: Vec<Module>,
    by_node: HashMap<u8, usize>,
    by_mavlink: HashMap<u8, usize>,
    /// Index of the other module on each module's belt.
    pair: Vec<Option<usize>>,
    rule_fired: [bool; 3],
    imbalance_fired: Vec<bool>,
    /// The strongest command sent so far.
    commanded: BatteryAction,
    land_retries_left: u32,
    land_retry_at: Option<MonoNs>,
    gave_up: bool,
    stats: PolicyStats,
}

/// A module as the config describes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModuleSpec {
    pub node_id: u8,
    pub motor: u32,
    pub belt: u32,
    pub mavlink_battery_id: Option<u8>,
}

impl Policy {
    pub fn new(p: PolicyParams, specs: &[ModuleSpec]) -> Self {
        let modules: Vec<Module> = specs
            .iter()
            .map(|s| Module {
                motor: s.motor,
                belt: s.belt,
                node_id: s.node_id,
                mavlink_id: s.mavlink_battery_id,
                reading: None,
                source: None,
                last_board_ns: None,
                last_seen_ns: None,
                health: None,
                first_soc: None,
                low_since: None,
                discharged: false,
                discharged_reason: None,
                lost: false,
                lost_reported: false,
            })
            .collect();
        let by_node = modules
            .iter()
            .enumerate()
            .map(|(i, m)| (m.node_id, i))
            .collect();
        let by_mavlink = modules
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.mavlink_id.map(|id| (id, i)))
            .collect();
        let pair = (0..modules.len())
            .map(|i| {
                let belt = modules.get(i).map(|m| m.belt);
                (0..modules.len()).find(|&j| j != i && modules.get(j).map(|m| m.belt) == belt)
            })
            .collect();
        let n = modules.len();
        Self {
            p,
            modules,
            by_node,
            by_mavlink,
            pair,
            rule_fired: [false; 3],
            imbalance_fired: vec![false; n],
            commanded: BatteryAction::None,
            land_retries_left: LAND_RETRIES,
            land_retry_at: None,
            gave_up: false,
            stats: PolicyStats::default(),
        }
    }

    /// The policy for a `[battery]` section.
    pub fn from_config(c: &BatteryConfig) -> Self {
        let specs: Vec<ModuleSpec> = c
            .module
            .iter()
            .map(|m| ModuleSpec {
                node_id: m.node_id,
                motor: m.motor,
                belt: m.belt,
                mavlink_battery_id: m.mavlink_battery_id,
            })
            .collect();
        Self::new(PolicyParams::from_config(c), &specs)
    }

    pub fn stats(&self) -> PolicyStats {
        self.stats
    }

    /// The strongest command sent so far.
    pub fn commanded(&self) -> BatteryAction {
        self.commanded
    }

    /// Every module's state, in config order.
    pub fn modules(&self) -> Vec<BatteryModule> {
        self.modules.iter().map(|m| self.snapshot(m)).collect()
    }

    pub fn discharged_count(&self) -> u32 {
        self.modules.iter().filter(|m| m.discharged).count() as u32
    }

    pub fn lost_count(&self) -> u32 {
        self.modules.iter().filter(|m| m.lost).count() as u32
    }

    /// Feeds one input at `now`.
    pub fn step(&mut self, input: Input, now: MonoNs) -> Output {
        let mut out = Output::default();
        match input {
            Input::Board { node_id, reading } => {
                let Some(&i) = self.by_node.get(&node_id) else {
                    self.stats.unknown += 1;
                    return out;
                };
                self.apply(i, reading, Source::DroneCan, now, &mut out);
            }
            Input::Autopilot {
                battery_id,
                reading,
            } => {
                let Some(&i) = self.by_mavlink.get(&battery_id) else {
                    self.stats.unknown += 1;
                    return out;
                };
                let board_fresh = self
                    .modules
                    .get(i)
                    .and_then(|m| m.last_board_ns)
                    .is_some_and(|t| now.saturating_sub(t) <= self.p.lost_after_ns);
                if board_fresh {
                    self.stats.fallback_unused += 1;
                    return out;
                }
                self.apply(i, reading, Source::Mavlink, now, &mut out);
            }
            Input::Status { node_id, status } => {
                let Some(&i) = self.by_node.get(&node_id) else {
                    self.stats.unknown += 1;
                    return out;
                };
                if let Some(m) = self.modules.get_mut(i) {
                    m.health = Some(status.health);
                }
                if status.mode == Mode::Offline {
                    self.mark_lost(i, "its NodeStatus says offline", &mut out);
                }
            }
            Input::CommandDone {
                action,
                accepted,
                result,
            } => self.command_done(action, accepted, &result, now, &mut out),
            Input::Tick => {
                for i in 0..self.modules.len() {
                    let silent_ms = self.modules.get(i).and_then(|m| {
                        let last = m.last_seen_ns?;
                        let idle = now.saturating_sub(last);
                        (!m.lost && idle > self.p.lost_after_ns).then_some(idle / MS)
                    });
                    if let Some(ms) = silent_ms {
                        self.mark_lost(i, &format!("no report for {ms} ms"), &mut out);
                    }
                }
                if let Some(at) = self.land_retry_at
                    && now >= at
                {
                    self.land_retry_at = None;
                    out.commands.push(BatteryAction::Land);
                }
            }
        }
        out
    }

    fn apply(&mut self, i: usize, r: Reading, source: Source, now: MonoNs, out: &mut Output) {
        let p = &self.p;
        let Some(m) = self.modules.get_mut(i) else {
            return;
        };
        m.reading = Some(r);
        m.source = Some(source);
        m.last_seen_ns = Some(now);
        if source == Source::DroneCan {
            m.last_board_ns = Some(now);
        }
        if m.first_soc.is_none() {
            m.first_soc = r.state_of_charge_pct;
        }
        // A module that reports again is no longer lost (its lost event stays latched).
        let was = (m.discharged, m.lost);
        m.lost = false;

        let cell_v = r.voltage_v / p.cells_in_series as f32;
        let soc_on = p.discharged_soc_pct > 0;
        let flags = r.status_flags & p.discharged_flags;
        if flags != 0 {
            if !m.discharged {
                m.discharged = true;
                m.discharged_reason = Some(format!("status flags {}", flag_names(flags)));
            }
            m.low_since = None;
        } else if m.discharged {
            // Back only with a margin on every criterion that has a value.
            let v_ok = !cell_v.is_finite() || cell_v >= p.discharged_cell_v + p.cell_hysteresis_v;
            let soc_ok = !soc_on
                || r.state_of_charge_pct.is_none_or(|s| {
                    u32::from(s) > u32::from(p.discharged_soc_pct) + u32::from(p.soc_hysteresis_pct)
                });
            if v_ok && soc_ok {
                m.discharged = false;
                m.discharged_reason = None;
            }
        } else {
            let low_v = cell_v.is_finite() && cell_v < p.discharged_cell_v;
            let low_soc = soc_on
                && r.state_of_charge_pct
                    .is_some_and(|s| s <= p.discharged_soc_pct);
            if low_v || low_soc {
                let since = *m.low_since.get_or_insert(now);
                if now.saturating_sub(since) >= p.hold_ns {
                    m.discharged = true;
                    let held = now.saturating_sub(since) / MS;
                    m.discharged_reason = Some(if low_v {
                        format!(
                            "cell {cell_v:.3} V < {:.3} V for {held} ms",
                            p.discharged_cell_v
                        )
                    } else {
                        format!(
                            "charge {} % <= {} % for {held} ms",
                            r.state_of_charge_pct.unwrap_or(0),
                            p.discharged_soc_pct
                        )
                    });
                    m.low_since = None;
                }
            } else {
                m.low_since = None;
            }
        }
        let changed = was != (m.discharged, m.lost);
        out.modules.push(self.snapshot_at(i));
        if changed {
            self.check_rules(now, out);
        }
        self.check_imbalance(i, out);
    }

    fn mark_lost(&mut self, i: usize, why: &str, out: &mut Output) {
        let Some(m) = self.modules.get_mut(i) else {
            return;
        };
        if m.lost {
            return;
        }
        m.lost = true;
        let first = !m.lost_reported;
        m.lost_reported = true;
        let (motor, node) = (m.motor, m.node_id);
        out.modules.push(self.snapshot_at(i));
        if first {
            let action = self.p.lost_action;
            let message = format!("module of motor {motor} (node {node}) lost: {why}");
            let modules = vec![self.snapshot_at(i)];
            self.event("lost", action, message, modules, out);
        }
    }

    fn check_rules(&mut self, _now: MonoNs, out: &mut Output) {
        let count = self.discharged_count();
        let mut strongest: Option<(u32, BatteryAction)> = None;
        for (k, &(at, action)) in self.p.rules.iter().enumerate() {
            let Some(fired) = self.rule_fired.get_mut(k) else {
                continue;
            };
            if at == 0 || *fired || count < at {
                continue;
            }
            *fired = true;
            if strongest.is_none_or(|(_, a)| action > a) {
                strongest = Some((at, action));
            }
        }
        let Some((at, action)) = strongest else {
            return;
        };
        let discharged: Vec<BatteryModule> = self
            .modules
            .iter()
            .filter(|m| m.discharged)
            .map(|m| self.snapshot(m))
            .collect();
        let motors: Vec<String> = discharged.iter().map(|m| m.motor.to_string()).collect();
        let message = format!(
            "{count} of {} modules discharged (motors {}); {at} or more asks to {}",
            self.modules.len(),
            motors.join(", "),
            action.name()
        );
        self.event("discharged", action, message, discharged, out);
    }

    fn check_imbalance(&mut self, i: usize, out: &mut Output) {
        let Some(Some(j)) = self.pair.get(i).copied() else {
            return;
        };
        let (Some(a), Some(b)) = (self.modules.get(i), self.modules.get(j)) else {
            return;
        };
        let (Some(ua), Some(ub)) = (a.used_pct(), b.used_pct()) else {
            return;
        };
        let (fast, slow, diff) = if ua >= ub {
            (i, j, ua - ub)
        } else {
            (j, i, ub - ua)
        };
        if diff < f32::from(self.p.imbalance_soc_pct) {
            return;
        }
        // Latched per belt: the lower index of the pair holds the flag.
        let key = i.min(j);
        match self.imbalance_fired.get_mut(key) {
            Some(fired) if !*fired => *fired = true,
            _ => return,
        }
        let (Some(f), Some(s)) = (self.modules.get(fast), self.modules.get(slow)) else {
            return;
        };
        let message = format!(
            "belt {}: motor {} used {:.0} points of charge more than motor {} ({:.0} vs {:.0}); \
             a failing motor or propeller?",
            f.belt,
            f.motor,
            diff,
            s.motor,
            f.used_pct().unwrap_or(0.0),
            s.used_pct().unwrap_or(0.0)
        );
        let modules = vec![self.snapshot(f), self.snapshot(s)];
        let action = self.p.imbalance_action;
        self.event("imbalance", action, message, modules, out);
    }

    fn command_done(
        &mut self,
        action: BatteryAction,
        accepted: bool,
        result: &str,
        now: MonoNs,
        out: &mut Output,
    ) {
        if accepted {
            if action == BatteryAction::Land {
                self.land_retry_at = None;
            }
            return;
        }
        match action {
            // Already landing: a late refusal of the return changes nothing.
            BatteryAction::Return if self.commanded == BatteryAction::Return => {
                let message = format!(
                    "the vehicle did not take return to launch ({result}); landing instead"
                );
                self.event(
                    "command_failed",
                    BatteryAction::Land,
                    message,
                    Vec::new(),
                    out,
                );
            }
            BatteryAction::Land if !self.gave_up => {
                if self.land_retries_left == 0 {
                    self.gave_up = true;
                    let message = format!(
                        "the vehicle did not take land ({result}) after {LAND_RETRIES} \
                         re-sends; the operator must act"
                    );
                    self.event(
                        "command_failed",
                        BatteryAction::None,
                        message,
                        Vec::new(),
                        out,
                    );
                    return;
                }
                if self.land_retries_left == LAND_RETRIES {
                    let message = format!(
                        "the vehicle did not take land ({result}); re-sending up to \
                         {LAND_RETRIES} times, {} ms apart",
                        LAND_RETRY_INTERVAL_NS / MS
                    );
                    self.event(
                        "command_failed",
                        BatteryAction::None,
                        message,
                        Vec::new(),
                        out,
                    );
                }
                self.land_retries_left -= 1;
                self.land_retry_at = Some(now.saturating_add(LAND_RETRY_INTERVAL_NS));
            }
            _ => {}
        }
    }

    /// Publishes one cause and, when it asks for more than was sent, the command.
    fn event(
        &mut self,
        kind: &str,
        action: BatteryAction,
        message: String,
        modules: Vec<BatteryModule>,
        out: &mut Output,
    ) {
        let commanded = if action >= BatteryAction::Return && action > self.commanded {
            self.commanded = action;
            out.commands.push(action);
            Some(action.name().to_owned())
        } else {
            None
        };
        out.events.push(SafetyEvent {
            source: super::NAME.into(),
            kind: kind.into(),
            action: action.name().into(),
            commanded,
            message,
            discharged: self.discharged_count(),
            lost: self.lost_count(),
            modules_total: self.modules.len() as u32,
            modules,
        });
    }

    fn snapshot_at(&self, i: usize) -> BatteryModule {
        match self.modules.get(i) {
            Some(m) => self.snapshot(m),
            None => unreachable_module(),
        }
    }

    fn snapshot(&self, m: &Module) -> BatteryModule {
        let r = m.reading;
        let v = r.map_or(f32::NAN, |r| r.voltage_v);
        BatteryModule {
            motor: m.motor,
            belt: m.belt,
            node_id: m.node_id,
            source: m.source.map_or("none", Source::name).into(),
            voltage_v: v,
            cell_voltage_v: v / self.p.cells_in_series as f32,
            current_a: r.map_or(f32::NAN, |r| r.current_a),
            temperature_c: r.map_or(f32::NAN, |r| r.temperature_c),
            state_of_charge_pct: r.and_then(|r| r.state_of_charge_pct),
            used_pct: m.used_pct(),
            status_flags: r.map_or(0, |r| r.status_flags),
            health: m.health.map(|h| health_name(h).into()),
            discharged: m.discharged,
            discharged_reason: m.discharged_reason.clone(),
            lost: m.lost,
            last_seen_ns: m.last_seen_ns,
        }
    }
}

/// A placeholder for an index that is always in range (every caller took it from the table);
/// kept total instead of indexing, so the policy has no panicking path.
fn unreachable_module() -> BatteryModule {
    BatteryModule {
        motor: 0,
        belt: 0,
        node_id: 0,
        source: "none".into(),
        voltage_v: f32::NAN,
        cell_voltage_v: f32::NAN,
        current_a: f32::NAN,
        temperature_c: f32::NAN,
        state_of_charge_pct: None,
        used_pct: None,
        status_flags: 0,
        health: None,
        discharged: false,
        discharged_reason: None,
        lost: false,
        last_seen_ns: None,
    }
}

fn health_name(h: Health) -> &'static str {
    match h {
        Health::Ok => "ok",
        Health::Warning => "warning",
        Health::Error => "error",
        Health::Critical => "critical",
    }
}

/// `bad_battery|bms_error` for a set of flag bits.
pub fn flag_names(bits: u16) -> String {
    let names: Vec<&str> = parcelgcs_config::sections::battery::STATUS_FLAG_NAMES
        .iter()
        .filter(|(_, b)| bits & b != 0)
        .map(|(n, _)| *n)
        .collect();
    names.join("|")
}
