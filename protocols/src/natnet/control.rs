//! The command channel: NAT_CONNECT, SERVERINFO, NAT_REQUEST / NAT_RESPONSE texts.
//!
//! Layouts are the packed structs of NatNetTypes.h (`#pragma pack(1)`): `sSender` is a 256-byte
//! NUL-padded name and two 4-byte versions; `sSender_Server` appends the connection info that
//! NatNet 3.0+ servers send (clock frequency, data port, multicast flag and group).

use std::net::Ipv4Addr;

use super::reader::Reader;
use super::{NatNetError, Version};

/// Bytes of the name field of `sSender` (`MAX_NAMELENGTH` in NatNetTypes.h).
pub(crate) const NAME_LEN: usize = 256;
/// Bytes of `sSender`: name and two versions.
pub const SENDER_LEN: usize = NAME_LEN + 4 + 4;
/// Bytes of a SERVERINFO payload with the connection-info trailer (packed `sSender_Server`:
/// `sSender`, `uint64` clock, `uint16` port, `bool` multicast, 4-byte group).
pub const SERVER_INFO_LEN: usize = SENDER_LEN + 8 + 2 + 1 + 4;
/// Bytes of the NAT_CONNECT payload that OptiTrack's NatNetClient.py sends: `sSender`, the
/// connection options (`bool` subscribed-data-only, 4-byte requested bitstream version), one
/// pad byte to its 270-byte buffer, and the NUL its `send_request` appends to every message.
pub const CONNECT_PAYLOAD_LEN: usize = 271;
/// Offset of the connection options inside the NAT_CONNECT payload.
pub(crate) const CONNECT_OPTIONS_AT: usize = SENDER_LEN;

/// What a client says when it connects.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConnectRequest {
    /// The client's name; OptiTrack's Python clients send `"Ping"`.
    pub client_name: String,
    /// Client application and NatNet versions, when the client sent a full `sSender`.
    pub client_versions: Option<(Version, Version)>,
    /// The connection options of NatNet 4.x clients, when present.
    pub options: Option<ConnectOptions>,
}

/// Connection options that follow `sSender` in a NatNet 4.x NAT_CONNECT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectOptions {
    /// Ask the server to stream only the assets the client subscribed to.
    pub subscribed_data_only: bool,
    /// The bitstream version the client wants (NatNetClient.py asks for 4.1 or 4.2).
    pub bitstream_version: Version,
}

impl ConnectRequest {
    /// A NatNet 4.x connect as NatNetClient.py sends it: name `"Ping"`, zero versions, the
    /// requested bitstream version.
    pub fn ping(bitstream_version: Version) -> Self {
        Self {
            client_name: "Ping".to_owned(),
            client_versions: Some((Version::default(), Version::default())),
            options: Some(ConnectOptions {
                subscribed_data_only: false,
                bitstream_version,
            }),
        }
    }

    /// Accepts the short form (`"Ping\0"`, as the `natnet` package sends) and the full one.
    pub(crate) fn parse(payload: &[u8]) -> Result<Self, NatNetError> {
        let name_field = payload.get(..NAME_LEN).unwrap_or(payload);
        let client_name = text_until_nul(name_field);
        let mut r = Reader::new(payload);
        let client_versions = if payload.len() >= SENDER_LEN {
            r.skip(NAME_LEN, "client name")?;
            let app = Version::from_bytes(r.array("client version")?);
            let natnet = Version::from_bytes(r.array("client natnet version")?);
            Some((app, natnet))
        } else {
            None
        };
        let options = if client_versions.is_some() && r.remaining() >= 5 {
            let subscribed_data_only = r.u8("subscribed-data-only flag")? != 0;
            let bitstream_version = Version::from_bytes(r.array("bitstream version")?);
            Some(ConnectOptions {
                subscribed_data_only,
                bitstream_version,
            })
        } else {
            None
        };
        Ok(Self {
            client_name,
            client_versions,
            options,
        })
    }
}

/// What the server answers to NAT_CONNECT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    /// The streaming application, e.g. `"Motive"`.
    pub app_name: String,
    pub app_version: Version,
    /// The NatNet version of the stream the server sends.
    pub natnet_version: Version,
    /// Clock and connection info; NatNet 3.0+ servers send it, older ones stop after `sSender`.
    pub connection: Option<ConnectionInfo>,
}

/// The connection-info trailer of SERVERINFO (`sSender_Server` after `Common`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionInfo {
    /// Ticks per second of the server's high-resolution clock, in which the frame timestamps
    /// (mid-exposure, data received, transmit) are counted (QueryPerformanceFrequency on the
    /// Motive host, typically 10 MHz on Windows 10).
    pub clock_frequency_hz: u64,
    /// The data port the server streams frames to.
    pub data_port: u16,
    /// Whether the server streams in multicast; unicast otherwise.
    pub multicast: bool,
    /// The multicast group of the data stream.
    pub multicast_group: Ipv4Addr,
}

impl ServerInfo {
    pub(crate) fn parse(payload: &[u8]) -> Result<Self, NatNetError> {
        let mut r = Reader::new(payload);
        let name = r.take(NAME_LEN, "server name")?;
        let app_name = text_until_nul(name);
        let app_version = Version::from_bytes(r.array("server version")?);
        let natnet_version = Version::from_bytes(r.array("server natnet version")?);
        // Nothing after sSender is a pre-3.0 server; a partial trailer is a cut datagram.
        let connection = if r.remaining() > 0 {
            let clock_frequency_hz = r.u64("clock frequency")?;
            let data_port = r.u16("data port")?;
            let multicast = r.u8("multicast flag")? != 0;
            let multicast_group = Ipv4Addr::from(r.array::<4>("multicast group")?);
            Some(ConnectionInfo {
                clock_frequency_hz,
                data_port,
                multicast,
                multicast_group,
            })
        } else {
            None
        };
        Ok(Self {
            app_name,
            app_version,
            natnet_version,
            connection,
        })
    }
}

/// The server's answer to a NAT_REQUEST command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Response {
    /// A 4-byte payload is a result code (0 is success), as NatNetClient.py reads it.
    Code(i32),
    /// Anything else is a NUL-terminated text, e.g. `"Bitstream,4.1"`.
    Text(String),
}

impl Response {
    pub(crate) fn parse(payload: &[u8]) -> Self {
        match <[u8; 4]>::try_from(payload) {
            Ok(code) => Self::Code(i32::from_le_bytes(code)),
            Err(_) => Self::Text(parse_text(payload)),
        }
    }

    /// The version a `"Bitstream,M.m[.b.r]"` reply names, as NatNetClient.py decodes it.
    pub fn bitstream_version(&self) -> Option<Version> {
        let Self::Text(text) = self else { return None };
        let rest = text.strip_prefix("Bitstream,")?;
        let mut parts = [0u8; 4];
        let mut n = 0;
        for (slot, part) in parts.iter_mut().zip(rest.split('.')) {
            *slot = part.trim().parse().ok()?;
            n += 1;
        }
        (n >= 2).then(|| Version::from_bytes(parts))
    }
}

/// Text up to the first NUL (or the end), UTF-8 with invalid sequences replaced.
pub(crate) fn parse_text(payload: &[u8]) -> String {
    text_until_nul(payload)
}

fn text_until_nul(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(bytes.get(..end).unwrap_or_default()).into_owned()
}
