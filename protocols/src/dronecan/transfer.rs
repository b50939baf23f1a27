//! DroneCAN transfers over classic CAN: the tail byte, the transfer CRC, splitting a payload
//! into frames and reassembling frames into payloads.
//!
//! Every frame ends in a tail byte (start of transfer, end of transfer, toggle, 5-bit transfer
//! id). A payload of up to 7 bytes travels in one frame. A longer one is prefixed with a
//! CRC-16-CCITT (little-endian) over the data type signature's 8 little-endian bytes and then the
//! payload, and cut into 7-byte pieces whose toggle bit alternates from 0. The CRC seeded by the
//! signature is what makes a receiver with a different definition of the type reject it.
//!
//! The [`Reassembler`] keeps one session per (source node, transfer kind and data type,
//! destination, transfer id), so interleaved transfers from many nodes reassemble side by side
//! as they do on a bus with 16 battery boards. Time is a parameter (`now`, a monotonic
//! [`Duration`] from any origin the caller likes). Sessions idle for longer than the timeout are
//! dropped; their number, and every other fault, is counted in [`ReassemblyStats`]. The session
//! table is bounded so that a hostile or broken bus cannot grow memory without limit.
//!
//! Known limits: no redundant-interface deduplication (one bus), no CAN FD framing; frames
//! before the last are not required to be full (pydronecan does not require it either).

use std::collections::HashMap;
use std::time::Duration;

use crc::{CRC_16_IBM_3740, Crc};

use super::frame::{CanFrame, MAX_DATA_LEN};
use super::id::{DroneCanId, IdError, TransferKind};

/// CRC-16-CCITT as DSDL uses it: poly 0x1021, init 0xFFFF, no reflection, no final xor (the
/// catalogue calls it CRC-16/IBM-3740; check value 0x29B1, as in pydronecan's `crc16_from_bytes`).
const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// Largest transfer id (5 bits).
pub const MAX_TRANSFER_ID: u8 = 31;

/// Payload bytes per classic-CAN frame: 8 less the tail byte.
pub const FRAME_PAYLOAD: usize = MAX_DATA_LEN - 1;

/// Default timeout of a half-received transfer: libcanard's `CANARD_DEFAULT_TRANSFER_ID_TIMEOUT_USEC`
/// (2 s). Battery boards publish multi-frame BatteryInfo in well under a millisecond, so anything
/// idle this long is lost.
pub const DEFAULT_TRANSFER_TIMEOUT: Duration = Duration::from_secs(2);

/// Default bound on a reassembled payload. The largest standard DroneCAN types
/// (`uavcan.protocol.GetNodeInfo` response, file reads) are under 400 bytes.
pub const DEFAULT_MAX_PAYLOAD: usize = 1024;

/// Default bound on concurrent sessions: 128 nodes (the whole node-id space) with a few types
/// each in flight.
pub const DEFAULT_MAX_SESSIONS: usize = 512;

/// The CRC of a multi-frame transfer.
pub fn transfer_crc(data_type_signature: u64, payload: &[u8]) -> u16 {
    let mut digest = CRC16.digest();
    digest.update(&data_type_signature.to_le_bytes());
    digest.update(payload);
    digest.finalize()
}

/// The last byte of every DroneCAN frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TailByte {
    pub start_of_transfer: bool,
    pub end_of_transfer: bool,
    pub toggle: bool,
    /// 5 bits.
    pub transfer_id: u8,
}

impl TailByte {
    pub fn from_byte(b: u8) -> Self {
        Self {
            start_of_transfer: b & 0x80 != 0,
            end_of_transfer: b & 0x40 != 0,
            toggle: b & 0x20 != 0,
            transfer_id: b & 0x1F,
        }
    }

    /// The byte; a transfer id above 31 is masked to its 5 bits.
    pub fn to_byte(self) -> u8 {
        (u8::from(self.start_of_transfer) << 7)
            | (u8::from(self.end_of_transfer) << 6)
            | (u8::from(self.toggle) << 5)
            | (self.transfer_id & MAX_TRANSFER_ID)
    }
}

/// A complete, checked transfer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Transfer {
    pub id: DroneCanId,
    pub transfer_id: u8,
    /// The serialised DSDL value, without the transfer CRC.
    pub payload: Vec<u8>,
    /// When its first frame arrived (the `now` given with it).
    pub timestamp: Duration,
}

/// Why a payload could not be turned into frames.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error(transparent)]
    Id(#[from] IdError),
    #[error("transfer id {transfer_id} exceeds 31")]
    TransferIdOutOfRange { transfer_id: u8 },
    #[error("anonymous transfer of {len} bytes does not fit one frame")]
    AnonymousTooLong { len: usize },
    #[error("payload of {len} bytes exceeds {max}")]
    PayloadTooLong { len: usize, max: usize },
}

/// Cuts a payload into the frames of one transfer.
pub fn encode_transfer(
    id: &DroneCanId,
    transfer_id: u8,
    data_type_signature: u64,
    payload: &[u8],
) -> Result<Vec<CanFrame>, EncodeError> {
    let raw = id.to_raw()?;
    if transfer_id > MAX_TRANSFER_ID {
        return Err(EncodeError::TransferIdOutOfRange { transfer_id });
    }
    if payload.len() > DEFAULT_MAX_PAYLOAD {
        return Err(EncodeError::PayloadTooLong {
            len: payload.len(),
            max: DEFAULT_MAX_PAYLOAD,
        });
    }
    let single = payload.len() <= FRAME_PAYLOAD;
    if !single && matches!(id.kind, TransferKind::Anonymous { .. }) {
        return Err(EncodeError::AnonymousTooLong { len: payload.len() });
    }
    let mut stream = Vec::with_capacity(payload.len() + 2);
    if !single {
        stream.extend_from_slice(&transfer_crc(data_type_signature, payload).to_le_bytes());
    }
    stream.extend_from_slice(payload);

    let pieces = stream.len().div_ceil(FRAME_PAYLOAD).max(1);
    let mut frames = Vec::with_capacity(pieces);
    for (i, piece) in stream
        .chunks(FRAME_PAYLOAD)
        .chain(std::iter::once(&[][..]))
        .take(pieces)
        .enumerate()
    {
        let tail = TailByte {
            start_of_transfer: i == 0,
            end_of_transfer: i + 1 == pieces,
            toggle: i % 2 == 1,
            transfer_id,
        };
        let mut data = [0u8; MAX_DATA_LEN];
        data[..piece.len()].copy_from_slice(piece);
        data[piece.len()] = tail.to_byte();
        // The id was checked by to_raw and the piece is at most 7 bytes, so this cannot fail;
        // the error is still passed on rather than unwrapped.
        let frame = CanFrame::new(raw, true, &data[..=piece.len()]).map_err(|_| {
            EncodeError::PayloadTooLong {
                len: piece.len(),
                max: FRAME_PAYLOAD,
            }
        })?;
        frames.push(frame);
    }
    Ok(frames)
}

/// Whether a data type id names a message or a service (the two id spaces are separate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataTypeKind {
    Message,
    Service,
}

/// Finds the signature of a data type, for the CRC of multi-frame transfers.
pub type SignatureLookup = fn(DataTypeKind, u16) -> Option<u64>;

/// Why a frame did not complete a transfer (it may still have been accepted into a session:
/// only the error-returning path is a fault).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransferError {
    #[error("not a dronecan frame: {reason}")]
    NotDroneCan { reason: &'static str },
    #[error(transparent)]
    Id(#[from] IdError),
    #[error("frame without a tail byte")]
    Empty,
    #[error("first frame of transfer {transfer_id} has its toggle bit set")]
    StartToggle { transfer_id: u8 },
    #[error("toggle bit out of sequence in transfer {transfer_id}")]
    ToggleMismatch { transfer_id: u8 },
    #[error("frame of transfer {transfer_id} from node {source_node_id} without its start")]
    MissedStart { source_node_id: u8, transfer_id: u8 },
    #[error("transfer {transfer_id} from node {source_node_id} timed out after {idle_ms} ms idle")]
    TimedOut {
        source_node_id: u8,
        transfer_id: u8,
        idle_ms: u64,
    },
    #[error("multi-frame transfer of unknown {kind:?} data type {data_type_id}")]
    UnknownDataType {
        kind: DataTypeKind,
        data_type_id: u16,
    },
    #[error("anonymous transfer spans several frames")]
    AnonymousMultiFrame,
    #[error("transfer of {len} bytes exceeds {max}")]
    TooLong { len: usize, max: usize },
    #[error("transfer crc mismatch: expected {expected:#06x}, found {found:#06x}")]
    BadCrc { expected: u16, found: u16 },
    #[error("multi-frame transfer of {len} bytes is too short for its crc")]
    TooShortForCrc { len: usize },
}

/// Counters of what the reassembler saw; every error path increments exactly one of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReassemblyStats {
    pub frames: u64,
    pub transfers: u64,
    pub not_dronecan: u64,
    pub bad_id: u64,
    pub empty: u64,
    pub toggle_errors: u64,
    pub missed_start: u64,
    pub timed_out: u64,
    pub unknown_type: u64,
    pub anonymous_multi_frame: u64,
    pub too_long: u64,
    pub crc_errors: u64,
    /// A start frame that replaced a session in progress with the same key.
    pub restarted: u64,
    /// Sessions dropped because the table was full.
    pub evicted: u64,
}

impl ReassemblyStats {
    /// All faults together.
    pub fn errors(&self) -> u64 {
        self.not_dronecan
            + self.bad_id
            + self.empty
            + self.toggle_errors
            + self.missed_start
            + self.timed_out
            + self.unknown_type
            + self.anonymous_multi_frame
            + self.too_long
            + self.crc_errors
    }

    fn count(&mut self, e: &TransferError) {
        let c = match e {
            TransferError::NotDroneCan { .. } => &mut self.not_dronecan,
            TransferError::Id(_) => &mut self.bad_id,
            TransferError::Empty => &mut self.empty,
            TransferError::StartToggle { .. } | TransferError::ToggleMismatch { .. } => {
                &mut self.toggle_errors
            }
            TransferError::MissedStart { .. } => &mut self.missed_start,
            TransferError::TimedOut { .. } => &mut self.timed_out,
            TransferError::UnknownDataType { .. } => &mut self.unknown_type,
            TransferError::AnonymousMultiFrame => &mut self.anonymous_multi_frame,
            TransferError::TooLong { .. } => &mut self.too_long,
            TransferError::BadCrc { .. } | TransferError::TooShortForCrc { .. } => {
                &mut self.crc_errors
            }
        };
        *c += 1;
    }
}

/// Tunables of the reassembler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReassemblerConfig {
    pub transfer_timeout: Duration,
    pub max_payload: usize,
    pub max_sessions: usize,
}

impl Default for ReassemblerConfig {
    fn default() -> Self {
        Self {
            transfer_timeout: DEFAULT_TRANSFER_TIMEOUT,
            max_payload: DEFAULT_MAX_PAYLOAD,
            max_sessions: DEFAULT_MAX_SESSIONS,
        }
    }
}

/// What identifies one transfer in flight. Ordered so that eviction is deterministic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
struct SessionKey {
    source: u8,
    /// 0 message, 1 request, 2 response.
    kind: u8,
    data_type_id: u16,
    destination: u8,
    transfer_id: u8,
}

#[derive(Debug)]
struct Session {
    id: DroneCanId,
    signature: u64,
    started: Duration,
    last: Duration,
    next_toggle: bool,
    /// CRC bytes followed by the payload so far.
    buf: Vec<u8>,
}

/// Turns frames into transfers.
#[derive(Debug)]
pub struct Reassembler {
    config: ReassemblerConfig,
    signatures: SignatureLookup,
    sessions: HashMap<SessionKey, Session>,
    stats: ReassemblyStats,
}

fn data_type(kind: &TransferKind) -> (DataTypeKind, u16) {
    match *kind {
        TransferKind::Message { data_type_id } => (DataTypeKind::Message, data_type_id),
        TransferKind::Anonymous {
            data_type_id_low, ..
        } => (DataTypeKind::Message, data_type_id_low.into()),
        TransferKind::Service { data_type_id, .. } => (DataTypeKind::Service, data_type_id.into()),
    }
}

impl Reassembler {
    /// A reassembler that checks multi-frame CRCs with the signatures `signatures` knows;
    /// multi-frame transfers of other types are refused (and counted) since their CRC cannot be
    /// checked. [`super::known_signature`] knows the types this crate decodes.
    pub fn new(config: ReassemblerConfig, signatures: SignatureLookup) -> Self {
        Self {
            config,
            signatures,
            sessions: HashMap::new(),
            stats: ReassemblyStats::default(),
        }
    }

    pub fn stats(&self) -> &ReassemblyStats {
        &self.stats
    }

    /// Sessions in progress.
    pub fn sessions(&self) -> usize {
        self.sessions.len()
    }

    /// Drops sessions idle past the timeout; returns how many. Call it on a tick so abandoned
    /// transfers do not linger until the table fills.
    pub fn expire(&mut self, now: Duration) -> usize {
        let timeout = self.config.transfer_timeout;
        let before = self.sessions.len();
        self.sessions
            .retain(|_, s| now.saturating_sub(s.last) <= timeout);
        let dropped = before - self.sessions.len();
        self.stats.timed_out += dropped as u64;
        dropped
    }

    /// Feeds one frame received at `now`. `Ok(Some(_))` completes a transfer, `Ok(None)` is a
    /// frame taken into a session, `Err(_)` a fault (counted in [`Reassembler::stats`]).
    pub fn push(
        &mut self,
        frame: &CanFrame,
        now: Duration,
    ) -> Result<Option<Transfer>, TransferError> {
        self.stats.frames += 1;
        let r = self.push_inner(frame, now);
        match &r {
            Ok(Some(_)) => self.stats.transfers += 1,
            Ok(None) => {}
            Err(e) => self.stats.count(e),
        }
        r
    }

    fn push_inner(
        &mut self,
        frame: &CanFrame,
        now: Duration,
    ) -> Result<Option<Transfer>, TransferError> {
        if !frame.extended() {
            return Err(TransferError::NotDroneCan {
                reason: "standard 11-bit identifier",
            });
        }
        if frame.rtr() {
            return Err(TransferError::NotDroneCan {
                reason: "remote frame",
            });
        }
        let id = DroneCanId::from_raw(frame.id())?;
        let (tail_byte, body) = frame.data().split_last().ok_or(TransferError::Empty)?;
        let tail = TailByte::from_byte(*tail_byte);
        let transfer_id = tail.transfer_id;
        let (dt_kind, data_type_id) = data_type(&id.kind);
        let key = SessionKey {
            source: id.source_node_id,
            kind: match id.kind {
                TransferKind::Message { .. } | TransferKind::Anonymous { .. } => 0,
                TransferKind::Service { request: true, .. } => 1,
                TransferKind::Service { request: false, .. } => 2,
            },
            data_type_id,
            destination: match id.kind {
                TransferKind::Service { destination, .. } => destination,
                _ => 0,
            },
            transfer_id,
        };

        if tail.start_of_transfer {
            if tail.toggle {
                // A corrupt start frame; a session in progress under the same key is left alone.
                return Err(TransferError::StartToggle { transfer_id });
            }
            if self.sessions.remove(&key).is_some() {
                self.stats.restarted += 1;
            }
            if tail.end_of_transfer {
                return Ok(Some(Transfer {
                    id,
                    transfer_id,
                    payload: body.to_vec(),
                    timestamp: now,
                }));
            }
            if matches!(id.kind, TransferKind::Anonymous { .. }) {
                return Err(TransferError::AnonymousMultiFrame);
            }
            let signature =
                (self.signatures)(dt_kind, data_type_id).ok_or(TransferError::UnknownDataType {
                    kind: dt_kind,
                    data_type_id,
                })?;
            self.make_room(now);
            let mut buf = Vec::with_capacity(64);
            buf.extend_from_slice(body);
            self.sessions.insert(
                key,
                Session {
                    id,
                    signature,
                    started: now,
                    last: now,
                    next_toggle: true,
                    buf,
                },
            );
            return Ok(None);
        }

        let Some(session) = self.sessions.get_mut(&key) else {
            return Err(TransferError::MissedStart {
                source_node_id: id.source_node_id,
                transfer_id,
            });
        };
        let idle = now.saturating_sub(session.last);
        if idle > self.config.transfer_timeout {
            self.sessions.remove(&key);
            return Err(TransferError::TimedOut {
                source_node_id: id.source_node_id,
                transfer_id,
                idle_ms: u64::try_from(idle.as_millis()).unwrap_or(u64::MAX),
            });
        }
        if tail.toggle != session.next_toggle {
            self.sessions.remove(&key);
            return Err(TransferError::ToggleMismatch { transfer_id });
        }
        // Two CRC bytes ride in front of the payload.
        let max = self.config.max_payload.saturating_add(2);
        if session.buf.len() + body.len() > max {
            let len = session.buf.len() + body.len();
            self.sessions.remove(&key);
            return Err(TransferError::TooLong {
                len: len.saturating_sub(2),
                max: self.config.max_payload,
            });
        }
        session.buf.extend_from_slice(body);
        session.last = now;
        session.next_toggle = !session.next_toggle;
        if !tail.end_of_transfer {
            return Ok(None);
        }
        let Some(session) = self.sessions.remove(&key) else {
            return Ok(None);
        };
        let Some((crc_bytes, payload)) = session.buf.split_first_chunk::<2>() else {
            return Err(TransferError::TooShortForCrc {
                len: session.buf.len(),
            });
        };
        let found = u16::from_le_bytes(*crc_bytes);
        let expected = transfer_crc(session.signature, payload);
        if found != expected {
            return Err(TransferError::BadCrc { expected, found });
        }
        Ok(Some(Transfer {
            id: session.id,
            transfer_id,
            payload: payload.to_vec(),
            timestamp: session.started,
        }))
    }

    /// Keeps the table under its bound: first drop what has timed out, then the stalest.
    fn make_room(&mut self, now: Duration) {
        if self.sessions.len() < self.config.max_sessions {
            return;
        }
        self.expire(now);
        while self.sessions.len() >= self.config.max_sessions.max(1) {
            let Some(stalest) = self
                .sessions
                .iter()
                .min_by_key(|(k, s)| (s.last, **k))
                .map(|(k, _)| *k)
            else {
                break;
            };
            self.sessions.remove(&stalest);
            self.stats.evicted += 1;
        }
    }
}
