//! The client side of MAVLink's log protocol, sans-IO: MAVLink messages and a monotonic time in,
//! messages to send and a result out.
//!
//! [`List`] sends LOG_REQUEST_LIST and gathers LOG_ENTRY until it has `num_logs` of them (a
//! vehicle with no log answers one entry with `num_logs` 0), asking again after a timeout.
//! [`Download`] fetches one log: LOG_REQUEST_DATA for the whole file, then for each gap that is
//! still missing (loss on UDP is normal: a dropped LOG_DATA leaves a hole the stream does not
//! come back to), one request at a time as PX4's handler serves one transfer at a time (a new
//! request replaces the running one). A gap is re-requested as soon as the stream of the
//! previous request has passed its end, or after `timeout_ns` without a new byte; `retries`
//! such timeouts in a row end the download. Received ranges are tracked in 90-byte blocks (the
//! LOG_DATA payload): requests always start on a block, so every chunk PX4 sends is one block.
//! The end is LOG_REQUEST_END, as QGroundControl sends, so the vehicle stops streaming.
//!
//! Known limits: logs above [`MAX_LOG_BYTES`] are refused (the size comes from the vehicle and
//! is allocated up front); chunks that do not start on a block boundary are ignored (PX4 never
//! sends them for block-aligned requests).

use parcelgcs_protocols::mav::common::{
    LOG_REQUEST_DATA_DATA, LOG_REQUEST_END_DATA, LOG_REQUEST_LIST_DATA, MavMessage,
};

use crate::clock::MonoNs;

/// LOG_DATA's payload size (MAVLink common.xml: `uint8_t data[90]`).
pub const CHUNK: u32 = 90;
/// Re-request after this long without a new byte: ten times the loopback round trip of a PX4
/// stream's first chunk is far below it, while a lost last chunk costs no more than this.
pub const DEFAULT_TIMEOUT_NS: u64 = 500_000_000;
/// Timeouts in a row (no new byte at all) before giving up: 5 s of silence.
pub const DEFAULT_RETRIES: u32 = 10;
/// The largest log this client allocates for: a 256 MiB ULog is hours of PX4's default topics.
pub const MAX_LOG_BYTES: u32 = 256 * 1024 * 1024;

/// The vehicle the requests go to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    pub system: u8,
    pub component: u8,
}

/// One log on the vehicle, from LOG_ENTRY.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogEntry {
    pub id: u16,
    pub num_logs: u16,
    pub last_log_num: u16,
    /// Seconds since 1970; 0 when the vehicle does not know.
    pub time_utc: u32,
    pub size: u32,
}

/// Why a listing or download failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LogError {
    #[error("vehicle link is not running")]
    LinkDown,
    #[error("no {what} from the vehicle after {attempts} requests")]
    Timeout { what: &'static str, attempts: u32 },
    #[error("the vehicle has no logs")]
    NoLogs,
    #[error("the vehicle is still armed after {waited_s} s, so its log is still open")]
    StillArmed { waited_s: u64 },
    #[error("log {id} is {size} bytes, above the {limit}-byte limit")]
    TooLarge { id: u16, size: u32, limit: u32 },
    #[error("log {id} ends at {at} bytes but its entry says {size}")]
    Truncated { id: u16, at: u32, size: u32 },
    #[error("write {path}: {reason}")]
    Write { path: String, reason: String },
    #[error("{path} has {got} bytes after writing, the log has {expected}")]
    SizeMismatch {
        path: String,
        got: u64,
        expected: u32,
    },
}

/// Gathers the vehicle's log list.
#[derive(Debug, Clone)]
pub struct List {
    target: Target,
    timeout_ns: u64,
    retries: u32,
    attempts: u32,
    deadline: MonoNs,
    entries: Vec<LogEntry>,
    expected: Option<u16>,
    result: Option<Result<Vec<LogEntry>, LogError>>,
}

impl List {
    /// The list request and its first message.
    pub fn new(target: Target, timeout_ns: u64, retries: u32, now: MonoNs) -> (Self, MavMessage) {
        let l = Self {
            target,
            timeout_ns,
            retries,
            attempts: 1,
            deadline: now.saturating_add(timeout_ns),
            entries: Vec::new(),
            expected: None,
            result: None,
        };
        let first = l.request();
        (l, first)
    }

    fn request(&self) -> MavMessage {
        MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
            start: 0,
            end: 0xffff,
            target_system: self.target.system,
            target_component: self.target.component,
        })
    }

    pub fn result(&self) -> Option<&Result<Vec<LogEntry>, LogError>> {
        self.result.as_ref()
    }

    pub fn deadline(&self) -> Option<MonoNs> {
        self.result.is_none().then_some(self.deadline)
    }

    pub fn on_message(&mut self, msg: &MavMessage, now: MonoNs) -> Option<MavMessage> {
        let MavMessage::LOG_ENTRY(e) = msg else {
            return None;
        };
        if self.result.is_some() {
            return None;
        }
        self.deadline = now.saturating_add(self.timeout_ns);
        if e.num_logs == 0 {
            self.result = Some(Ok(Vec::new()));
            return None;
        }
        self.expected = Some(e.num_logs);
        if !self.entries.iter().any(|x| x.id == e.id) {
            self.entries.push(LogEntry {
                id: e.id,
                num_logs: e.num_logs,
                last_log_num: e.last_log_num,
                time_utc: e.time_utc,
                size: e.size,
            });
        }
        if self.entries.len() >= usize::from(e.num_logs) {
            let mut entries = std::mem::take(&mut self.entries);
            entries.sort_by_key(|x| x.id);
            self.result = Some(Ok(entries));
        }
        None
    }

    pub fn tick(&mut self, now: MonoNs) -> Option<MavMessage> {
        if self.result.is_some() || now < self.deadline {
            return None;
        }
        if self.attempts > self.retries {
            self.result = Some(Err(LogError::Timeout {
                what: "LOG_ENTRY",
                attempts: self.attempts,
            }));
            return None;
        }
        self.attempts += 1;
        self.deadline = now.saturating_add(self.timeout_ns);
        Some(self.request())
    }
}

/// How far a download has come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub received: u32,
    pub size: u32,
    /// Requests after the first (gaps and timeouts).
    pub rerequests: u32,
    /// Chunks that brought nothing new (duplicates) or did not fit (misaligned, wrong size).
    pub ignored: u32,
}

/// Downloads one log.
#[derive(Debug, Clone)]
pub struct Download {
    target: Target,
    id: u16,
    size: u32,
    data: Vec<u8>,
    have: Vec<bool>,
    received: u32,
    /// The running request's range.
    request_ofs: u32,
    request_end: u32,
    timeout_ns: u64,
    retries: u32,
    silent_timeouts: u32,
    deadline: MonoNs,
    rerequests: u32,
    ignored: u32,
    result: Option<Result<(), LogError>>,
}

impl Download {
    /// The download of `entry` and its first request (none for an empty log, which is complete
    /// at once).
    pub fn new(
        target: Target,
        entry: &LogEntry,
        timeout_ns: u64,
        retries: u32,
        now: MonoNs,
    ) -> Result<(Self, Option<MavMessage>), LogError> {
        if entry.size > MAX_LOG_BYTES {
            return Err(LogError::TooLarge {
                id: entry.id,
                size: entry.size,
                limit: MAX_LOG_BYTES,
            });
        }
        let blocks = entry.size.div_ceil(CHUNK) as usize;
        let mut d = Self {
            target,
            id: entry.id,
            size: entry.size,
            data: vec![0; entry.size as usize],
            have: vec![false; blocks],
            received: 0,
            request_ofs: 0,
            request_end: 0,
            timeout_ns,
            retries,
            silent_timeouts: 0,
            deadline: now.saturating_add(timeout_ns),
            rerequests: 0,
            ignored: 0,
            result: None,
        };
        if entry.size == 0 {
            d.result = Some(Ok(()));
            return Ok((d, None));
        }
        let first = d.next_request();
        Ok((d, first))
    }

    pub fn progress(&self) -> Progress {
        Progress {
            received: self.received,
            size: self.size,
            rerequests: self.rerequests,
            ignored: self.ignored,
        }
    }

    pub fn result(&self) -> Option<&Result<(), LogError>> {
        self.result.as_ref()
    }

    pub fn deadline(&self) -> Option<MonoNs> {
        self.result.is_none().then_some(self.deadline)
    }

    /// The log's bytes once the download succeeded.
    pub fn into_data(self) -> Option<Vec<u8>> {
        matches!(self.result, Some(Ok(()))).then_some(self.data)
    }

    /// LOG_REQUEST_DATA for the first missing gap (a run of missing blocks), or None when
    /// nothing is missing.
    fn next_request(&mut self) -> Option<MavMessage> {
        let first = self.have.iter().position(|h| !h)?;
        let run = self
            .have
            .get(first..)
            .map_or(0, |rest| rest.iter().take_while(|h| !**h).count());
        let ofs = first as u32 * CHUNK;
        let end = ((first + run) as u32).saturating_mul(CHUNK).min(self.size);
        self.request_ofs = ofs;
        self.request_end = end;
        Some(MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs,
            count: end - ofs,
            id: self.id,
            target_system: self.target.system,
            target_component: self.target.component,
        }))
    }

    fn end_message(&self) -> MavMessage {
        MavMessage::LOG_REQUEST_END(LOG_REQUEST_END_DATA {
            target_system: self.target.system,
            target_component: self.target.component,
        })
    }

    pub fn on_message(&mut self, msg: &MavMessage, now: MonoNs) -> Option<MavMessage> {
        let MavMessage::LOG_DATA(d) = msg else {
            return None;
        };
        if self.result.is_some() || d.id != self.id {
            return None;
        }
        if d.count == 0 {
            // The vehicle's end of file: before the entry's size, the log is shorter than said.
            if d.ofs < self.size {
                self.result = Some(Err(LogError::Truncated {
                    id: self.id,
                    at: d.ofs,
                    size: self.size,
                }));
                return Some(self.end_message());
            }
            self.ignored += 1;
            return None;
        }
        let block = (d.ofs / CHUNK) as usize;
        let want = self.size.saturating_sub(d.ofs).min(CHUNK);
        let fits = d.ofs % CHUNK == 0 && u32::from(d.count) == want;
        let new = fits && self.have.get(block) == Some(&false);
        if new {
            let at = d.ofs as usize;
            let n = usize::from(d.count);
            if let (Some(dst), Some(src)) = (self.data.get_mut(at..at + n), d.data.get(..n)) {
                dst.copy_from_slice(src);
                if let Some(h) = self.have.get_mut(block) {
                    *h = true;
                }
                self.received += u32::from(d.count);
                self.silent_timeouts = 0;
                self.deadline = now.saturating_add(self.timeout_ns);
            }
        } else {
            self.ignored += 1;
        }
        if self.received == self.size {
            self.result = Some(Ok(()));
            return Some(self.end_message());
        }
        // The running request's stream has passed its end: what is still missing was lost. (A
        // late chunk of an earlier request, before this one's start, says nothing about it.)
        if d.ofs >= self.request_ofs && d.ofs.saturating_add(u32::from(d.count)) >= self.request_end
        {
            self.rerequests += 1;
            self.deadline = now.saturating_add(self.timeout_ns);
            return self.next_request();
        }
        None
    }

    pub fn tick(&mut self, now: MonoNs) -> Option<MavMessage> {
        if self.result.is_some() || now < self.deadline {
            return None;
        }
        self.silent_timeouts += 1;
        if self.silent_timeouts > self.retries {
            self.result = Some(Err(LogError::Timeout {
                what: "LOG_DATA",
                attempts: self.silent_timeouts,
            }));
            return Some(self.end_message());
        }
        self.rerequests += 1;
        self.deadline = now.saturating_add(self.timeout_ns);
        self.next_request()
    }
}

/// The newest log of a list: the highest id (PX4 lists oldest first).
pub fn newest(entries: &[LogEntry]) -> Option<LogEntry> {
    entries.iter().max_by_key(|e| e.id).copied()
}
