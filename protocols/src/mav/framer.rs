//! A sans-IO MAVLink frame decoder and encoder with counted errors.
//!
//! [`Framer`] takes bytes (a datagram or a chunk of a serial stream) and yields frames: it finds
//! each start byte (0xFE for MAVLink 1, 0xFD for MAVLink 2), checks the length, the CRC with the
//! message's CRC_EXTRA, unknown incompatibility flags and, when a key is configured, the MAVLink 2
//! signature and its timestamp; it resynchronises one byte past a start byte that did not begin a
//! valid frame. Frames of message ids the common dialect does not know cannot have their CRC
//! checked; they are still returned (raw, without a decoded message) so a router can forward
//! them, as mavlink-router does, and counted.
//!
//! The signing timestamp is MAVLink's: 10 µs units since 2015-01-01 00:00 UTC; the caller passes
//! wall time, so the encoder stays clock-free.

use std::collections::HashMap;

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const V1_OVERHEAD: usize = 8; // STX, len, seq, sys, comp, msgid, crc(2)
const V2_OVERHEAD: usize = 12; // STX, len, incompat, compat, seq, sys, comp, msgid(3), crc(2)
const SIGNATURE_LEN: usize = 13; // link id, timestamp(6), signature(6)
/// Seconds from the Unix epoch to MAVLink's signing epoch, 2015-01-01 00:00:00 UTC.
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;

/// A decoded frame.
#[derive(Debug, Clone)]
pub struct Frame {
    pub version: MavlinkVersion,
    pub system_id: u8,
    pub component_id: u8,
    pub sequence: u8,
    pub msg_id: u32,
    /// The decoded message; `None` for a message id the common dialect does not know.
    pub message: Option<MavMessage>,
    pub signed: bool,
    /// The whole frame as it was received.
    pub raw: Vec<u8>,
}

impl Frame {
    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        }
    }
}

/// Why bytes were dropped.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("bad crc on message {msg_id}: expected {expected:#06x}, found {found:#06x}")]
    BadCrc {
        msg_id: u32,
        expected: u16,
        found: u16,
    },
    #[error("bad signature on message {msg_id} from {system_id}/{component_id}")]
    BadSignature {
        msg_id: u32,
        system_id: u8,
        component_id: u8,
    },
    #[error("replayed or stale signature timestamp on message {msg_id}")]
    StaleSignature { msg_id: u32 },
    #[error("unsigned message {msg_id} refused: signing is required")]
    Unsigned { msg_id: u32 },
    #[error("unsupported incompatibility flags {flags:#04x}")]
    IncompatFlags { flags: u8 },
    #[error("message {msg_id} payload does not decode: {reason}")]
    Payload { msg_id: u32, reason: String },
}

/// Counters of what a framer saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    pub frames: u64,
    pub bytes: u64,
    pub bad_crc: u64,
    pub bad_signature: u64,
    pub unsigned_refused: u64,
    pub unknown_message: u64,
    pub bad_payload: u64,
    pub bad_flags: u64,
    /// Bytes skipped while looking for a start byte, and truncated frames.
    pub garbage_bytes: u64,
}

/// MAVLink 2 signing: a 32-byte secret key and this end's link id.
#[derive(Debug, Clone)]
pub struct SigningKey {
    pub key: [u8; 32],
    pub link_id: u8,
    /// Accept unsigned frames (and MAVLink 1) too.
    pub accept_unsigned: bool,
}

/// The incremental decoder.
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
    stats: FrameStats,
    signing: Option<SigningKey>,
    /// Last accepted signing timestamp per (link id, system, component), as the spec requires.
    stream_timestamps: HashMap<(u8, u8, u8), u64>,
}

/// The outcome of looking at the start of the buffer.
enum Scan {
    NeedMore,
    Skip(usize),
    Frame(usize),
}

impl Framer {
    pub fn new(signing: Option<SigningKey>) -> Self {
        Self {
            signing,
            ..Self::default()
        }
    }

    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.stats.bytes += bytes.len() as u64;
        self.buf.extend_from_slice(bytes);
    }

    /// Decodes a whole datagram: every frame in it, then whatever is left counts as garbage
    /// (a datagram never continues in the next one).
    pub fn decode_datagram(&mut self, datagram: &[u8]) -> Vec<Result<Frame, FrameError>> {
        self.push(datagram);
        let mut out = Vec::new();
        while let Some(r) = self.next_frame() {
            out.push(r);
        }
        self.stats.garbage_bytes += self.buf.len() as u64;
        self.buf.clear();
        out
    }

    /// The next frame or error, `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<Frame, FrameError>> {
        loop {
            match self.scan() {
                Scan::NeedMore => return None,
                Scan::Skip(n) => {
                    self.stats.garbage_bytes += n as u64;
                    self.buf.drain(..n);
                }
                Scan::Frame(len) => {
                    let raw: Vec<u8> = self.buf[..len].to_vec();
                    match self.check(&raw) {
                        Ok(frame) => {
                            self.buf.drain(..len);
                            self.stats.frames += 1;
                            return Some(Ok(frame));
                        }
                        Err(e) => {
                            // A bad CRC may mean a false start byte: resync one byte on. Other
                            // errors are well-framed frames we refuse: drop them whole.
                            let skip = if matches!(e, FrameError::BadCrc { .. }) {
                                1
                            } else {
                                len
                            };
                            self.buf.drain(..skip);
                            return Some(Err(e));
                        }
                    }
                }
            }
        }
    }

    fn scan(&self) -> Scan {
        let Some(start) = self.buf.iter().position(|&b| b == STX_V1 || b == STX_V2) else {
            return if self.buf.is_empty() {
                Scan::NeedMore
            } else {
                Scan::Skip(self.buf.len())
            };
        };
        if start > 0 {
            return Scan::Skip(start);
        }
        let Some(&len) = self.buf.get(1) else {
            return Scan::NeedMore;
        };
        let total = if self.buf[0] == STX_V1 {
            V1_OVERHEAD + usize::from(len)
        } else {
            let Some(&flags) = self.buf.get(2) else {
                return Scan::NeedMore;
            };
            V2_OVERHEAD
                + usize::from(len)
                + if flags & IFLAG_SIGNED != 0 {
                    SIGNATURE_LEN
                } else {
                    0
                }
        };
        if self.buf.len() < total {
            Scan::NeedMore
        } else {
            Scan::Frame(total)
        }
    }

    fn check(&mut self, raw: &[u8]) -> Result<Frame, FrameError> {
        let v2 = raw[0] == STX_V2;
        let len = usize::from(raw[1]);
        let (version, seq, sys, comp, msg_id, payload_at, signed) = if v2 {
            let flags = raw[2];
            if flags & !IFLAG_SIGNED != 0 {
                self.stats.bad_flags += 1;
                return Err(FrameError::IncompatFlags { flags });
            }
            let id = u32::from_le_bytes([raw[7], raw[8], raw[9], 0]);
            (
                MavlinkVersion::V2,
                raw[4],
                raw[5],
                raw[6],
                id,
                10,
                flags & IFLAG_SIGNED != 0,
            )
        } else {
            (
                MavlinkVersion::V1,
                raw[2],
                raw[3],
                raw[4],
                u32::from(raw[5]),
                6,
                false,
            )
        };
        let crc_at = payload_at + len;
        let found = u16::from_le_bytes([raw[crc_at], raw[crc_at + 1]]);
        let payload = &raw[payload_at..crc_at];
        let known = MavMessage::default_message_from_id(msg_id).is_some();
        if known {
            let expected = mavlink::calculate_crc(&raw[1..crc_at], MavMessage::extra_crc(msg_id));
            if expected != found {
                self.stats.bad_crc += 1;
                return Err(FrameError::BadCrc {
                    msg_id,
                    expected,
                    found,
                });
            }
        }
        self.check_signature(raw, signed, v2, msg_id, sys, comp)?;
        let message = if known {
            match MavMessage::parse(version, msg_id, payload) {
                Ok(m) => Some(m),
                Err(e) => {
                    self.stats.bad_payload += 1;
                    return Err(FrameError::Payload {
                        msg_id,
                        reason: e.to_string(),
                    });
                }
            }
        } else {
            self.stats.unknown_message += 1;
            None
        };
        Ok(Frame {
            version,
            system_id: sys,
            component_id: comp,
            sequence: seq,
            msg_id,
            message,
            signed,
            raw: raw.to_vec(),
        })
    }

    fn check_signature(
        &mut self,
        raw: &[u8],
        signed: bool,
        v2: bool,
        msg_id: u32,
        sys: u8,
        comp: u8,
    ) -> Result<(), FrameError> {
        let Some(signing) = &self.signing else {
            return Ok(());
        };
        if !signed {
            if signing.accept_unsigned {
                return Ok(());
            }
            self.stats.unsigned_refused += 1;
            let _ = v2;
            return Err(FrameError::Unsigned { msg_id });
        }
        let mut buf = [0u8; mavlink::consts::MAX_FRAME_SIZE];
        let n = raw.len().min(buf.len());
        buf[..n].copy_from_slice(&raw[..n]);
        let msg = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        let mut sig = [0u8; 6];
        msg.calculate_signature(&signing.key, &mut sig);
        if sig != msg.signature_value() {
            self.stats.bad_signature += 1;
            return Err(FrameError::BadSignature {
                msg_id,
                system_id: sys,
                component_id: comp,
            });
        }
        let ts = msg.signature_timestamp();
        let key = (msg.signature_link_id(), sys, comp);
        if let Some(&last) = self.stream_timestamps.get(&key)
            && ts <= last
        {
            self.stats.bad_signature += 1;
            return Err(FrameError::StaleSignature { msg_id });
        }
        self.stream_timestamps.insert(key, ts);
        Ok(())
    }
}

/// Encodes MAVLink 2 frames, signing them when a key is set.
#[derive(Debug)]
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signing: Option<SigningKey>,
    last_timestamp: u64,
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8, signing: Option<SigningKey>) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            signing,
            last_timestamp: 0,
        }
    }

    /// Encodes `msg` as the next frame. `wall_us` is wall time in µs since the Unix epoch, used
    /// only for the signing timestamp (which never goes backwards, even if the wall clock does).
    pub fn encode(&mut self, msg: &MavMessage, wall_us: u64) -> Vec<u8> {
        self.encode_as(self.system_id, self.component_id, msg, wall_us)
    }

    /// Encodes with another source address (a router re-emitting on behalf of a peer).
    pub fn encode_as(&mut self, sys: u8, comp: u8, msg: &MavMessage, wall_us: u64) -> Vec<u8> {
        let header = MavHeader {
            system_id: u32::from(sys),
            component_id: comp,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            None => raw.serialize_message(header, msg),
            Some(signing) => {
                raw.serialize_message_for_signing(header, msg);
                let since_epoch_10us =
                    wall_us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10;
                let ts = since_epoch_10us.max(self.last_timestamp + 1);
                self.last_timestamp = ts;
                *raw.signature_link_id_mut() = signing.link_id;
                raw.signature_timestamp_bytes_mut()
                    .copy_from_slice(&ts.to_le_bytes()[..6]);
                let mut sig = [0u8; 6];
                raw.calculate_signature(&signing.key, &mut sig);
                raw.signature_value_mut().copy_from_slice(&sig);
            }
        }
        raw.raw_bytes().to_vec()
    }
}

#[cfg(test)]
mod tests;
