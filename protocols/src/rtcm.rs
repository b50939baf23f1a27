//! RTCM3 (RTCM 10403.x) framing: the transport layer of the RTK corrections that parcelgcs relays
//! from a base station to the vehicle.
//!
//! Why our own code: the relay only needs the transport frame (preamble, length, CRC-24Q) and the
//! 12-bit message number, plus an encoder for tests and the simulator's base station. The
//! `rtcm-rs` crate decodes every message body, which is far more than the relay needs; the frame
//! layer is small enough to own and to test against pyrtcm.
//!
//! What it owns:
//! - [`Framer`]: a resyncing, allocation-light framer over a byte stream. It reports every frame
//!   whose CRC-24Q checks, with its message number, and counts CRC failures and discarded bytes.
//! - [`Frame`]: a borrowed, validated frame (`Frame::parse` checks one frame on its own).
//! - [`encode_frame`]: frames a payload (preamble, reserved bits, length, CRC-24Q).
//! - [`MessageType`]: message-number decoding and names for the RTK set (1005/1006, MSM1–7 of every
//!   constellation, 1230, 4072) — see [`messages`] for the 1005/1006 and MSM4/MSM7 bodies.
//! - [`gps_rtcm`]: MAVLink GPS_RTCM_DATA fragmenting and the PX4-rule reassembler.
//!
//! Frame layout (RTCM 10403.3, section 4, "Transport layer"):
//!
//! ```text
//! byte 0      0xD3 preamble
//! byte 1..2   6 reserved bits (sent as 0) + 10-bit payload length (0..=1023)
//! byte 3..    payload; its first 12 bits are the message number
//! last 3      CRC-24Q over preamble, length and payload, big-endian
//! ```
//!
//! Known limits and choices:
//! - The reserved bits are ignored on input, as PX4's `Rtcm3Parser` and RTKLIB do; a base that one
//!   day uses them still gets through. (pyrtcm rejects frames whose reserved bits are set.)
//! - Resync: a byte 0xD3 inside garbage looks like a preamble. If its claimed frame is complete and
//!   the CRC fails, it counts as a CRC failure and the framer rescans from the next byte. If its
//!   claimed frame is still incomplete, the framer looks further into the buffered bytes for a
//!   later complete frame with a good CRC and, when it finds one, drops the false start at once
//!   instead of waiting for up to 1029 bytes; a genuine long frame can only be cut this way if its
//!   own payload happens to contain a complete frame with a valid CRC-24Q (odds about 2^-24 per
//!   0xD3 byte in the payload).
//! - Zero-length frames are valid transport frames (RTCM 10403.3 allows a 0 length); they carry
//!   no message number.

pub mod bits;
pub mod gps_rtcm;
pub mod messages;

use std::fmt;

use thiserror::Error;

/// The frame preamble (RTCM 10403.3, section 4).
pub const PREAMBLE: u8 = 0xD3;
/// Preamble plus the two bytes of reserved bits and length.
pub const HEADER_LEN: usize = 3;
/// The CRC-24Q trailer.
pub const CRC_LEN: usize = 3;
/// The largest payload a 10-bit length can announce.
pub const MAX_PAYLOAD_LEN: usize = 1023;
/// The shortest frame: a zero-length payload.
pub const MIN_FRAME_LEN: usize = HEADER_LEN + CRC_LEN;
/// The longest frame: 3 + 1023 + 3 bytes.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;

/// CRC-24Q (Qualcomm): polynomial 0x1864CFB, initial value 0, no reflection, no final xor. The crc
/// catalogue lists the same parameters as CRC-24/LTE-A (`poly` 0x864CFB there, the x^24 term being
/// implicit); its check value for "123456789" is 0xCDE703, which a unit test below confirms. A
/// 16-table slicing implementation: the framer's throughput is dominated by this CRC.
static CRC24Q: crc::Crc<u32, crc::Table<16>> =
    crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_24_LTE_A);

/// CRC-24Q of `data`, as RTCM3 computes it over preamble, length and payload.
pub fn crc24q(data: &[u8]) -> u32 {
    CRC24Q.checksum(data)
}

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The payload does not fit the 10-bit length field.
    #[error("rtcm payload of {len} bytes exceeds the {max}-byte limit")]
    PayloadTooLong { len: usize, max: usize },
}

/// Frames `payload`: preamble, zero reserved bits, length, payload, CRC-24Q.
pub fn encode_frame(payload: &[u8]) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(payload.len() + MIN_FRAME_LEN);
    encode_frame_into(payload, &mut out)?;
    Ok(out)
}

/// Appends the frame of `payload` to `out` (nothing is appended on error).
pub fn encode_frame_into(payload: &[u8], out: &mut Vec<u8>) -> Result<(), EncodeError> {
    let len = payload.len();
    if len > MAX_PAYLOAD_LEN {
        return Err(EncodeError::PayloadTooLong {
            len,
            max: MAX_PAYLOAD_LEN,
        });
    }
    let start = out.len();
    out.reserve(len + MIN_FRAME_LEN);
    // The length is at most 1023, so the high byte carries only its two top bits and the six
    // reserved bits stay zero.
    out.extend_from_slice(&[PREAMBLE, (len >> 8) as u8, (len & 0xFF) as u8]);
    out.extend_from_slice(payload);
    let crc = crc24q(out.get(start..).unwrap_or_default());
    out.extend_from_slice(&[(crc >> 16) as u8, (crc >> 8) as u8, crc as u8]);
    Ok(())
}

/// Why a byte string is not exactly one valid frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameError {
    /// Shorter than the 6 bytes of an empty frame.
    #[error("rtcm frame of {len} bytes is shorter than the {min}-byte minimum")]
    TooShort { len: usize, min: usize },
    /// The first byte is not 0xD3.
    #[error("rtcm frame starts with {found:#04x}, not the 0xd3 preamble")]
    BadPreamble { found: u8 },
    /// The length field does not match the byte count.
    #[error("rtcm frame announces {declared} payload bytes but holds {actual}")]
    LengthMismatch { declared: usize, actual: usize },
    /// The CRC-24Q trailer does not match the bytes.
    #[error("rtcm crc-24q mismatch: computed {computed:#08x}, frame carries {carried:#08x}")]
    BadCrc { computed: u32, carried: u32 },
}

/// The payload length announced by the two bytes after the preamble (reserved bits masked off).
fn announced_len(b1: u8, b2: u8) -> usize {
    (usize::from(b1 & 0x03) << 8) | usize::from(b2)
}

/// The 24-bit big-endian value of three bytes.
fn be24(bytes: &[u8]) -> Option<u32> {
    match bytes {
        [a, b, c] => Some((u32::from(*a) << 16) | (u32::from(*b) << 8) | u32::from(*c)),
        _ => None,
    }
}

/// A complete frame whose CRC-24Q checked, borrowed from the framer's buffer or the caller's
/// bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    bytes: &'a [u8],
}

impl<'a> Frame<'a> {
    /// Checks that `bytes` is exactly one frame: preamble, length, CRC.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, FrameError> {
        let [first, b1, b2, ..] = bytes else {
            return Err(FrameError::TooShort {
                len: bytes.len(),
                min: MIN_FRAME_LEN,
            });
        };
        if bytes.len() < MIN_FRAME_LEN {
            return Err(FrameError::TooShort {
                len: bytes.len(),
                min: MIN_FRAME_LEN,
            });
        }
        if *first != PREAMBLE {
            return Err(FrameError::BadPreamble { found: *first });
        }
        let declared = announced_len(*b1, *b2);
        let actual = bytes.len() - MIN_FRAME_LEN;
        if declared != actual {
            return Err(FrameError::LengthMismatch { declared, actual });
        }
        let split = bytes.len() - CRC_LEN;
        let computed = crc24q(bytes.get(..split).unwrap_or_default());
        let carried = be24(bytes.get(split..).unwrap_or_default()).unwrap_or(u32::MAX);
        if computed != carried {
            return Err(FrameError::BadCrc { computed, carried });
        }
        Ok(Self { bytes })
    }

    /// The whole frame, preamble to CRC: what the vehicle's GPS wants.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The frame's length in bytes (6 to 1029).
    #[allow(clippy::len_without_is_empty)] // a frame is never empty: it has at least 6 bytes
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// The payload between header and CRC.
    pub fn payload(&self) -> &'a [u8] {
        self.bytes
            .get(HEADER_LEN..self.bytes.len().saturating_sub(CRC_LEN))
            .unwrap_or_default()
    }

    /// The 12-bit message number (DF002), or `None` for a payload shorter than 2 bytes.
    pub fn message_number(&self) -> Option<u16> {
        match self.payload() {
            [a, b, ..] => Some((u16::from(*a) << 4) | (u16::from(*b) >> 4)),
            _ => None,
        }
    }

    /// The message type, or `None` for a payload shorter than 2 bytes.
    pub fn message_type(&self) -> Option<MessageType> {
        self.message_number().map(MessageType::from_number)
    }
}

/// Counters of a [`Framer`], for the relay's telemetry. At any time
/// `bytes_in == frame_bytes + discarded_bytes + buffered`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FramerStats {
    /// Bytes pushed in.
    pub bytes_in: u64,
    /// Frames delivered (CRC good).
    pub frames: u64,
    /// Bytes in delivered frames.
    pub frame_bytes: u64,
    /// Complete candidate frames whose CRC-24Q failed. A 0xD3 byte inside garbage counts here too
    /// when its claimed frame completes: the counter is an upper bound on corrupted frames.
    pub crc_failures: u64,
    /// Bytes that belonged to no delivered frame (garbage, false preambles, corrupted frames).
    pub discarded_bytes: u64,
}

/// A resyncing RTCM3 framer over a byte stream: push bytes as they arrive, then pull frames until
/// it returns `None`.
///
/// ```
/// use parcelgcs_protocols::rtcm::{encode_frame, Framer};
/// let frame = encode_frame(&[0x3E, 0xD0, 0x00]).unwrap(); // message 1005, truncated body
/// let mut framer = Framer::new();
/// framer.push(b"noise");
/// framer.push(&frame);
/// let got = framer.next_frame().unwrap();
/// assert_eq!(got.message_number(), Some(1005));
/// assert_eq!(framer.stats().discarded_bytes, 5);
/// ```
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
    /// First byte of `buf` not yet consumed.
    start: usize,
    /// What the last look-ahead past an incomplete candidate found nothing in.
    lookahead: Option<Lookahead>,
    stats: FramerStats,
}

/// A look-ahead past the incomplete candidate at `head` searched `buf[..scanned_to]` and found
/// no valid frame. Candidates that were complete within it failed their CRC and never need a
/// second check, so each candidate's CRC is computed at most once per head: the look-ahead costs
/// O(1029) CRC bytes per candidate however the bytes are split into pushes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Lookahead {
    head: usize,
    scanned_to: usize,
}

impl Framer {
    /// An empty framer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends bytes from the stream. Frames become available through [`Framer::next_frame`];
    /// drain them after each push so the buffer stays within one frame of the input.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            // Keep only the unconsumed tail: at most one incomplete frame when the caller drains.
            self.buf.drain(..self.start);
            let shift = self.start;
            self.lookahead = self.lookahead.and_then(|l| {
                Some(Lookahead {
                    head: l.head.checked_sub(shift)?,
                    scanned_to: l.scanned_to.checked_sub(shift)?,
                })
            });
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
        self.stats.bytes_in += bytes.len() as u64;
    }

    /// Bytes held back: a partial frame waiting for the rest of its bytes.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// The counters so far.
    pub fn stats(&self) -> FramerStats {
        self.stats
    }

    /// Drops the buffered bytes (counted as discarded), e.g. when the source reconnects and the
    /// partial frame can never complete.
    pub fn reset(&mut self) {
        self.stats.discarded_bytes += self.buffered() as u64;
        self.buf.clear();
        self.start = 0;
        self.lookahead = None;
    }

    /// The next complete frame with a good CRC, or `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Frame<'_>> {
        loop {
            let avail = self.buf.get(self.start..).unwrap_or_default();
            let Some(skip) = avail.iter().position(|&b| b == PREAMBLE) else {
                self.discard(avail.len());
                return None;
            };
            self.discard(skip);
            let avail = self.buf.get(self.start..).unwrap_or_default();
            let [_, b1, b2, ..] = avail else {
                return None;
            };
            let total = announced_len(*b1, *b2) + MIN_FRAME_LEN;
            if avail.len() < total {
                // Bytes after the candidate's preamble that an earlier look-ahead searched.
                let searched = self
                    .lookahead
                    .filter(|l| l.head == self.start)
                    .map_or(0, |l| l.scanned_to.saturating_sub(self.start + 1));
                if self.lookahead.is_some_and(|l| l.head == self.start)
                    && searched + 1 == avail.len()
                {
                    return None;
                }
                match find_complete_frame(avail.get(1..).unwrap_or_default(), searched) {
                    Some(offset) => {
                        // A later frame is complete and valid while this candidate is not: the
                        // candidate was a false preamble.
                        self.discard(offset + 1);
                        continue;
                    }
                    None => {
                        self.lookahead = Some(Lookahead {
                            head: self.start,
                            scanned_to: self.buf.len(),
                        });
                        return None;
                    }
                }
            }
            let candidate = avail.get(..total).unwrap_or_default();
            if Frame::parse(candidate).is_err() {
                self.stats.crc_failures += 1;
                self.discard(1);
                continue;
            }
            let begin = self.start;
            self.start += total;
            self.lookahead = None;
            self.stats.frames += 1;
            self.stats.frame_bytes += total as u64;
            return self
                .buf
                .get(begin..begin + total)
                .map(|bytes| Frame { bytes });
        }
    }

    fn discard(&mut self, n: usize) {
        self.start += n;
        self.stats.discarded_bytes += n as u64;
    }
}

/// The offset in `bytes` of the first complete frame with a good CRC, if any. Candidates that
/// end within the first `searched` bytes were checked by an earlier call and failed.
fn find_complete_frame(bytes: &[u8], searched: usize) -> Option<usize> {
    let mut from = 0;
    while let Some(rel) = bytes.get(from..)?.iter().position(|&b| b == PREAMBLE) {
        let at = from + rel;
        let rest = bytes.get(at..)?;
        if let [_, b1, b2, ..] = rest {
            let total = announced_len(*b1, *b2) + MIN_FRAME_LEN;
            if at + total > searched
                && let Some(candidate) = rest.get(..total)
                && Frame::parse(candidate).is_ok()
            {
                return Some(at);
            }
        }
        from = at + 1;
    }
    None
}

/// A GNSS constellation, as the MSM message-number ranges assign them (RTCM 10403.3, table 3.5-2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Constellation {
    Gps,
    Glonass,
    Galileo,
    Sbas,
    Qzss,
    Beidou,
}

impl Constellation {
    /// The message number of MSM0 for this constellation: MSMn is `base + n`.
    pub const fn msm_base(self) -> u16 {
        match self {
            Self::Gps => 1070,
            Self::Glonass => 1080,
            Self::Galileo => 1090,
            Self::Sbas => 1100,
            Self::Qzss => 1110,
            Self::Beidou => 1120,
        }
    }

    /// The usual short name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Gps => "GPS",
            Self::Glonass => "GLONASS",
            Self::Galileo => "Galileo",
            Self::Sbas => "SBAS",
            Self::Qzss => "QZSS",
            Self::Beidou => "BeiDou",
        }
    }
}

/// An RTCM3 message number, decoded for the messages an RTK base sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageType {
    /// 1005: stationary RTK reference station antenna reference point.
    StationArp,
    /// 1006: the same with the antenna height.
    StationArpWithHeight,
    /// 1071–1127: multiple signal message `level` (1 to 7) of a constellation.
    Msm {
        constellation: Constellation,
        level: u8,
    },
    /// 1230: GLONASS L1 and L2 code-phase biases.
    GlonassCodePhaseBiases,
    /// 4072: u-blox proprietary (reference-station PVT for moving-base setups).
    UbloxProprietary,
    /// Any other number (0 to 4095).
    Other(u16),
}

impl MessageType {
    /// Decodes a 12-bit message number.
    pub fn from_number(number: u16) -> Self {
        const MSM: [Constellation; 6] = [
            Constellation::Gps,
            Constellation::Glonass,
            Constellation::Galileo,
            Constellation::Sbas,
            Constellation::Qzss,
            Constellation::Beidou,
        ];
        match number {
            1005 => Self::StationArp,
            1006 => Self::StationArpWithHeight,
            1230 => Self::GlonassCodePhaseBiases,
            4072 => Self::UbloxProprietary,
            _ => MSM
                .iter()
                .find_map(|&c| {
                    let level = number.checked_sub(c.msm_base())?;
                    (1..=7).contains(&level).then_some(Self::Msm {
                        constellation: c,
                        level: level as u8,
                    })
                })
                .unwrap_or(Self::Other(number)),
        }
    }

    /// The message number.
    pub fn number(self) -> u16 {
        match self {
            Self::StationArp => 1005,
            Self::StationArpWithHeight => 1006,
            Self::Msm {
                constellation,
                level,
            } => constellation.msm_base() + u16::from(level),
            Self::GlonassCodePhaseBiases => 1230,
            Self::UbloxProprietary => 4072,
            Self::Other(n) => n,
        }
    }

    /// Whether an RTK base usually sends it: the set the relay's telemetry names.
    pub fn is_rtk_set(self) -> bool {
        match self {
            Self::StationArp
            | Self::StationArpWithHeight
            | Self::GlonassCodePhaseBiases
            | Self::UbloxProprietary => true,
            Self::Msm {
                constellation,
                level,
            } => {
                matches!(
                    constellation,
                    Constellation::Gps
                        | Constellation::Glonass
                        | Constellation::Galileo
                        | Constellation::Beidou
                ) && matches!(level, 4 | 7)
            }
            Self::Other(_) => false,
        }
    }
}

impl fmt::Display for MessageType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::StationArp => f.write_str("1005 reference station ARP"),
            Self::StationArpWithHeight => f.write_str("1006 reference station ARP and height"),
            Self::Msm {
                constellation,
                level,
            } => write!(f, "{} {} MSM{}", self.number(), constellation.name(), level),
            Self::GlonassCodePhaseBiases => f.write_str("1230 GLONASS code-phase biases"),
            Self::UbloxProprietary => f.write_str("4072 u-blox proprietary"),
            Self::Other(n) => write!(f, "{n}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc24q_matches_the_catalogue_check_value() {
        assert_eq!(crc24q(b"123456789"), 0xCD_E703);
        assert_eq!(crc::CRC_24_LTE_A.poly | 0x100_0000, 0x186_4CFB);
    }

    #[test]
    fn message_numbers_round_trip_through_types() {
        for n in 0..4096u16 {
            assert_eq!(MessageType::from_number(n).number(), n);
        }
        assert_eq!(
            MessageType::from_number(1077),
            MessageType::Msm {
                constellation: Constellation::Gps,
                level: 7
            }
        );
        assert_eq!(MessageType::from_number(1080), MessageType::Other(1080));
        assert_eq!(
            MessageType::from_number(1127).to_string(),
            "1127 BeiDou MSM7"
        );
    }

    #[test]
    fn a_frame_behind_a_false_preamble_comes_out_with_its_last_byte() {
        // 0xD3 0x03 0xFF claims 1023 payload bytes that never come.
        let frame = encode_frame(&[0x3E, 0xD0, 9, 8, 7, 6]).unwrap();
        let mut framer = Framer::new();
        framer.push(&[0xD3, 0x03, 0xFF, 0x00]);
        for (i, b) in frame.iter().enumerate() {
            framer.push(&[*b]);
            let got = framer.next_frame().map(|f| f.as_bytes().to_vec());
            if i + 1 < frame.len() {
                assert_eq!(got, None, "byte {i}: the frame is not complete yet");
            } else {
                assert_eq!(got.as_deref(), Some(&frame[..]));
            }
        }
        assert_eq!(framer.stats().discarded_bytes, 4);
        assert_eq!(
            framer.stats().crc_failures,
            0,
            "an incomplete false start is no crc failure"
        );
    }

    #[test]
    fn a_frame_split_into_single_bytes_comes_out_once() {
        let frame = encode_frame(&[0x3E, 0xD0, 1, 2, 3]).unwrap();
        let mut framer = Framer::new();
        for (i, b) in frame.iter().enumerate() {
            framer.push(&[*b]);
            let got = framer.next_frame().map(|f| f.as_bytes().to_vec());
            if i + 1 < frame.len() {
                assert_eq!(got, None, "no frame before its last byte");
            } else {
                assert_eq!(got.as_deref(), Some(&frame[..]));
            }
        }
    }
}
