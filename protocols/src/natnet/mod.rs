//! NatNet, the UDP protocol with which OptiTrack Motive streams motion capture.
//!
//! Why: indoors the vehicles know where they are only through Motive, so the ground station
//! must read its stream exactly, including the timestamps that let it stamp each pose with the
//! moment the cameras exposed, not the moment the datagram arrived.
//!
//! Owns: the message header (message id, payload size), the command channel's messages (the
//! NAT_CONNECT request, SERVERINFO with its connection-info trailer, NAT_REQUEST and
//! NAT_RESPONSE, keep-alive, MODELDEF and FRAMEOFDATA requests), MODELDEF (marker sets, rigid
//! bodies, skeletons; force plates, devices, cameras and assets skipped) and FRAMEOFDATA for
//! NatNet 3.x and 4.x, and an encoder for each of them, which the Motive emulator in `sim/`
//! uses. Sans-IO: bytes in, typed values or [`NatNetError`] out.
//!
//! Version-dependent fields follow OptiTrack's own NatNetClient.py (SDK 4.1 as published as
//! `natnetsdk` 4.1.1, and the SDK 4.2+ client) and its C++ PacketClient where they disagree:
//! - 4.1 and later: every frame section count is followed by its size in bytes, a frame carries
//!   an asset section between skeletons and labeled markers, every data description is
//!   preceded by its size in bytes, and the frame suffix carries the precision (PTP) timestamp.
//!   OptiTrack's own clients disagree on the precision timestamp: the C++ PacketClient reads
//!   it from 4.1 on, which is what this module does; `natnetsdk` 4.1.1 reads it for every 4.x
//!   stream (so it would misread a 4.0 frame laid out as the C++ client reads it); the SDK
//!   4.2+ NatNetClient.py never reads it (its 4.1 branch is unreachable), nor does the PyPI
//!   `natnet` 0.3.0, which therefore takes a 4.1 frame's params from the precision seconds.
//! - 4.2 and later: a rigid body description carries an orientation after its offset.
//! - 4.0 and later: rigid body descriptions carry marker names.
//! - 3.0 and later: rigid bodies in frames no longer carry their markers, labeled markers carry
//!   a residual, the suffix carries the three high-resolution timestamps.
//!
//! Known limits: NatNet 2.x and older are refused with [`NatNetError::UnsupportedVersion`]
//! (Motive streams NatNet 3.0 and later since Motive 2.0). Element counts are checked against the
//! bytes left, and strings must be NUL-terminated inside the payload, which is stricter than
//! OptiTrack's client, which reads whatever is there. The per-section byte counts of 4.1 are
//! read but neither kept nor trusted for skipping: sections are walked field by field as
//! OptiTrack's clients do, except data descriptions of a kind this module does not know, which
//! 4.1 and later can skip by their size.

mod control;
mod encode;
mod frame;
mod modeldef;
mod reader;

pub use control::{
    CONNECT_PAYLOAD_LEN, ConnectOptions, ConnectRequest, ConnectionInfo, Response, SENDER_LEN,
    SERVER_INFO_LEN, ServerInfo,
};
pub use encode::{
    EncodeError, encode_connect, encode_frame, encode_keep_alive, encode_message_string,
    encode_model_def, encode_request, encode_request_frame, encode_request_model_def,
    encode_response, encode_server_info, encode_unrecognized_request,
};
pub use frame::{
    AnalogData, Asset, AssetMarker, AssetRigidBody, FrameOfData, FrameParams, LabeledMarker,
    MarkerSet, PrecisionTimestamp, RigidBody, Skeleton,
};
pub use modeldef::{
    MarkerSetDescription, ModelDef, RigidBodyDescription, RigidBodyMarkerDescription,
    SkeletonDescription, SkippedDescription,
};

use reader::Reader;

/// Motive's default command port (NatNet SDK samples and Motive's streaming pane).
pub const DEFAULT_COMMAND_PORT: u16 = 1510;
/// Motive's default data port (same sources).
pub const DEFAULT_DATA_PORT: u16 = 1511;
/// Motive's default multicast group (same sources).
pub const DEFAULT_MULTICAST_GROUP: std::net::Ipv4Addr = std::net::Ipv4Addr::new(239, 255, 42, 99);
/// Bytes of the header that opens every NatNet datagram: message id and payload size, both
/// `uint16` little-endian (`sPacket` in NatNetTypes.h).
pub const HEADER_LEN: usize = 4;
/// The largest payload the header's `uint16` size can announce.
pub const MAX_PAYLOAD_LEN: usize = u16::MAX as usize;

/// Message ids of NatNetTypes.h (`NAT_CONNECT` …); the ones this module decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum MessageId {
    Connect = 0,
    ServerInfo = 1,
    Request = 2,
    Response = 3,
    RequestModelDef = 4,
    ModelDef = 5,
    RequestFrameOfData = 6,
    FrameOfData = 7,
    MessageString = 8,
    Disconnect = 9,
    KeepAlive = 10,
    UnrecognizedRequest = 100,
}

impl MessageId {
    /// The id for a raw header value, or `None` for one NatNet does not define here.
    pub fn from_u16(raw: u16) -> Option<Self> {
        Some(match raw {
            0 => Self::Connect,
            1 => Self::ServerInfo,
            2 => Self::Request,
            3 => Self::Response,
            4 => Self::RequestModelDef,
            5 => Self::ModelDef,
            6 => Self::RequestFrameOfData,
            7 => Self::FrameOfData,
            8 => Self::MessageString,
            9 => Self::Disconnect,
            10 => Self::KeepAlive,
            100 => Self::UnrecognizedRequest,
            _ => return None,
        })
    }
}

/// A NatNet version `major.minor.build.revision`, as the four bytes of `sSender`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
    pub build: u8,
    pub revision: u8,
}

impl Version {
    pub const fn new(major: u8, minor: u8, build: u8, revision: u8) -> Self {
        Self {
            major,
            minor,
            build,
            revision,
        }
    }

    /// NatNet 4.1 (Motive 3.1), what the Motive emulator streams.
    pub const V4_1: Self = Self::new(4, 1, 0, 0);
    /// NatNet 3.1 (Motive 2.x), the newest 3.x.
    pub const V3_1: Self = Self::new(3, 1, 0, 0);

    pub const fn from_bytes(b: [u8; 4]) -> Self {
        Self::new(b[0], b[1], b[2], b[3])
    }

    pub const fn to_bytes(self) -> [u8; 4] {
        [self.major, self.minor, self.build, self.revision]
    }

    /// At least `major.minor`.
    pub const fn at_least(self, major: u8, minor: u8) -> bool {
        self.major > major || (self.major == major && self.minor >= minor)
    }

    /// 4.1 and later: section byte counts, assets, description sizes, precision timestamps.
    pub(crate) const fn has_sizes(self) -> bool {
        self.at_least(4, 1)
    }

    /// Frames and descriptions are decoded for 3.0 and later only.
    pub(crate) fn check_supported(self) -> Result<(), NatNetError> {
        if self.at_least(3, 0) {
            Ok(())
        } else {
            Err(NatNetError::UnsupportedVersion {
                major: self.major,
                minor: self.minor,
            })
        }
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}.{}.{}.{}",
            self.major, self.minor, self.build, self.revision
        )
    }
}

/// The four bytes that open every datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Raw message id (see [`MessageId`]).
    pub message_id: u16,
    /// Payload bytes that follow the header, as the sender declared them.
    pub payload_len: u16,
}

impl Header {
    /// Reads the header and checks that the datagram holds the payload it announces; bytes past
    /// the payload are tolerated (and ignored), as OptiTrack's clients do.
    pub fn parse(datagram: &[u8]) -> Result<(Header, &[u8]), NatNetError> {
        let mut r = Reader::new(datagram);
        let (Ok(message_id), Ok(payload_len)) = (r.u16("message id"), r.u16("payload size")) else {
            return Err(NatNetError::ShortHeader {
                len: datagram.len(),
            });
        };
        let header = Header {
            message_id,
            payload_len,
        };
        let available = r.remaining();
        let payload = r.take(usize::from(payload_len), "payload").map_err(|_| {
            NatNetError::PayloadTruncated {
                declared: usize::from(payload_len),
                available,
            }
        })?;
        Ok((header, payload))
    }

    pub fn id(&self) -> Option<MessageId> {
        MessageId::from_u16(self.message_id)
    }
}

/// One decoded datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Connect(ConnectRequest),
    ServerInfo(ServerInfo),
    /// A command string for the server (`NAT_REQUEST`), e.g. `"Bitstream,4.1"`.
    Request(String),
    Response(Response),
    RequestModelDef,
    ModelDef(ModelDef),
    RequestFrameOfData,
    FrameOfData(FrameOfData),
    MessageString(String),
    Disconnect,
    KeepAlive,
    UnrecognizedRequest,
}

/// Decodes one datagram. `version` is the stream's NatNet version (from SERVERINFO, or the one
/// the client asked for with `Bitstream`); MODELDEF and FRAMEOFDATA depend on it, the command
/// messages do not.
pub fn decode(datagram: &[u8], version: Version) -> Result<Message, NatNetError> {
    let (header, payload) = Header::parse(datagram)?;
    let id = header.id().ok_or(NatNetError::UnknownMessage {
        id: header.message_id,
    })?;
    Ok(match id {
        MessageId::Connect => Message::Connect(ConnectRequest::parse(payload)?),
        MessageId::ServerInfo => Message::ServerInfo(ServerInfo::parse(payload)?),
        MessageId::Request => Message::Request(control::parse_text(payload)),
        MessageId::Response => Message::Response(Response::parse(payload)),
        MessageId::RequestModelDef => Message::RequestModelDef,
        MessageId::ModelDef => Message::ModelDef(ModelDef::parse(payload, version)?),
        MessageId::RequestFrameOfData => Message::RequestFrameOfData,
        MessageId::FrameOfData => Message::FrameOfData(FrameOfData::parse(payload, version)?),
        MessageId::MessageString => Message::MessageString(control::parse_text(payload)),
        MessageId::Disconnect => Message::Disconnect,
        MessageId::KeepAlive => Message::KeepAlive,
        MessageId::UnrecognizedRequest => Message::UnrecognizedRequest,
    })
}

/// Why a datagram could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NatNetError {
    #[error("datagram of {len} bytes is shorter than the 4-byte natnet header")]
    ShortHeader { len: usize },
    #[error("header announces {declared} payload bytes but the datagram carries {available}")]
    PayloadTruncated { declared: usize, available: usize },
    #[error("{what} needs {needed} bytes at payload offset {offset} but {available} remain")]
    Truncated {
        what: &'static str,
        offset: usize,
        needed: usize,
        available: usize,
    },
    #[error("{what} at payload offset {offset} is negative ({count})")]
    NegativeCount {
        what: &'static str,
        offset: usize,
        count: i32,
    },
    #[error("string {what} at payload offset {offset} has no terminating nul")]
    UnterminatedString { what: &'static str, offset: usize },
    #[error("unknown natnet message id {id}")]
    UnknownMessage { id: u16 },
    #[error("natnet {major}.{minor} is not supported (3.0 and later are)")]
    UnsupportedVersion { major: u8, minor: u8 },
    #[error(
        "data description of unknown type {kind} at payload offset {offset} cannot be skipped before natnet 4.1"
    )]
    UnknownDescription { kind: i32, offset: usize },
    #[error(
        "data description of type {kind} at payload offset {offset} declares a negative size ({size})"
    )]
    NegativeDescriptionSize { kind: i32, offset: usize, size: i32 },
}
