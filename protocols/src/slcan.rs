//! SLCAN: the Lawicel ASCII protocol that CANable-style USB-CAN adapters speak over a serial
//! port, sans-IO.
//!
//! Why it exists: a ground station without a CAN interface reads the modules' power boards
//! through a USB adapter, and the end-to-end tests drive SLCAN over a pty pair because the test
//! kernel has no vcan (issue 9).
//!
//! What it owns: every line either side of the serial link sends, as [`SlcanMessage`]: frames
//! `tIIIL<data>`, `TIIIIIIIIL<data>`, remote frames `rIIIL` / `RIIIIIIIIL` (each optionally
//! followed by a 4-digit hex millisecond timestamp), the set-up commands `S0`..`S8`, `O`, `L`,
//! `C`, `V`, `F` and their replies (`\r` for OK, BEL for an error, `z` / `Z` after a transmit,
//! `Vhhss`, `Fxx`).
//! Lines end in CR (LF is accepted too). [`encode`] writes them, [`SlcanDecoder`] reads a byte
//! stream: it never needs more than one line of memory, resynchronises at the next terminator or
//! at a frame command buried in noise, and counts what it threw away.
//!
//! Bitrate codes follow the CANable firmware and python-can: `S7` is 750 kbit/s there, where
//! Lawicel's manual and pydronecan say 800 kbit/s; avoid `S7` between mixed peers. Known limits: CAN FD (`d`, `D`, `b`, `B`) and the
//! register-level `s` bit timing command are not supported and read as unknown commands.

use crate::dronecan::{CanFrame, MAX_DATA_LEN};

/// Longest line we keep: `T` + 8 id + 1 length + 16 data + 4 timestamp = 30, rounded up.
pub const MAX_LINE: usize = 32;

const CR: u8 = b'\r';
const LF: u8 = b'\n';
const BEL: u8 = 0x07;

/// Bytes that start a line worth resynchronising on; none of them is a hex digit, so they
/// cannot be the inside of a frame's id or data.
const RESYNC_STARTS: &[u8] = b"tTrRSOLVzZ";

/// A CAN bitrate selectable with `Sn`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bitrate {
    Kbit10,
    Kbit20,
    Kbit50,
    Kbit100,
    Kbit125,
    Kbit250,
    Kbit500,
    /// `S7`: 750 kbit/s on CANable and in python-can (800 kbit/s in Lawicel's manual).
    Kbit750,
    Mbit1,
}

impl Bitrate {
    const ALL: [Self; 9] = [
        Self::Kbit10,
        Self::Kbit20,
        Self::Kbit50,
        Self::Kbit100,
        Self::Kbit125,
        Self::Kbit250,
        Self::Kbit500,
        Self::Kbit750,
        Self::Mbit1,
    ];

    /// The digit after `S`.
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code)).copied()
    }

    pub fn bits_per_second(self) -> u32 {
        match self {
            Self::Kbit10 => 10_000,
            Self::Kbit20 => 20_000,
            Self::Kbit50 => 50_000,
            Self::Kbit100 => 100_000,
            Self::Kbit125 => 125_000,
            Self::Kbit250 => 250_000,
            Self::Kbit500 => 500_000,
            Self::Kbit750 => 750_000,
            Self::Mbit1 => 1_000_000,
        }
    }

    pub fn from_bits_per_second(bps: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.bits_per_second() == bps)
    }
}

/// One SLCAN line (or a bare CR / BEL reply).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlcanMessage {
    /// A received or to-be-sent frame; adapters with timestamps on add milliseconds 0..60000.
    Frame {
        frame: CanFrame,
        timestamp_ms: Option<u16>,
    },
    SetBitrate(Bitrate),
    /// `O`: open the channel.
    Open,
    /// `L`: open listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `V` alone: ask for the version.
    VersionRequest,
    /// `F` alone: ask for (and clear) the status flags; pydronecan sends it when it opens.
    StatusFlagsRequest,
    /// `Fxx`: the status flags (bus errors, overruns) as the adapter reports them.
    StatusFlags(u8),
    /// `Vhhss`: hardware and software version, four ASCII alphanumerics.
    Version([u8; 4]),
    /// `z` / `Z`: a transmitted standard / extended frame was queued.
    TxAck {
        extended: bool,
    },
    /// A bare CR: from an adapter, "command accepted"; from a host, the empty command that
    /// pydronecan and python-can send to reset the adapter's parser.
    Ok,
    /// BEL: command refused.
    Error,
}

/// Why a line is not SLCAN.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SlcanError {
    #[error("line of {len} bytes exceeds {max}")]
    LineTooLong { len: usize, max: usize },
    #[error("unknown command byte {byte:#04x}")]
    UnknownCommand { byte: u8 },
    #[error("'{command}' line has bad length {len}")]
    BadLength { command: char, len: usize },
    #[error("'{command}' line has a non-hex character at {position}")]
    BadHex { command: char, position: usize },
    #[error("bad length code {dlc:#04x}")]
    BadDlc { dlc: u8 },
    #[error("can id {id:#x} out of range")]
    IdOutOfRange { id: u32 },
    #[error("unknown bitrate code {code:#04x}")]
    BadBitrate { code: u8 },
    #[error("{len} bytes of garbage cut off by an error reply")]
    Unterminated { len: usize },
}

/// Appends one message, terminator included. Hex digits are upper case, as python-can and the
/// CANable firmware write them.
pub fn encode(msg: &SlcanMessage, out: &mut Vec<u8>) {
    match msg {
        SlcanMessage::Frame {
            frame,
            timestamp_ms,
        } => {
            let cmd = match (frame.extended(), frame.rtr()) {
                (false, false) => b't',
                (true, false) => b'T',
                (false, true) => b'r',
                (true, true) => b'R',
            };
            out.push(cmd);
            let digits = if frame.extended() { 8 } else { 3 };
            push_hex(out, frame.id(), digits);
            out.push(b'0' + frame.dlc());
            for &b in frame.data() {
                push_hex(out, b.into(), 2);
            }
            if let Some(ts) = timestamp_ms {
                push_hex(out, (*ts).into(), 4);
            }
        }
        SlcanMessage::SetBitrate(b) => {
            out.push(b'S');
            out.push(b'0' + b.code());
        }
        SlcanMessage::Open => out.push(b'O'),
        SlcanMessage::ListenOnly => out.push(b'L'),
        SlcanMessage::Close => out.push(b'C'),
        SlcanMessage::VersionRequest => out.push(b'V'),
        SlcanMessage::StatusFlagsRequest => out.push(b'F'),
        SlcanMessage::StatusFlags(flags) => {
            out.push(b'F');
            push_hex(out, (*flags).into(), 2);
        }
        SlcanMessage::Version(code) => {
            out.push(b'V');
            out.extend_from_slice(code);
        }
        SlcanMessage::TxAck { extended } => out.push(if *extended { b'Z' } else { b'z' }),
        SlcanMessage::Ok => {}
        SlcanMessage::Error => {
            // BEL is its own terminator.
            out.push(BEL);
            return;
        }
    }
    out.push(CR);
}

/// Appends a frame line (no timestamp).
pub fn encode_frame(frame: &CanFrame, out: &mut Vec<u8>) {
    encode(
        &SlcanMessage::Frame {
            frame: *frame,
            timestamp_ms: None,
        },
        out,
    );
}

fn push_hex(out: &mut Vec<u8>, value: u32, digits: u32) {
    const HEX: &[u8; 16] = b"0123456789ABCDEF";
    for i in (0..digits).rev() {
        out.push(HEX[((value >> (4 * i)) & 0xF) as usize]);
    }
}

fn hex_digit(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

/// Parses `line[start..start+digits]` as hex.
fn hex_at(line: &[u8], start: usize, digits: usize, command: char) -> Result<u32, SlcanError> {
    let mut v = 0u32;
    for pos in start..start + digits {
        let d = line
            .get(pos)
            .copied()
            .and_then(hex_digit)
            .ok_or(SlcanError::BadHex {
                command,
                position: pos,
            })?;
        v = (v << 4) | u32::from(d);
    }
    Ok(v)
}

fn parse_frame(line: &[u8], extended: bool, rtr: bool) -> Result<SlcanMessage, SlcanError> {
    let command = char::from(line.first().copied().unwrap_or(b'?'));
    let id_digits = if extended { 8 } else { 3 };
    let head = 1 + id_digits + 1;
    if line.len() < head {
        return Err(SlcanError::BadLength {
            command,
            len: line.len(),
        });
    }
    let id = hex_at(line, 1, id_digits, command)?;
    let dlc_char = line.get(head - 1).copied().unwrap_or(0);
    let dlc = match dlc_char {
        b'0'..=b'8' => dlc_char - b'0',
        _ => return Err(SlcanError::BadDlc { dlc: dlc_char }),
    };
    let data_digits = if rtr { 0 } else { 2 * usize::from(dlc) };
    let timestamp_ms = match line.len().checked_sub(head + data_digits) {
        Some(0) => None,
        Some(4) => Some(hex_at(line, head + data_digits, 4, command)? as u16),
        _ => {
            return Err(SlcanError::BadLength {
                command,
                len: line.len(),
            });
        }
    };
    let frame = if rtr {
        CanFrame::remote(id, extended, dlc)
    } else {
        let mut data = [0u8; MAX_DATA_LEN];
        for (i, byte) in data.iter_mut().take(usize::from(dlc)).enumerate() {
            *byte = hex_at(line, head + 2 * i, 2, command)? as u8;
        }
        CanFrame::new(id, extended, &data[..usize::from(dlc)])
    }
    .map_err(|_| SlcanError::IdOutOfRange { id })?;
    Ok(SlcanMessage::Frame {
        frame,
        timestamp_ms,
    })
}

/// Parses one line without its terminator.
pub fn parse_line(line: &[u8]) -> Result<SlcanMessage, SlcanError> {
    let Some(&first) = line.first() else {
        return Ok(SlcanMessage::Ok);
    };
    let command = char::from(first);
    let exact = |n: usize, msg: SlcanMessage| {
        if line.len() == n {
            Ok(msg)
        } else {
            Err(SlcanError::BadLength {
                command,
                len: line.len(),
            })
        }
    };
    match first {
        b't' => parse_frame(line, false, false),
        b'T' => parse_frame(line, true, false),
        b'r' => parse_frame(line, false, true),
        b'R' => parse_frame(line, true, true),
        b'S' => {
            if line.len() != 2 {
                return Err(SlcanError::BadLength {
                    command,
                    len: line.len(),
                });
            }
            let c = line.get(1).copied().unwrap_or(0);
            c.checked_sub(b'0')
                .and_then(Bitrate::from_code)
                .map(SlcanMessage::SetBitrate)
                .ok_or(SlcanError::BadBitrate { code: c })
        }
        b'O' => exact(1, SlcanMessage::Open),
        b'L' => exact(1, SlcanMessage::ListenOnly),
        b'C' => exact(1, SlcanMessage::Close),
        b'F' => match line.len() {
            1 => Ok(SlcanMessage::StatusFlagsRequest),
            3 => Ok(SlcanMessage::StatusFlags(hex_at(line, 1, 2, command)? as u8)),
            len => Err(SlcanError::BadLength { command, len }),
        },
        b'z' => exact(1, SlcanMessage::TxAck { extended: false }),
        b'Z' => exact(1, SlcanMessage::TxAck { extended: true }),
        b'V' => match line {
            [_] => Ok(SlcanMessage::VersionRequest),
            [_, rest @ ..] => match <[u8; 4]>::try_from(rest) {
                Ok(code) if code.iter().all(u8::is_ascii_alphanumeric) => {
                    Ok(SlcanMessage::Version(code))
                }
                _ => Err(SlcanError::BadLength {
                    command,
                    len: line.len(),
                }),
            },
            [] => Ok(SlcanMessage::Ok),
        },
        other => Err(SlcanError::UnknownCommand { byte: other }),
    }
}

/// What the decoder has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlcanStats {
    pub bytes: u64,
    pub messages: u64,
    pub frames: u64,
    pub errors: u64,
    /// Bytes thrown away: bad lines, noise before a resynchronised line, overflow.
    pub garbage_bytes: u64,
    /// Lines recovered from behind noise.
    pub resyncs: u64,
}

/// A streaming SLCAN reader.
#[derive(Debug)]
pub struct SlcanDecoder {
    line: [u8; MAX_LINE],
    len: usize,
    /// Bytes pushed out of the front of a full line buffer.
    overflow: usize,
    pending: Option<SlcanMessage>,
    stats: SlcanStats,
}

impl Default for SlcanDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl SlcanDecoder {
    pub fn new() -> Self {
        Self {
            line: [0; MAX_LINE],
            len: 0,
            overflow: 0,
            pending: None,
            stats: SlcanStats::default(),
        }
    }

    pub fn stats(&self) -> &SlcanStats {
        &self.stats
    }

    /// Reads `bytes`, yielding every message or error they complete. A partial line at the end
    /// waits for the next call. Run the iterator to its end: bytes it has not reached when it is
    /// dropped are not read.
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed {
            decoder: self,
            bytes,
            pos: 0,
        }
    }

    /// Reads one byte. Private because a BEL after noise yields two items (the error for the
    /// noise, then the BEL reply), and only [`Feed`] hands out the second.
    fn push(&mut self, byte: u8) -> Option<Result<SlcanMessage, SlcanError>> {
        self.stats.bytes += 1;
        let r = match byte {
            CR | LF => self.end_line(byte == CR),
            BEL => {
                if self.len == 0 && self.overflow == 0 {
                    Some(Ok(SlcanMessage::Error))
                } else {
                    let len = self.len + self.overflow;
                    self.reset();
                    self.stats.garbage_bytes += len as u64;
                    self.pending = Some(SlcanMessage::Error);
                    Some(Err(SlcanError::Unterminated { len }))
                }
            }
            b => {
                if self.len == MAX_LINE {
                    // Keep the newest bytes: a line after noise is at the end of the window.
                    self.line.copy_within(1.., 0);
                    self.len -= 1;
                    self.overflow += 1;
                }
                if let Some(slot) = self.line.get_mut(self.len) {
                    *slot = b;
                    self.len += 1;
                }
                None
            }
        };
        match &r {
            Some(Ok(m)) => self.count_message(m),
            Some(Err(_)) => self.stats.errors += 1,
            None => {}
        }
        r
    }

    fn count_message(&mut self, m: &SlcanMessage) {
        self.stats.messages += 1;
        if matches!(m, SlcanMessage::Frame { .. }) {
            self.stats.frames += 1;
        }
    }

    fn reset(&mut self) {
        self.len = 0;
        self.overflow = 0;
    }

    fn end_line(&mut self, cr: bool) -> Option<Result<SlcanMessage, SlcanError>> {
        let len = self.len;
        let overflow = self.overflow;
        self.reset();
        let line = self.line.get(..len).unwrap_or(&[]);
        if len == 0 && overflow == 0 {
            // A bare CR is the OK reply; a lone LF (after a CR, or typed) means nothing.
            return cr.then_some(Ok(SlcanMessage::Ok));
        }
        let first_error = if overflow == 0 {
            match parse_line(line) {
                Ok(m) => return Some(Ok(m)),
                Err(e) => e,
            }
        } else {
            SlcanError::LineTooLong {
                len: len + overflow,
                max: MAX_LINE,
            }
        };
        // Look for a line that starts after the noise.
        for start in 1..len {
            let Some(rest) = line.get(start..) else { break };
            if !rest.first().is_some_and(|b| RESYNC_STARTS.contains(b)) {
                continue;
            }
            if let Ok(m) = parse_line(rest) {
                self.stats.resyncs += 1;
                self.stats.garbage_bytes += (overflow + start) as u64;
                return Some(Ok(m));
            }
        }
        self.stats.garbage_bytes += (overflow + len) as u64;
        Some(Err(first_error))
    }
}

/// The iterator of [`SlcanDecoder::feed`].
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut SlcanDecoder,
    bytes: &'b [u8],
    pos: usize,
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<SlcanMessage, SlcanError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.decoder.pending.take() {
                self.decoder.count_message(&m);
                return Some(Ok(m));
            }
            let &b = self.bytes.get(self.pos)?;
            self.pos += 1;
            if let Some(r) = self.decoder.push(b) {
                return Some(r);
            }
        }
    }
}
