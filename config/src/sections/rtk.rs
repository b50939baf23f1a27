//! `[rtk]`: the RTK correction relay — where the base station's RTCM3 stream comes from and how
//! it is relayed to the vehicle.
//!
//! The section is optional: without it no relay runs. `source` is required; everything else has
//! the defaults below, each saying where its value comes from.
//!
//! Sources, as one string each:
//! - `serial:PATH:BAUD`: a base receiver (u-blox in base mode) on a serial port;
//! - `tcp:HOST:PORT`: a TCP server that streams RTCM (str2str `tcpsvr`, a receiver's port);
//! - `tcpin:IP:PORT`: listen, and relay whatever one connected client sends;
//! - `ntrip:HOST:PORT/MOUNTPOINT`: an NTRIP caster, with `user`/`password` and `ntrip_version`;
//! - `file:PATH`: replay a recorded RTCM3 file, paced at `replay_frames_per_s`.
//!
//! Known limits: NTRIP over TLS is not supported (casters on port 443 need a TLS proxy).

use std::fmt;
use std::net::SocketAddr;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::address::{Protocol, Resource};
use crate::check::Scope;

/// NTRIP 2.0 by default: every current caster (SNIP, BKG, RTK2go, Emlid) speaks it, and it has
/// a proper HTTP status for refusals.
pub const DEFAULT_NTRIP_VERSION: u8 = 2;
/// A GGA upstream every 10 s: what VRS casters ask for (RTCM 10410.1 recommends no faster than
/// every 5 s; u-center and RTKLIB default to 10 s).
pub const DEFAULT_GGA_INTERVAL_S: u32 = 10;
/// 5 s without a correction counts as "corrections stopped": a 1 Hz base has missed four epochs,
/// and PX4's RTK fixed solution decays to float after a few seconds without data.
pub const DEFAULT_STALE_AFTER_MS: u64 = 5000;
/// First reconnect wait 0.5 s, doubling to at most 30 s: quick after a blip, polite to a caster
/// that is down (NTRIP casters ban clients that reconnect in a tight loop).
pub const DEFAULT_RECONNECT_INITIAL_MS: u64 = 500;
pub const DEFAULT_RECONNECT_MAX_MS: u64 = 30_000;
/// File replay at 5 frames per second: one epoch of 1005 + four MSM per second.
pub const DEFAULT_REPLAY_FRAMES_PER_S: f64 = 5.0;

/// Where the RTCM3 bytes come from.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum RtkSource {
    Serial {
        path: String,
        baud: u32,
    },
    TcpClient {
        host: String,
        port: u16,
    },
    TcpServer(SocketAddr),
    Ntrip {
        host: String,
        port: u16,
        mountpoint: String,
    },
    File(String),
}

/// Why a string is not an RTK source.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtkSourceError {
    #[error("`{text}` has no scheme, expected `serial:`, `tcp:`, `tcpin:`, `ntrip:` or `file:`")]
    MissingScheme { text: String },
    #[error("unknown scheme `{scheme}`, expected `serial`, `tcp`, `tcpin`, `ntrip` or `file`")]
    UnknownScheme { scheme: String },
    #[error("the {what} is empty")]
    Empty { what: &'static str },
    #[error("`{text}` is not HOST:PORT with a port of 1..=65535")]
    BadHostPort { text: String },
    #[error("`{text}` is not IP:PORT")]
    BadSocketAddr { text: String },
    #[error("`{baud}` is not a baud rate (a positive integer)")]
    BadBaud { baud: String },
    #[error("`{text}` has no `/MOUNTPOINT` after HOST:PORT")]
    MissingMountpoint { text: String },
}

fn host_port(text: &str) -> Result<(String, u16), RtkSourceError> {
    let bad = || RtkSourceError::BadHostPort {
        text: text.to_owned(),
    };
    let (host, port) = text.rsplit_once(':').ok_or_else(bad)?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let port: u16 = port.parse().map_err(|_| bad())?;
    if host.is_empty() || port == 0 {
        return Err(bad());
    }
    Ok((host.to_owned(), port))
}

impl FromStr for RtkSource {
    type Err = RtkSourceError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let Some((scheme, rest)) = text.split_once(':') else {
            return Err(RtkSourceError::MissingScheme {
                text: text.to_owned(),
            });
        };
        match scheme {
            "serial" => {
                let (path, baud) =
                    rest.rsplit_once(':')
                        .ok_or_else(|| RtkSourceError::BadBaud {
                            baud: String::new(),
                        })?;
                if path.is_empty() {
                    return Err(RtkSourceError::Empty {
                        what: "serial device path",
                    });
                }
                match baud.parse::<u32>() {
                    Ok(b) if b > 0 => Ok(RtkSource::Serial {
                        path: path.to_owned(),
                        baud: b,
                    }),
                    _ => Err(RtkSourceError::BadBaud {
                        baud: baud.to_owned(),
                    }),
                }
            }
            "tcp" => {
                let (host, port) = host_port(rest)?;
                Ok(RtkSource::TcpClient { host, port })
            }
            "tcpin" => rest
                .parse::<SocketAddr>()
                .map(RtkSource::TcpServer)
                .map_err(|_| RtkSourceError::BadSocketAddr {
                    text: rest.to_owned(),
                }),
            "ntrip" => {
                let rest = rest.trim_start_matches("//");
                let Some((hp, mount)) = rest.split_once('/') else {
                    return Err(RtkSourceError::MissingMountpoint {
                        text: rest.to_owned(),
                    });
                };
                if mount.is_empty() {
                    return Err(RtkSourceError::MissingMountpoint {
                        text: rest.to_owned(),
                    });
                }
                let (host, port) = host_port(hp)?;
                Ok(RtkSource::Ntrip {
                    host,
                    port,
                    mountpoint: mount.to_owned(),
                })
            }
            "file" => {
                if rest.is_empty() {
                    return Err(RtkSourceError::Empty { what: "file path" });
                }
                Ok(RtkSource::File(rest.to_owned()))
            }
            other => Err(RtkSourceError::UnknownScheme {
                scheme: other.to_owned(),
            }),
        }
    }
}

impl fmt::Display for RtkSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let host = |h: &str| {
            if h.contains(':') {
                format!("[{h}]")
            } else {
                h.to_owned()
            }
        };
        match self {
            RtkSource::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
            RtkSource::TcpClient { host: h, port } => write!(f, "tcp:{}:{port}", host(h)),
            RtkSource::TcpServer(addr) => write!(f, "tcpin:{addr}"),
            RtkSource::Ntrip {
                host: h,
                port,
                mountpoint,
            } => write!(f, "ntrip:{}:{port}/{mountpoint}", host(h)),
            RtkSource::File(path) => write!(f, "file:{path}"),
        }
    }
}

impl RtkSource {
    /// What this source holds exclusively: a serial device or a listening TCP port.
    pub fn resources(&self) -> Vec<Resource> {
        match self {
            RtkSource::Serial { path, .. } => vec![Resource::SerialDevice(path.clone())],
            RtkSource::TcpServer(addr) => vec![Resource::Port {
                protocol: Protocol::Tcp,
                addr: *addr,
            }],
            _ => Vec::new(),
        }
    }
}

impl Serialize for RtkSource {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for RtkSource {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(|e: RtkSourceError| {
            serde::de::Error::custom(format!("invalid rtk source: {e}"))
        })
    }
}

/// `[rtk]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtkConfig {
    /// Where the corrections come from (see the module doc for the schemes).
    pub source: RtkSource,
    /// NTRIP revision for an `ntrip:` source: 1 or 2.
    #[serde(default = "default_ntrip_version")]
    pub ntrip_version: u8,
    /// NTRIP user name (basic authentication); none sends no credentials.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub user: Option<String>,
    /// NTRIP password.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub password: Option<String>,
    /// Seconds between GGA sentences sent upstream to an NTRIP caster from the vehicle's
    /// GPS_RAW_INT position (VRS casters need them); 0 sends none.
    #[serde(default = "default_gga_interval_s")]
    pub gga_interval_s: u32,
    /// RTCM message numbers relayed; empty relays every message.
    #[serde(default)]
    pub allow_message_types: Vec<u16>,
    /// Without a relayed correction for this long, a "corrections stopped" event is published.
    #[serde(default = "default_stale_after_ms")]
    pub stale_after_ms: u64,
    /// First wait before reconnecting a failed source.
    #[serde(default = "default_reconnect_initial_ms")]
    pub reconnect_initial_ms: u64,
    /// The longest wait between reconnects (the wait doubles up to it).
    #[serde(default = "default_reconnect_max_ms")]
    pub reconnect_max_ms: u64,
    /// Pace of a `file:` replay.
    #[serde(default = "default_replay_frames_per_s")]
    pub replay_frames_per_s: f64,
}

fn default_ntrip_version() -> u8 {
    DEFAULT_NTRIP_VERSION
}
fn default_gga_interval_s() -> u32 {
    DEFAULT_GGA_INTERVAL_S
}
fn default_stale_after_ms() -> u64 {
    DEFAULT_STALE_AFTER_MS
}
fn default_reconnect_initial_ms() -> u64 {
    DEFAULT_RECONNECT_INITIAL_MS
}
fn default_reconnect_max_ms() -> u64 {
    DEFAULT_RECONNECT_MAX_MS
}
fn default_replay_frames_per_s() -> f64 {
    DEFAULT_REPLAY_FRAMES_PER_S
}

impl RtkConfig {
    /// A section with `source` and every default.
    pub fn new(source: RtkSource) -> Self {
        Self {
            source,
            ntrip_version: DEFAULT_NTRIP_VERSION,
            user: None,
            password: None,
            gga_interval_s: DEFAULT_GGA_INTERVAL_S,
            allow_message_types: Vec::new(),
            stale_after_ms: DEFAULT_STALE_AFTER_MS,
            reconnect_initial_ms: DEFAULT_RECONNECT_INITIAL_MS,
            reconnect_max_ms: DEFAULT_RECONNECT_MAX_MS,
            replay_frames_per_s: DEFAULT_REPLAY_FRAMES_PER_S,
        }
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        scope.range("ntrip_version", self.ntrip_version, 1..=2);
        // GGA faster than 1 Hz is pointless (the vehicle reports GPS at 5-10 Hz, the caster
        // recomputes a VRS every few seconds); an hour is the practical upper end.
        scope.range("gga_interval_s", self.gga_interval_s, 0..=3600);
        for (i, &n) in self.allow_message_types.iter().enumerate() {
            // Message numbers are 12 bits (DF002).
            scope.range(&format!("allow_message_types[{i}]"), n, 1..=4095);
        }
        scope.range("stale_after_ms", self.stale_after_ms, 100..=600_000);
        scope.range(
            "reconnect_initial_ms",
            self.reconnect_initial_ms,
            10..=60_000,
        );
        scope.range("reconnect_max_ms", self.reconnect_max_ms, 10..=600_000);
        if self.reconnect_max_ms < self.reconnect_initial_ms {
            scope.fail(
                "reconnect_max_ms",
                format!(
                    "{} is below reconnect_initial_ms ({})",
                    self.reconnect_max_ms, self.reconnect_initial_ms
                ),
            );
        }
        scope.range(
            "replay_frames_per_s",
            self.replay_frames_per_s,
            0.1..=10_000.0,
        );
        if self.password.is_some() && self.user.is_none() {
            scope.fail("password", "a password needs a user");
        }
        if let Some(user) = &self.user
            && user.contains(':')
        {
            scope.fail("user", "a user name cannot contain `:` (RFC 7617)");
        }
        let ntrip = matches!(self.source, RtkSource::Ntrip { .. });
        if !ntrip && (self.user.is_some() || self.password.is_some()) {
            scope.fail("user", "credentials are only used by an `ntrip:` source");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scheme_parses_and_prints_back() {
        for text in [
            "serial:/dev/ttyACM0:115200",
            "tcp:127.0.0.1:5000",
            "tcp:base.local:2101",
            "tcpin:0.0.0.0:5000",
            "ntrip:caster.local:2101/MOUNT",
            "file:/var/log/base.rtcm3",
        ] {
            let s: RtkSource = text.parse().unwrap();
            assert_eq!(s.to_string(), text);
        }
    }

    #[test]
    fn malformed_sources_are_refused_with_the_reason() {
        assert!(matches!(
            "ntrip:host:2101".parse::<RtkSource>(),
            Err(RtkSourceError::MissingMountpoint { .. })
        ));
        assert!(matches!(
            "tcp:host:0".parse::<RtkSource>(),
            Err(RtkSourceError::BadHostPort { .. })
        ));
        assert!(matches!(
            "serial:/dev/ttyS0:fast".parse::<RtkSource>(),
            Err(RtkSourceError::BadBaud { .. })
        ));
        assert!(matches!(
            "udp:1.2.3.4:5".parse::<RtkSource>(),
            Err(RtkSourceError::UnknownScheme { .. })
        ));
    }
}
