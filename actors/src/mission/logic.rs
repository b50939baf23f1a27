//! The MISSION protocol, client side, sans-IO: upload and clear as state machines with timeouts
//! and retries, and the follower that turns MISSION_CURRENT / MISSION_ITEM_REACHED into events.
//!
//! Upload (MAVLink mission protocol): we send MISSION_COUNT; the vehicle asks for each item with
//! MISSION_REQUEST_INT (or the older MISSION_REQUEST, answered the same way); we answer with
//! MISSION_ITEM_INT; the vehicle ends with MISSION_ACK. When the vehicle says nothing for
//! `timeout`, we repeat our last message (COUNT, or the item last asked for), `retries` times,
//! then give up. A request for an item out of range, or an ACK other than ACCEPTED, ends the
//! upload with the vehicle's reason. Clear: MISSION_CLEAR_ALL until MISSION_ACK, same retries.
//!
//! Known limits: only the mission type MISSION (no geofence or rally points); download is not
//! implemented (nothing here needs to read a mission back).

#![allow(deprecated)]

use parcelgcs_protocols::mav::common::{
    MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavMessage,
    MavMissionResult, MavMissionType,
};

/// 1.5 s per message: QGroundControl's mission protocol ack timeout (`PlanManager`,
/// `_ackTimeoutMilliseconds`), long enough for a 57600-baud telemetry radio.
pub const DEFAULT_TIMEOUT_NS: u64 = 1_500_000_000;
/// 5 repeats of a message: QGroundControl's `_maxRetryCount`.
pub const DEFAULT_RETRIES: u32 = 5;

/// Why a transaction failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MissionError {
    #[error("the vehicle did not answer after {attempts} attempts")]
    Timeout { attempts: u32 },
    #[error("the vehicle refused the mission: {result}")]
    Refused { result: String },
    #[error("the vehicle asked for item {seq} of {count}")]
    BadRequest { seq: u16, count: u16 },
    #[error("the vehicle link is not running")]
    LinkDown,
    #[error("the mission has {count} items, more than a u16 sequence can number")]
    TooLong { count: usize },
}

/// Who we talk to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    pub system: u8,
    pub component: u8,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Idle,
    Uploading {
        /// The message last sent, repeated on timeout.
        last: Box<MavMessage>,
        /// Items sent at least once.
        sent: u16,
    },
    Clearing,
    Done(Result<(), MissionError>),
}

/// One upload or clear transaction.
#[derive(Debug, Clone)]
pub struct Transaction {
    target: Target,
    items: Vec<MISSION_ITEM_INT_DATA>,
    phase: Phase,
    timeout_ns: u64,
    retries: u32,
    deadline: u64,
    attempts: u32,
}

impl Transaction {
    fn new(
        target: Target,
        items: Vec<MISSION_ITEM_INT_DATA>,
        timeout_ns: u64,
        retries: u32,
    ) -> Self {
        Self {
            target,
            items,
            phase: Phase::Idle,
            timeout_ns,
            retries,
            deadline: 0,
            attempts: 0,
        }
    }

    /// An upload of `items` (their `seq` and targets are rewritten to match). Returns the
    /// transaction and the first message to send.
    pub fn upload(
        target: Target,
        mut items: Vec<MISSION_ITEM_INT_DATA>,
        timeout_ns: u64,
        retries: u32,
        now: u64,
    ) -> Result<(Self, MavMessage), MissionError> {
        let count =
            u16::try_from(items.len()).map_err(|_| MissionError::TooLong { count: items.len() })?;
        for (i, it) in items.iter_mut().enumerate() {
            it.seq = i as u16;
            it.target_system = target.system;
            it.target_component = target.component;
            it.mission_type = MavMissionType::MAV_MISSION_TYPE_MISSION;
        }
        let mut t = Self::new(target, items, timeout_ns, retries);
        let first = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system: target.system,
            target_component: target.component,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            ..Default::default()
        });
        t.phase = Phase::Uploading {
            last: Box::new(first.clone()),
            sent: 0,
        };
        t.arm(now);
        Ok((t, first))
    }

    /// A clear of the vehicle's mission, with its first message.
    pub fn clear(target: Target, timeout_ns: u64, retries: u32, now: u64) -> (Self, MavMessage) {
        let mut t = Self::new(target, Vec::new(), timeout_ns, retries);
        t.phase = Phase::Clearing;
        t.arm(now);
        let first = t.clear_message();
        (t, first)
    }

    fn clear_message(&self) -> MavMessage {
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: self.target.system,
            target_component: self.target.component,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    }

    fn arm(&mut self, now: u64) {
        self.attempts += 1;
        self.deadline = now + self.timeout_ns;
    }

    /// The outcome, once finished.
    pub fn result(&self) -> Option<&Result<(), MissionError>> {
        match &self.phase {
            Phase::Done(r) => Some(r),
            _ => None,
        }
    }

    /// When [`Transaction::tick`] must run next.
    pub fn deadline(&self) -> Option<u64> {
        match self.phase {
            Phase::Done(_) | Phase::Idle => None,
            _ => Some(self.deadline),
        }
    }

    fn finish(&mut self, r: Result<(), MissionError>) {
        self.phase = Phase::Done(r);
    }

    /// A message from the vehicle (any; the irrelevant are ignored). Returns what to send.
    pub fn on_message(&mut self, msg: &MavMessage, now: u64) -> Option<MavMessage> {
        let count = self.items.len() as u16;
        match (&mut self.phase, msg) {
            (Phase::Uploading { .. }, MavMessage::MISSION_REQUEST_INT(r))
                if r.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION =>
            {
                self.send_item(r.seq, count, now)
            }
            (Phase::Uploading { .. }, MavMessage::MISSION_REQUEST(r))
                if r.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION =>
            {
                self.send_item(r.seq, count, now)
            }
            (Phase::Uploading { sent, .. }, MavMessage::MISSION_ACK(a))
                if a.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION =>
            {
                let sent = *sent;
                if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED {
                    if sent == count {
                        self.finish(Ok(()));
                    } else {
                        // An early ACCEPTED (a stale ACK of an earlier transaction): keep going.
                        return None;
                    }
                } else {
                    self.finish(Err(MissionError::Refused {
                        result: format!("{:?}", a.mavtype),
                    }));
                }
                None
            }
            (Phase::Clearing, MavMessage::MISSION_ACK(a))
                if a.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION =>
            {
                if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED {
                    self.finish(Ok(()));
                } else {
                    self.finish(Err(MissionError::Refused {
                        result: format!("{:?}", a.mavtype),
                    }));
                }
                None
            }
            _ => None,
        }
    }

    fn send_item(&mut self, seq: u16, count: u16, now: u64) -> Option<MavMessage> {
        let Some(item) = self.items.get(usize::from(seq)).cloned() else {
            self.finish(Err(MissionError::BadRequest { seq, count }));
            return None;
        };
        let msg = MavMessage::MISSION_ITEM_INT(item);
        if let Phase::Uploading { last, sent } = &mut self.phase {
            **last = msg.clone();
            *sent = (*sent).max(seq + 1);
        }
        // A request is an answer: the retry budget starts again for the next message.
        self.attempts = 0;
        self.arm(now);
        Some(msg)
    }

    /// Time passed: repeats the last message on timeout, or gives up.
    pub fn tick(&mut self, now: u64) -> Option<MavMessage> {
        let deadline = self.deadline()?;
        if now < deadline {
            return None;
        }
        if self.attempts > self.retries {
            let attempts = self.attempts;
            self.finish(Err(MissionError::Timeout { attempts }));
            return None;
        }
        self.arm(now);
        match &self.phase {
            Phase::Uploading { last, .. } => Some((**last).clone()),
            Phase::Clearing => Some(self.clear_message()),
            _ => None,
        }
    }
}

/// What the follower reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Progress {
    /// The vehicle's current item changed.
    Current(u16),
    /// An item was reached (MISSION_ITEM_REACHED), once per item.
    Reached(u16),
    /// The last item was reached.
    Finished,
}

/// Follows a mission's progress from the vehicle's messages.
#[derive(Debug, Clone, Default)]
pub struct Follower {
    total: u16,
    current: Option<u16>,
    reached: Vec<u16>,
}

impl Follower {
    /// A follower of a mission of `total` items.
    pub fn new(total: u16) -> Self {
        Self {
            total,
            ..Self::default()
        }
    }

    pub fn reached(&self) -> &[u16] {
        &self.reached
    }

    pub fn on_message(&mut self, msg: &MavMessage) -> Vec<Progress> {
        let mut out = Vec::new();
        match msg {
            MavMessage::MISSION_CURRENT(c) if self.current != Some(c.seq) => {
                self.current = Some(c.seq);
                out.push(Progress::Current(c.seq));
            }
            MavMessage::MISSION_ITEM_REACHED(r) if !self.reached.contains(&r.seq) => {
                self.reached.push(r.seq);
                out.push(Progress::Reached(r.seq));
                if self.total > 0 && r.seq + 1 == self.total {
                    out.push(Progress::Finished);
                }
            }
            _ => {}
        }
        out
    }
}
