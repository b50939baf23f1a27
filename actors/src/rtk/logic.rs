//! The relay's decisions, sans-IO: bytes from the source in, GPS_RTCM_DATA messages and events
//! out, time as a parameter.
//!
//! Each source byte goes through the RTCM3 [`Framer`] (CRC-24Q checked, garbage skipped and
//! counted); each good frame whose number passes the allow list is cut into GPS_RTCM_DATA by the
//! [`Fragmenter`] (PX4's reassembly rules, see `protocols::rtcm::gps_rtcm`). The logic counts bytes
//! and messages per type, remembers when the last frame went out, and turns silence longer than
//! the configured limit into one "corrections stopped" event (and one "resumed" when they come
//! back). It also follows the vehicle's GPS fix type from GPS_RAW_INT.
//!
//! Known limits: a frame is relayed whole or not at all; the allow list sees message numbers
//! only (a zero-length keep-alive frame has none and is always dropped by a non-empty list).

use std::collections::BTreeMap;

use parcelgcs_protocols::mav::common::GPS_RTCM_DATA_DATA;
use parcelgcs_protocols::rtcm::gps_rtcm::Fragmenter;
use parcelgcs_protocols::rtcm::{Framer, MessageType};

use crate::bus::{RtkEvent, RtkStatus, RtkTypeCount};

/// The settings the logic needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RelayParams {
    /// Message numbers relayed; empty relays all.
    pub allow: Vec<u16>,
    /// Silence after which corrections count as stopped, ns.
    pub stale_after_ns: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct TypeCounters {
    messages: u64,
    bytes: u64,
    filtered: u64,
}

/// The relay's state.
#[derive(Debug)]
pub struct RelayLogic {
    params: RelayParams,
    framer: Framer,
    fragmenter: Fragmenter,
    per_type: BTreeMap<u16, TypeCounters>,
    relayed_frames: u64,
    mavlink_messages: u64,
    send_failures: u64,
    last_relayed_ns: Option<u64>,
    stopped: bool,
    fix_type: Option<u8>,
}

/// A human name for a message number: "1005", "GPS MSM7", ...
pub fn type_name(number: u16) -> String {
    match MessageType::from_number(number) {
        MessageType::Msm {
            constellation,
            level,
        } => format!("{} MSM{level}", constellation.name()),
        _ => number.to_string(),
    }
}

/// GPS_FIX_TYPE as a word.
pub fn fix_name(fix_type: Option<u8>) -> &'static str {
    match fix_type {
        None => "unknown",
        Some(0 | 1) => "no_fix",
        Some(2) => "2d",
        Some(3) => "3d",
        Some(4) => "dgps",
        Some(5) => "rtk_float",
        Some(6) => "rtk_fixed",
        Some(7) => "static",
        Some(8) => "ppp",
        Some(_) => "unknown",
    }
}

impl RelayLogic {
    pub fn new(params: RelayParams) -> Self {
        Self {
            params,
            framer: Framer::new(),
            fragmenter: Fragmenter::new(),
            per_type: BTreeMap::new(),
            relayed_frames: 0,
            mavlink_messages: 0,
            send_failures: 0,
            last_relayed_ns: None,
            stopped: false,
            fix_type: None,
        }
    }

    /// Takes source bytes; appends the messages for the vehicle to `out` and returns an event
    /// when corrections resume after a stop.
    pub fn on_bytes(
        &mut self,
        bytes: &[u8],
        now: u64,
        out: &mut Vec<GPS_RTCM_DATA_DATA>,
    ) -> Option<RtkEvent> {
        self.framer.push(bytes);
        let mut relayed = false;
        while let Some(frame) = self.framer.next_frame() {
            let number = frame.message_number().unwrap_or(0);
            let counters = self.per_type.entry(number).or_default();
            if !self.params.allow.is_empty() && !self.params.allow.contains(&number) {
                counters.filtered += 1;
                continue;
            }
            counters.messages += 1;
            counters.bytes += frame.len() as u64;
            let before = out.len();
            out.extend(self.fragmenter.fragment(frame.as_bytes()));
            self.mavlink_messages += (out.len() - before) as u64;
            self.relayed_frames += 1;
            relayed = true;
        }
        if !relayed {
            return None;
        }
        let age = self
            .last_relayed_ns
            .map(|t| now.saturating_sub(t) / 1_000_000);
        self.last_relayed_ns = Some(now);
        if self.stopped {
            self.stopped = false;
            return Some(RtkEvent {
                kind: "corrections_resumed".into(),
                detail: format!("corrections resumed after {} ms", age.unwrap_or(0)),
                last_correction_age_ms: age,
                vehicle_fix_type: self.fix_type,
            });
        }
        None
    }

    /// The vehicle link refused `n` messages (mailbox full).
    pub fn on_send_failures(&mut self, n: u64) {
        self.send_failures += n;
    }

    /// The source closed or reconnected: a partial frame can never complete.
    pub fn on_source_reset(&mut self) {
        self.framer.reset();
    }

    /// A GPS_RAW_INT came; returns an event when the fix type changed.
    pub fn on_fix_type(&mut self, fix_type: u8) -> Option<RtkEvent> {
        let previous = self.fix_type.replace(fix_type);
        if previous == Some(fix_type) {
            return None;
        }
        Some(RtkEvent {
            kind: "fix_changed".into(),
            detail: format!(
                "vehicle fix {} -> {}",
                fix_name(previous),
                fix_name(Some(fix_type))
            ),
            last_correction_age_ms: None,
            vehicle_fix_type: Some(fix_type),
        })
    }

    /// When the staleness check next needs to run, ns (None: nothing to watch).
    pub fn next_deadline(&self) -> Option<u64> {
        match (self.stopped, self.last_relayed_ns) {
            (false, Some(t)) => Some(t + self.params.stale_after_ns),
            _ => None,
        }
    }

    /// Checks for silence; returns the "corrections stopped" event once per stop.
    pub fn tick(&mut self, now: u64) -> Option<RtkEvent> {
        let deadline = self.next_deadline()?;
        if now < deadline {
            return None;
        }
        self.stopped = true;
        let age = self.age_ms(now);
        Some(RtkEvent {
            kind: "corrections_stopped".into(),
            detail: format!(
                "no correction relayed for {} ms (limit {} ms)",
                age.unwrap_or(0),
                self.params.stale_after_ns / 1_000_000
            ),
            last_correction_age_ms: age,
            vehicle_fix_type: self.fix_type,
        })
    }

    fn age_ms(&self, now: u64) -> Option<u64> {
        self.last_relayed_ns
            .map(|t| now.saturating_sub(t) / 1_000_000)
    }

    /// Whether corrections are currently stopped.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// The telemetry snapshot (the caller fills in source, connection and reconnect fields).
    pub fn status(&self, now: u64) -> RtkStatus {
        let s = self.framer.stats();
        RtkStatus {
            source: String::new(),
            connected: false,
            bytes_in: s.bytes_in,
            frames: s.frames,
            crc_failures: s.crc_failures,
            discarded_bytes: s.discarded_bytes,
            relayed_frames: self.relayed_frames,
            mavlink_messages: self.mavlink_messages,
            send_failures: self.send_failures,
            per_type: self
                .per_type
                .iter()
                .map(|(&number, c)| RtkTypeCount {
                    number,
                    name: type_name(number),
                    messages: c.messages,
                    bytes: c.bytes,
                    filtered: c.filtered,
                })
                .collect(),
            last_correction_age_ms: self.age_ms(now),
            vehicle_fix_type: self.fix_type,
            vehicle_fix: fix_name(self.fix_type).into(),
            reconnects: 0,
            gga_sent: 0,
        }
    }
}

/// Reconnect waits: `initial`, doubling up to `max`; reset after a successful connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReconnectBackoff {
    initial_ms: u64,
    max_ms: u64,
    next_ms: u64,
}

impl ReconnectBackoff {
    pub fn new(initial_ms: u64, max_ms: u64) -> Self {
        let initial_ms = initial_ms.max(1);
        Self {
            initial_ms,
            max_ms: max_ms.max(initial_ms),
            next_ms: initial_ms,
        }
    }

    /// The wait before the next attempt; doubles the one after.
    pub fn next_wait_ms(&mut self) -> u64 {
        let wait = self.next_ms;
        self.next_ms = self.next_ms.saturating_mul(2).min(self.max_ms);
        wait
    }

    /// The longest wait, for refusals that retrying soon cannot fix (bad credentials).
    pub fn max_wait_ms(&self) -> u64 {
        self.max_ms
    }

    /// A connection worked: start again from the first wait.
    pub fn reset(&mut self) {
        self.next_ms = self.initial_ms;
    }
}
