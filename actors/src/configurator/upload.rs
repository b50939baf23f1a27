//! The PARAM protocol's write side, sans-IO: a list of `(name, value)` in, PARAM_SET and
//! PARAM_REQUEST_READ messages out, the vehicle's PARAM_VALUE and STATUSTEXT back in, and a
//! report with one verdict per parameter at the end — never a silent success.
//!
//! Per parameter (MAVLink parameter protocol, "Write parameters"): send PARAM_SET; the vehicle
//! answers with PARAM_VALUE carrying the value it now holds. Then, unless
//! [`UploadSettings::read_back`] is off, ask for it again with PARAM_REQUEST_READ (by name) and
//! compare what comes back. Floats are compared with a relative tolerance, integers exactly;
//! INT32 values travel byte-wise in the float field, as PX4 does
//! (`MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`). Without an answer within `timeout_ns` the
//! last message is repeated, `retries` times; a PARAM_SET that was never echoed is still read
//! back before giving up, since the echo may be what got lost.
//!
//! Verdicts ([`ParamStatus`]):
//! - `Ok`: the vehicle holds the value we sent (echo and, with read-back, read-back agree).
//! - `Refused`: the vehicle holds another value or another type (PX4 ignores a PARAM_SET of the
//!   wrong type, and a newer PX4 echoes the old value for a value it does not allow), or a
//!   STATUSTEXT naming the parameter said no.
//! - `Unknown`: a STATUSTEXT said the name is unknown (older PX4: "[pm] unknown param: NAME"), or
//!   the vehicle never answered for this name while it answered for others during the same
//!   upload — PX4 ≥ 1.12 drops a PARAM_SET or PARAM_REQUEST_READ of an unknown name without a
//!   word (`PX4_ERR` on its own console only), so silence beside answers is its way of saying it.
//!   Also a name longer than MAVLink's 16 characters, which no vehicle can hold.
//! - `TimedOut`: nothing came back for this name and nothing for any other name either, so the
//!   link, not the name, is the likely cause.
//!
//! Known limits: parameters are matched by name (PARAM_VALUE's id), so two uploads of the same
//! name at once would confuse each other (the configurator runs one upload at a time); only the
//! INT32 and REAL32 types are sent (PX4 has no others), though PARAM_VALUE of the smaller
//! integer types is decoded byte-wise too; a STATUSTEXT is tied to a parameter only when it
//! names it as a whole word.

use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_protocols::mav::common::{
    MavMessage, MavParamType, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
};
use serde::{Deserialize, Serialize};

use crate::bus::{ParamValueEvent, StatusText};
use crate::clock::MonoNs;

/// 1 s per attempt: about 25 round trips of a 57600-baud telemetry radio carrying a 40-byte
/// PARAM_SET and its PARAM_VALUE, and far above the sub-millisecond loopback of SITL.
pub const DEFAULT_TIMEOUT_NS: u64 = 1_000_000_000;
/// 3 repeats of a message before the next step: a radio that loses one frame in ten loses four
/// in a row once in ten thousand parameters.
pub const DEFAULT_RETRIES: u32 = 3;
/// Parameters in flight at once: keeps a slow link busy without flooding PX4's receive queue
/// (QGroundControl writes one at a time; four still fit in one 57600-baud burst of 10 ms).
pub const DEFAULT_WINDOW: usize = 4;
/// Relative float tolerance: a few ULPs of an f32 (epsilon 1.19e-7), room for a vehicle that
/// stores through a double or prints and parses its values, nothing that changes a gain.
pub const DEFAULT_FLOAT_TOLERANCE: f32 = 1e-6;
/// MAVLink's `param_id` is 16 characters, without a terminator when all are used.
pub const MAX_NAME_LEN: usize = 16;

/// MAV_PARAM_TYPE numbers (MAVLink common.xml).
const TYPE_UINT8: u8 = 1;
const TYPE_INT8: u8 = 2;
const TYPE_UINT16: u8 = 3;
const TYPE_INT16: u8 = 4;
const TYPE_UINT32: u8 = 5;
const TYPE_INT32: u8 = 6;
const TYPE_REAL32: u8 = 9;

/// Who the parameters go to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Target {
    pub system: u8,
    pub component: u8,
}

impl Default for Target {
    /// PX4's autopilot: system 1, component 1 (`MAV_COMP_ID_AUTOPILOT1`).
    fn default() -> Self {
        Self {
            system: 1,
            component: 1,
        }
    }
}

/// How an upload is run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UploadSettings {
    /// Wait for an answer before repeating a message, ns.
    pub timeout_ns: u64,
    /// Repeats of a PARAM_SET (and then of a PARAM_REQUEST_READ) without an answer.
    pub retries: u32,
    /// Parameters in flight at once (at least 1).
    pub window: usize,
    /// Read every parameter back with PARAM_REQUEST_READ after its echo.
    pub read_back: bool,
    /// Relative tolerance of a float comparison (with the same value as absolute floor).
    pub float_tolerance: f32,
}

impl Default for UploadSettings {
    fn default() -> Self {
        Self {
            timeout_ns: DEFAULT_TIMEOUT_NS,
            retries: DEFAULT_RETRIES,
            window: DEFAULT_WINDOW,
            read_back: true,
            float_tolerance: DEFAULT_FLOAT_TOLERANCE,
        }
    }
}

/// The verdict on one parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamStatus {
    Ok,
    Refused,
    TimedOut,
    Unknown,
}

impl ParamStatus {
    pub fn name(self) -> &'static str {
        match self {
            ParamStatus::Ok => "ok",
            ParamStatus::Refused => "refused",
            ParamStatus::TimedOut => "timed_out",
            ParamStatus::Unknown => "unknown",
        }
    }
}

/// One parameter's line of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamReport {
    pub name: String,
    /// What we sent.
    pub requested: ParamValue,
    pub status: ParamStatus,
    /// What the vehicle said it holds, last heard (echo or read-back).
    pub vehicle_value: Option<ParamValue>,
    /// PARAM_SET messages sent.
    pub sets_sent: u32,
    /// PARAM_REQUEST_READ messages sent.
    pub reads_sent: u32,
    /// Why, in words: the STATUSTEXT, the differing value, what was not heard.
    pub detail: String,
}

/// The whole upload's report, in the order the parameters were given.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct UploadReport {
    pub params: Vec<ParamReport>,
}

impl UploadReport {
    /// Every parameter is on the vehicle as sent.
    pub fn all_ok(&self) -> bool {
        self.params.iter().all(|p| p.status == ParamStatus::Ok)
    }

    /// How many parameters got `status`.
    pub fn count(&self, status: ParamStatus) -> usize {
        self.params.iter().filter(|p| p.status == status).count()
    }

    /// The parameters that are not `Ok`.
    pub fn failures(&self) -> impl Iterator<Item = &ParamReport> {
        self.params.iter().filter(|p| p.status != ParamStatus::Ok)
    }
}

/// A value as PARAM_SET / PARAM_VALUE carry it: the float field and the MAV_PARAM_TYPE.
pub fn encode(value: &ParamValue) -> (f32, MavParamType) {
    match value {
        // Byte-wise: the int32's four bytes in the float's place (both little-endian on the
        // wire), which `from_bits` of the same bit pattern is.
        ParamValue::Int(i) => (
            f32::from_bits(u32::from_ne_bytes(i.to_ne_bytes())),
            MavParamType::MAV_PARAM_TYPE_INT32,
        ),
        ParamValue::Real(f) => (*f, MavParamType::MAV_PARAM_TYPE_REAL32),
    }
}

/// A PARAM_VALUE's float field read by its MAV_PARAM_TYPE number, byte-wise for the integer
/// types; `None` for the types PX4 never sends (64-bit, REAL64) and unknown numbers.
pub fn decode(raw: f32, param_type: u8) -> Option<ParamValue> {
    let b = raw.to_bits().to_le_bytes();
    let [b0, b1, _, _] = b;
    Some(match param_type {
        TYPE_REAL32 => ParamValue::Real(raw),
        // UINT32 above i32::MAX wraps; PX4 has no UINT32 parameters.
        TYPE_INT32 | TYPE_UINT32 => ParamValue::Int(i32::from_le_bytes(b)),
        TYPE_INT16 => ParamValue::Int(i32::from(i16::from_le_bytes([b0, b1]))),
        TYPE_UINT16 => ParamValue::Int(i32::from(u16::from_le_bytes([b0, b1]))),
        TYPE_INT8 => ParamValue::Int(i32::from(i8::from_le_bytes([b0]))),
        TYPE_UINT8 => ParamValue::Int(i32::from(b0)),
        _ => return None,
    })
}

fn type_name(v: &ParamValue) -> &'static str {
    match v {
        ParamValue::Int(_) => "INT32",
        ParamValue::Real(_) => "REAL32",
    }
}

fn show(v: &ParamValue) -> String {
    match v {
        ParamValue::Int(i) => format!("{i} (INT32)"),
        ParamValue::Real(f) => format!("{f} (REAL32)"),
    }
}

/// Whether the vehicle's value is the one we sent; `Err` says how it differs.
pub fn compare(sent: &ParamValue, got: &ParamValue, tolerance: f32) -> Result<(), String> {
    match (sent, got) {
        (ParamValue::Int(a), ParamValue::Int(b)) if a == b => Ok(()),
        (ParamValue::Real(a), ParamValue::Real(b)) => {
            let tol = tolerance.abs().max(tolerance.abs() * a.abs());
            if (a - b).abs() <= tol {
                Ok(())
            } else {
                Err(format!("vehicle holds {}, sent {}", show(got), show(sent)))
            }
        }
        (ParamValue::Int(_), ParamValue::Int(_)) => {
            Err(format!("vehicle holds {}, sent {}", show(got), show(sent)))
        }
        _ => Err(format!(
            "vehicle holds {} as {}, sent {} (a PARAM_SET of the wrong type is ignored)",
            show(got),
            type_name(got),
            type_name(sent)
        )),
    }
}

/// Whether `text` names `name` as a whole word (not as part of a longer name).
fn names(text: &str, name: &str) -> bool {
    let is_ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    let mut from = 0;
    while let Some(pos) = text.get(from..).and_then(|t| t.find(name)) {
        let start = from + pos;
        let end = start + name.len();
        let before = text.get(..start).and_then(|t| t.chars().next_back());
        let after = text.get(end..).and_then(|t| t.chars().next());
        if !before.is_some_and(is_ident) && !after.is_some_and(is_ident) {
            return true;
        }
        from = end;
    }
    false
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Not sent yet (waiting for room in the window).
    Pending,
    /// PARAM_SET sent, waiting for the echo.
    Setting {
        deadline: MonoNs,
    },
    /// PARAM_REQUEST_READ sent, waiting for the value.
    Reading {
        deadline: MonoNs,
    },
    Done,
}

#[derive(Debug, Clone)]
struct Item {
    report: ParamReport,
    phase: Phase,
    /// Repeats of the current phase's message so far.
    repeats: u32,
    /// Whether the echo of our PARAM_SET matched.
    echo_matched: bool,
    /// Whether anything at all came back for this name.
    heard: bool,
    /// Ran out of retries without a word for this name: unknown or timed out, decided in
    /// [`ParamUpload::report`] once the whole upload shows whether the vehicle answered at all.
    silent: bool,
}

/// One upload.
#[derive(Debug, Clone)]
pub struct ParamUpload {
    target: Target,
    settings: UploadSettings,
    items: Vec<Item>,
    /// Whether the vehicle answered for any name during this upload.
    vehicle_answered: bool,
}

impl ParamUpload {
    /// Starts an upload; returns it and the first messages to send.
    pub fn new(
        target: Target,
        params: &[(String, ParamValue)],
        settings: UploadSettings,
        now: MonoNs,
    ) -> (Self, Vec<MavMessage>) {
        let items = params
            .iter()
            .map(|(name, value)| {
                let report = ParamReport {
                    name: name.clone(),
                    requested: value.clone(),
                    status: ParamStatus::TimedOut,
                    vehicle_value: None,
                    sets_sent: 0,
                    reads_sent: 0,
                    detail: String::new(),
                };
                let mut item = Item {
                    report,
                    phase: Phase::Pending,
                    repeats: 0,
                    echo_matched: false,
                    heard: false,
                    silent: false,
                };
                if name.is_empty() || name.len() > MAX_NAME_LEN || !name.is_ascii() {
                    item.report.status = ParamStatus::Unknown;
                    item.report.detail = format!(
                        "not a parameter name: MAVLink names are 1 to {MAX_NAME_LEN} ASCII characters"
                    );
                    item.phase = Phase::Done;
                }
                item
            })
            .collect();
        let mut up = Self {
            target,
            settings: UploadSettings {
                window: settings.window.max(1),
                ..settings
            },
            items,
            vehicle_answered: false,
        };
        let out = up.fill(now);
        (up, out)
    }

    fn set_msg(&self, item: &Item) -> MavMessage {
        let (param_value, param_type) = encode(&item.report.requested);
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value,
            target_system: self.target.system,
            target_component: self.target.component,
            param_id: item.report.name.as_str().into(),
            param_type,
        })
    }

    fn read_msg(&self, item: &Item) -> MavMessage {
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: self.target.system,
            target_component: self.target.component,
            param_id: item.report.name.as_str().into(),
        })
    }

    fn in_flight(&self) -> usize {
        self.items
            .iter()
            .filter(|i| matches!(i.phase, Phase::Setting { .. } | Phase::Reading { .. }))
            .count()
    }

    /// Sends PARAM_SETs until the window is full.
    fn fill(&mut self, now: MonoNs) -> Vec<MavMessage> {
        let mut out = Vec::new();
        let mut room = self.settings.window.saturating_sub(self.in_flight());
        for k in 0..self.items.len() {
            if room == 0 {
                break;
            }
            if self.items.get(k).is_some_and(|i| i.phase == Phase::Pending) {
                let msg = self.items.get(k).map(|i| self.set_msg(i));
                if let (Some(item), Some(msg)) = (self.items.get_mut(k), msg) {
                    item.phase = Phase::Setting {
                        deadline: now.saturating_add(self.settings.timeout_ns),
                    };
                    item.repeats = 0;
                    item.report.sets_sent += 1;
                    out.push(msg);
                    room -= 1;
                }
            }
        }
        out
    }

    fn finish(item: &mut Item, status: ParamStatus, detail: String) {
        item.report.status = status;
        item.report.detail = detail;
        item.phase = Phase::Done;
    }

    /// A PARAM_VALUE from the vehicle.
    pub fn on_param_value(&mut self, p: &ParamValueEvent, now: MonoNs) -> Vec<MavMessage> {
        let tolerance = self.settings.float_tolerance;
        let read_back = self.settings.read_back;
        let timeout = self.settings.timeout_ns;
        let mut out = Vec::new();
        let mut answered = false;
        let mut read_request = None;
        for (k, item) in self.items.iter_mut().enumerate() {
            if item.report.name != p.name {
                continue;
            }
            answered = true;
            if !matches!(item.phase, Phase::Setting { .. } | Phase::Reading { .. }) {
                continue;
            }
            item.heard = true;
            let got = decode(p.value, p.param_type);
            if let Some(v) = &got {
                item.report.vehicle_value = Some(v.clone());
            }
            let phase = item.phase.clone();
            let verdict = match &got {
                Some(v) => compare(&item.report.requested, v, tolerance),
                None => Err(format!(
                    "vehicle sent MAV_PARAM_TYPE {} which is neither INT32 nor REAL32",
                    p.param_type
                )),
            };
            match (phase, verdict) {
                (Phase::Setting { .. }, Ok(())) => {
                    item.echo_matched = true;
                    if read_back {
                        item.phase = Phase::Reading {
                            deadline: now.saturating_add(timeout),
                        };
                        item.repeats = 0;
                        item.report.reads_sent += 1;
                        read_request = Some(k);
                    } else {
                        Self::finish(item, ParamStatus::Ok, "echo matched".into());
                    }
                }
                // A differing echo may be a stale PARAM_VALUE (a list download by another
                // ground station racing ours): confirm with a read, which the vehicle handles
                // after our PARAM_SET.
                (Phase::Setting { .. }, Err(why)) => {
                    item.report.detail = why;
                    item.phase = Phase::Reading {
                        deadline: now.saturating_add(timeout),
                    };
                    item.repeats = 0;
                    item.report.reads_sent += 1;
                    read_request = Some(k);
                }
                (Phase::Reading { .. }, Ok(())) => {
                    let detail = if item.echo_matched {
                        "echo and read-back matched"
                    } else if item.report.detail.is_empty() {
                        "no echo, read-back matched"
                    } else {
                        "echo differed, read-back matched"
                    };
                    Self::finish(item, ParamStatus::Ok, detail.into());
                }
                (Phase::Reading { .. }, Err(why)) => {
                    Self::finish(item, ParamStatus::Refused, why);
                }
                (Phase::Pending | Phase::Done, _) => {}
            }
        }
        if answered {
            self.vehicle_answered = true;
        }
        if let Some(k) = read_request
            && let Some(msg) = self.items.get(k).map(|i| self.read_msg(i))
        {
            out.push(msg);
        }
        out.extend(self.fill(now));
        out
    }

    /// A STATUSTEXT from the vehicle: a refusal when it names a parameter in flight.
    pub fn on_status_text(&mut self, s: &StatusText, now: MonoNs) -> Vec<MavMessage> {
        for item in &mut self.items {
            if !matches!(item.phase, Phase::Setting { .. } | Phase::Reading { .. })
                || !names(&s.text, &item.report.name)
            {
                continue;
            }
            item.heard = true;
            let status = if s.text.to_ascii_lowercase().contains("unknown") {
                ParamStatus::Unknown
            } else {
                ParamStatus::Refused
            };
            Self::finish(item, status, format!("vehicle said: {}", s.text));
        }
        self.fill(now)
    }

    /// The time passed `now`: repeats what went unanswered, gives up what ran out of retries.
    pub fn tick(&mut self, now: MonoNs) -> Vec<MavMessage> {
        let retries = self.settings.retries;
        let timeout = self.settings.timeout_ns;
        let mut resend_set = Vec::new();
        let mut resend_read = Vec::new();
        for (k, item) in self.items.iter_mut().enumerate() {
            match item.phase {
                Phase::Setting { deadline } if now >= deadline => {
                    item.phase = Phase::Setting {
                        deadline: now.saturating_add(timeout),
                    };
                    if item.repeats < retries {
                        item.repeats += 1;
                        item.report.sets_sent += 1;
                        resend_set.push(k);
                    } else {
                        // The echo may be what got lost: read the value before giving up.
                        item.phase = Phase::Reading {
                            deadline: now.saturating_add(timeout),
                        };
                        item.repeats = 0;
                        item.report.reads_sent += 1;
                        resend_read.push(k);
                    }
                }
                Phase::Reading { deadline } if now >= deadline => {
                    if item.repeats < retries {
                        item.repeats += 1;
                        item.report.reads_sent += 1;
                        item.phase = Phase::Reading {
                            deadline: now.saturating_add(timeout),
                        };
                        resend_read.push(k);
                    } else if item.heard {
                        // The echo differed and the read-back never came.
                        let detail = format!("{}; no read-back answer", item.report.detail);
                        Self::finish(item, ParamStatus::Refused, detail);
                    } else {
                        item.silent = true;
                        item.phase = Phase::Done;
                    }
                }
                _ => {}
            }
        }
        // A full window of parameters went unanswered and the vehicle has answered nothing at
        // all: the link is gone, so the rest are not sent into the void one window at a time.
        let silent = self.items.iter().filter(|i| i.silent).count();
        if !self.vehicle_answered && silent >= self.settings.window {
            for item in &mut self.items {
                if item.phase == Phase::Pending {
                    Self::finish(
                        item,
                        ParamStatus::TimedOut,
                        format!(
                            "not sent: the vehicle answered none of the first {silent} parameters"
                        ),
                    );
                }
            }
        }
        let mut out: Vec<MavMessage> = resend_set
            .iter()
            .filter_map(|&k| self.items.get(k).map(|i| self.set_msg(i)))
            .chain(
                resend_read
                    .iter()
                    .filter_map(|&k| self.items.get(k).map(|i| self.read_msg(i))),
            )
            .collect();
        out.extend(self.fill(now));
        out
    }

    /// When [`tick`](Self::tick) must be called next; `None` once done.
    pub fn deadline(&self) -> Option<MonoNs> {
        self.items
            .iter()
            .filter_map(|i| match i.phase {
                Phase::Setting { deadline } | Phase::Reading { deadline } => Some(deadline),
                _ => None,
            })
            .min()
    }

    /// Every parameter has its verdict.
    pub fn is_done(&self) -> bool {
        self.items.iter().all(|i| i.phase == Phase::Done)
    }

    /// The report so far (final once [`is_done`](Self::is_done)). A parameter the vehicle
    /// never answered for is `Unknown` when it answered for others in this upload (PX4 ignores
    /// unknown names silently) and `TimedOut` when it answered nothing at all.
    pub fn report(&self) -> UploadReport {
        let total = self.settings.retries + 1;
        UploadReport {
            params: self
                .items
                .iter()
                .map(|i| {
                    let mut r = i.report.clone();
                    if i.silent {
                        if self.vehicle_answered {
                            r.status = ParamStatus::Unknown;
                            r.detail = format!(
                                "no answer to {total} PARAM_SET and {total} PARAM_REQUEST_READ \
                                 while the vehicle answered for other parameters (PX4 ignores \
                                 unknown names silently)"
                            );
                        } else {
                            r.status = ParamStatus::TimedOut;
                            r.detail = format!(
                                "no answer to {total} PARAM_SET and {total} PARAM_REQUEST_READ, \
                                 nor to any other parameter of this upload"
                            );
                        }
                    }
                    r
                })
                .collect(),
        }
    }
}

/// QGroundControl's parameter file (`.params`): a commented header, then per line vehicle id,
/// component id, name, value and MAV_PARAM_TYPE, tab-separated (QGC's
/// `ParameterManager::writeParametersToStream`). Floats are written in the shortest form that
/// reads back to the same f32.
pub fn qgc_params_file(target: Target, params: &[(String, ParamValue)], title: &str) -> String {
    let mut out = format!(
        "# Onboard parameters for Vehicle {}\n#\n# {title}\n#\n\
         # Vehicle-Id\tComponent-Id\tName\tValue\tType\n",
        target.system
    );
    for (name, value) in params {
        let (text, kind) = match value {
            ParamValue::Int(i) => (i.to_string(), TYPE_INT32),
            ParamValue::Real(f) => (f.to_string(), TYPE_REAL32),
        };
        out.push_str(&format!(
            "{}\t{}\t{name}\t{text}\t{kind}\n",
            target.system, target.component
        ));
    }
    out
}
