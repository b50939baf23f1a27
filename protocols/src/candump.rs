//! candump log lines, `(1700000000.123456) can0 1234ABCD#DEADBEEF`, read and written.
//!
//! Why it exists: recorded CAN traffic from the modules is replayed through the same DroneCAN
//! reassembler as live traffic, and the daemon can log what it heard in the format every
//! SocketCAN tool reads (`candump -l` writes it, `canplayer` replays it).
//!
//! What it owns: one line's timestamp (kept exact, as a [`Duration`] from the Unix epoch or
//! whatever origin the log has), interface name and classic CAN frame. Identifiers are 3 hex
//! digits (standard) or 8 (extended); data is up to 8 hex bytes, optionally dot-separated as
//! `cansend` allows; `ID#R` and `ID#R<len>` are remote frames.
//!
//! Known limits: CAN FD (`ID##<flags><data>`) and CAN XL lines are refused; error frames parse
//! only as far as their identifier is a valid 29-bit one (the kernel's error flag makes it not);
//! a trailing direction token (`R` or `T`, written by `candump -x`) is accepted and dropped.
//! [`CandumpRecord::to_line`] writes microseconds, as candump does; finer digits are cut.

use std::fmt;
use std::time::Duration;

use crate::dronecan::{CanFrame, MAX_DATA_LEN};

/// Longest Linux interface name (`IFNAMSIZ` 16, less the NUL).
pub const MAX_INTERFACE_LEN: usize = 15;

/// One log line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CandumpRecord {
    pub timestamp: Duration,
    pub interface: String,
    pub frame: CanFrame,
}

/// Why a line is not a candump log line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CandumpError {
    #[error("missing or malformed timestamp")]
    BadTimestamp,
    #[error("missing or malformed interface name")]
    BadInterface,
    #[error("missing '#' between id and data")]
    MissingHash,
    #[error("can fd frames are not supported")]
    FdUnsupported,
    #[error("can id of {digits} hex digits, expected 3 or 8")]
    BadIdLength { digits: usize },
    #[error("can id is not hex")]
    BadId,
    #[error("can id {id:#x} out of range")]
    IdOutOfRange { id: u32 },
    #[error("data is not whole hex bytes")]
    BadData,
    #[error("data of {len} bytes exceeds 8")]
    DataTooLong { len: usize },
    #[error("remote frame length is not a digit 0 to 8")]
    BadRemoteLength,
    #[error("unexpected trailing text")]
    Trailing,
}

fn parse_timestamp(token: &str) -> Result<Duration, CandumpError> {
    let inner = token
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or(CandumpError::BadTimestamp)?;
    let (secs, frac) = inner.split_once('.').ok_or(CandumpError::BadTimestamp)?;
    let digits_only = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits_only(secs) || !digits_only(frac) || frac.len() > 9 {
        return Err(CandumpError::BadTimestamp);
    }
    let secs: u64 = secs.parse().map_err(|_| CandumpError::BadTimestamp)?;
    // Scale the fraction to nanoseconds: "123456" is 123456000 ns.
    let mut nanos: u32 = frac.parse().map_err(|_| CandumpError::BadTimestamp)?;
    for _ in frac.len()..9 {
        nanos *= 10;
    }
    Ok(Duration::new(secs, nanos))
}

fn hex_value(s: &str) -> Option<u32> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(s, 16).ok()
}

/// Parses `ID#DATA`, `ID#R` or `ID#R<len>`.
pub fn parse_frame(token: &str) -> Result<CanFrame, CandumpError> {
    let (id_text, data_text) = token.split_once('#').ok_or(CandumpError::MissingHash)?;
    if data_text.starts_with('#') {
        return Err(CandumpError::FdUnsupported);
    }
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        digits => return Err(CandumpError::BadIdLength { digits }),
    };
    let id = hex_value(id_text).ok_or(CandumpError::BadId)?;
    let out_of_range = |_| CandumpError::IdOutOfRange { id };
    if let Some(len) = data_text
        .strip_prefix('R')
        .or_else(|| data_text.strip_prefix('r'))
    {
        let dlc = match len.as_bytes() {
            [] => 0,
            [d @ b'0'..=b'8'] => d - b'0',
            _ => return Err(CandumpError::BadRemoteLength),
        };
        return CanFrame::remote(id, extended, dlc).map_err(out_of_range);
    }
    let mut data = [0u8; MAX_DATA_LEN];
    let mut len = 0usize;
    let mut digits = data_text.bytes().filter(|&b| b != b'.');
    while let Some(hi) = digits.next() {
        let lo = digits.next().ok_or(CandumpError::BadData)?;
        let byte = [hi, lo];
        let text = std::str::from_utf8(&byte).map_err(|_| CandumpError::BadData)?;
        let value = hex_value(text).ok_or(CandumpError::BadData)?;
        if len == MAX_DATA_LEN {
            return Err(CandumpError::DataTooLong {
                len: len + 1 + digits.count() / 2,
            });
        }
        if let Some(slot) = data.get_mut(len) {
            *slot = value as u8;
        }
        len += 1;
    }
    CanFrame::new(id, extended, &data[..len]).map_err(out_of_range)
}

/// Parses one line (surrounding whitespace and a line ending allowed).
pub fn parse_line(line: &str) -> Result<CandumpRecord, CandumpError> {
    let mut tokens = line.split_ascii_whitespace();
    let timestamp = parse_timestamp(tokens.next().ok_or(CandumpError::BadTimestamp)?)?;
    let interface = tokens.next().ok_or(CandumpError::BadInterface)?;
    if interface.len() > MAX_INTERFACE_LEN || interface.contains('#') {
        return Err(CandumpError::BadInterface);
    }
    let frame = parse_frame(tokens.next().ok_or(CandumpError::MissingHash)?)?;
    match (tokens.next(), tokens.next()) {
        (None, _) | (Some("R" | "T"), None) => {}
        _ => return Err(CandumpError::Trailing),
    }
    Ok(CandumpRecord {
        timestamp,
        interface: interface.to_owned(),
        frame,
    })
}

/// Parses a whole log, skipping blank lines; yields `(line number from 1, result)`.
pub fn parse_log(text: &str) -> impl Iterator<Item = (usize, Result<CandumpRecord, CandumpError>)> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, parse_line(l)))
}

/// Writes the frame part, `ID#DATA` or `ID#R`, as candump does (upper-case hex; a remote frame's
/// length only when it is not zero).
pub fn format_frame(frame: &CanFrame) -> String {
    let mut s = if frame.extended() {
        format!("{:08X}#", frame.id())
    } else {
        format!("{:03X}#", frame.id())
    };
    if frame.rtr() {
        s.push('R');
        if frame.dlc() > 0 {
            s.push(char::from(b'0' + frame.dlc()));
        }
    } else {
        for b in frame.data() {
            s.push_str(&format!("{b:02X}"));
        }
    }
    s
}

impl CandumpRecord {
    /// The log line, without a line ending.
    pub fn to_line(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for CandumpRecord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({}.{:06}) {} {}",
            self.timestamp.as_secs(),
            self.timestamp.subsec_micros(),
            self.interface,
            format_frame(&self.frame)
        )
    }
}
