//! MAVLink link addresses as the config spells them, and the exclusive resources they claim.
//!
//! The string form is the one rust-mavlink's `connect` and mavlink-router use
//! (`udpin:0.0.0.0:14550`, `udpout:127.0.0.1:14550`, `tcpin:0.0.0.0:5760`, `tcpout:host:5760`,
//! `serial:/dev/ttyUSB0:921600`), so an operator can paste the same string anywhere. Parsing is
//! strict (lowercase scheme, a port or baud rate that fits, no empty host or path) and `Display`
//! gives the parsed string back, so a resolved config prints what was written.
//!
//! [`MavAddress::resources`] lists what an address holds exclusively on this machine: a local
//! port for the listening kinds (`udpin`, `tcpin`), the device for `serial`. The connecting kinds
//! (`udpout`, `tcpout`) bind an ephemeral port and claim nothing.
//!
//! Known limits: serial devices are compared by the path as written (no I/O here, so a symlink
//! such as `/dev/serial/by-id/...` and the `/dev/ttyUSB0` it points to are not seen as one);
//! `udpout`/`udpin`/`tcpin` take numeric IP addresses, only `tcpout` takes a host name.

use std::fmt;
use std::net::{IpAddr, SocketAddr};
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Where a MAVLink link goes: one of the five kinds of connection string.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum MavAddress {
    /// Listen for UDP datagrams on a local address; reply to whoever sent last.
    UdpIn(SocketAddr),
    /// Send UDP datagrams to a remote address from an ephemeral local port.
    UdpOut(SocketAddr),
    /// Listen for one TCP connection on a local address.
    TcpIn(SocketAddr),
    /// Connect over TCP to a remote host (name or IP) and port.
    TcpOut(String, u16),
    /// A serial device at a baud rate.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        path: String,
        /// Baud rate, e.g. 921600 (PX4's default on TELEM2 for a companion link).
        baud: u32,
    },
}

/// Why a string is not a MAVLink address.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AddressError {
    #[error(
        "`{text}` has no scheme, expected `udpin:`, `udpout:`, `tcpin:`, `tcpout:` or `serial:`"
    )]
    MissingScheme { text: String },
    #[error("unknown scheme `{scheme}`, expected `udpin`, `udpout`, `tcpin`, `tcpout` or `serial`")]
    UnknownScheme { scheme: String },
    #[error("`{rest}` is not an ip:port socket address (write IPv6 as [::1]:14550)")]
    BadSocketAddr { rest: String },
    #[error("`{rest}` has no `:port` after the host")]
    MissingPort { rest: String },
    #[error("`{port}` is not a port number (0..=65535)")]
    BadPort { port: String },
    #[error("the host before `:{port}` is empty")]
    EmptyHost { port: u16 },
    #[error("port 0 is not a destination: `{scheme}` must name the port to connect to")]
    ZeroDestinationPort { scheme: &'static str },
    #[error("`{rest}` has no `:baud` after the device path")]
    MissingBaud { rest: String },
    #[error("`{baud}` is not a baud rate (a positive integer)")]
    BadBaud { baud: String },
    #[error("the serial device path is empty")]
    EmptyDevice,
}

impl MavAddress {
    /// The scheme word of this address (`udpin`, `udpout`, `tcpin`, `tcpout` or `serial`).
    pub fn scheme(&self) -> &'static str {
        match self {
            MavAddress::UdpIn(_) => "udpin",
            MavAddress::UdpOut(_) => "udpout",
            MavAddress::TcpIn(_) => "tcpin",
            MavAddress::TcpOut(..) => "tcpout",
            MavAddress::Serial { .. } => "serial",
        }
    }

    /// What this address holds exclusively while its link is open.
    pub fn resources(&self) -> Vec<Resource> {
        match self {
            MavAddress::UdpIn(addr) => vec![Resource::Port {
                protocol: Protocol::Udp,
                addr: *addr,
            }],
            MavAddress::TcpIn(addr) => vec![Resource::Port {
                protocol: Protocol::Tcp,
                addr: *addr,
            }],
            MavAddress::UdpOut(_) | MavAddress::TcpOut(..) => Vec::new(),
            MavAddress::Serial { path, .. } => vec![Resource::SerialDevice(path.clone())],
        }
    }
}

impl FromStr for MavAddress {
    type Err = AddressError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let Some((scheme, rest)) = text.split_once(':') else {
            return Err(AddressError::MissingScheme {
                text: text.to_owned(),
            });
        };
        match scheme {
            "udpin" => Ok(MavAddress::UdpIn(socket_addr(rest)?)),
            "udpout" => Ok(MavAddress::UdpOut(destination(
                socket_addr(rest)?,
                "udpout",
            )?)),
            "tcpin" => Ok(MavAddress::TcpIn(socket_addr(rest)?)),
            "tcpout" => {
                let (host, port) = host_port(rest)?;
                if port == 0 {
                    return Err(AddressError::ZeroDestinationPort { scheme: "tcpout" });
                }
                Ok(MavAddress::TcpOut(host, port))
            }
            "serial" => {
                let (path, baud) =
                    rest.rsplit_once(':')
                        .ok_or_else(|| AddressError::MissingBaud {
                            rest: rest.to_owned(),
                        })?;
                if path.is_empty() {
                    return Err(AddressError::EmptyDevice);
                }
                let baud = match baud.parse::<u32>() {
                    Ok(b) if b > 0 => b,
                    _ => {
                        return Err(AddressError::BadBaud {
                            baud: baud.to_owned(),
                        });
                    }
                };
                Ok(MavAddress::Serial {
                    path: path.to_owned(),
                    baud,
                })
            }
            other => Err(AddressError::UnknownScheme {
                scheme: other.to_owned(),
            }),
        }
    }
}

fn socket_addr(rest: &str) -> Result<SocketAddr, AddressError> {
    rest.parse().map_err(|_| AddressError::BadSocketAddr {
        rest: rest.to_owned(),
    })
}

fn destination(addr: SocketAddr, scheme: &'static str) -> Result<SocketAddr, AddressError> {
    if addr.port() == 0 {
        Err(AddressError::ZeroDestinationPort { scheme })
    } else {
        Ok(addr)
    }
}

/// Splits `host:port`, where the host may be a bracketed IPv6 literal (`[::1]:5760`). The
/// brackets are not part of the stored host.
fn host_port(rest: &str) -> Result<(String, u16), AddressError> {
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| AddressError::MissingPort {
            rest: rest.to_owned(),
        })?;
    let port: u16 = port.parse().map_err(|_| AddressError::BadPort {
        port: port.to_owned(),
    })?;
    let host = match host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        Some(inner) => inner,
        None => host,
    };
    if host.is_empty() {
        return Err(AddressError::EmptyHost { port });
    }
    Ok((host.to_owned(), port))
}

impl fmt::Display for MavAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MavAddress::UdpIn(a) => write!(f, "udpin:{a}"),
            MavAddress::UdpOut(a) => write!(f, "udpout:{a}"),
            MavAddress::TcpIn(a) => write!(f, "tcpin:{a}"),
            // A host with a colon can only be an IPv6 literal: bracket it again.
            MavAddress::TcpOut(host, port) if host.contains(':') => {
                write!(f, "tcpout:[{host}]:{port}")
            }
            MavAddress::TcpOut(host, port) => write!(f, "tcpout:{host}:{port}"),
            MavAddress::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

impl Serialize for MavAddress {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for MavAddress {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse()
            .map_err(|e: AddressError| serde::de::Error::custom(format!("invalid address: {e}")))
    }
}

/// The transport a claimed port belongs to: a UDP and a TCP socket may share a port number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Protocol {
    Udp,
    Tcp,
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Protocol::Udp => "udp",
            Protocol::Tcp => "tcp",
        })
    }
}

/// Something on this machine that only one actor may hold at a time.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Resource {
    /// A local port bound on an address; port 0 asks the OS for any free port.
    Port {
        protocol: Protocol,
        addr: SocketAddr,
    },
    /// A serial device, by path as written.
    SerialDevice(String),
}

impl Resource {
    /// Whether holding `self` keeps `other` from being held. Port 0 never conflicts (the OS
    /// picks a fresh port). Two ports on one protocol and number conflict when their addresses
    /// overlap: the same IP, or either one the unspecified address of the same family, or an
    /// unspecified IPv6 address against any IPv4 one (Linux binds `[::]` dual-stack unless
    /// `IPV6_V6ONLY` is set, and we cannot know whether the socket will set it, so we refuse).
    pub fn conflicts_with(&self, other: &Resource) -> bool {
        match (self, other) {
            (
                Resource::Port {
                    protocol: pa,
                    addr: a,
                },
                Resource::Port {
                    protocol: pb,
                    addr: b,
                },
            ) => pa == pb && a.port() != 0 && a.port() == b.port() && ips_overlap(a.ip(), b.ip()),
            (Resource::SerialDevice(a), Resource::SerialDevice(b)) => a == b,
            _ => false,
        }
    }
}

fn ips_overlap(a: IpAddr, b: IpAddr) -> bool {
    if a == b {
        return true;
    }
    match (a, b) {
        (IpAddr::V4(x), IpAddr::V4(y)) => x.is_unspecified() || y.is_unspecified(),
        (IpAddr::V6(x), IpAddr::V6(y)) => x.is_unspecified() || y.is_unspecified(),
        (IpAddr::V6(x), IpAddr::V4(_)) | (IpAddr::V4(_), IpAddr::V6(x)) => x.is_unspecified(),
    }
}

impl fmt::Display for Resource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Resource::Port { protocol, addr } => write!(f, "{protocol} port {addr}"),
            Resource::SerialDevice(path) => write!(f, "serial device {path}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(s: &str) -> MavAddress {
        s.parse().unwrap()
    }

    #[test]
    fn every_scheme_parses_and_prints_back_the_same_string() {
        for text in [
            "udpin:0.0.0.0:14550",
            "udpout:127.0.0.1:14550",
            "tcpin:0.0.0.0:5760",
            "tcpout:localhost:5760",
            "tcpout:10.0.0.2:5760",
            "tcpout:[::1]:5760",
            "udpin:[::]:14550",
            "serial:/dev/ttyUSB0:921600",
            "serial:COM3:57600",
        ] {
            assert_eq!(
                addr(text).to_string(),
                text,
                "display must give back {text}"
            );
        }
    }

    #[test]
    fn parsed_addresses_carry_their_parts() {
        assert_eq!(
            addr("udpin:0.0.0.0:14550"),
            MavAddress::UdpIn("0.0.0.0:14550".parse().unwrap())
        );
        assert_eq!(
            addr("tcpout:[::1]:5760"),
            MavAddress::TcpOut("::1".into(), 5760)
        );
        assert_eq!(
            addr("serial:/dev/serial/by-id/usb-PX4:fmu:57600"),
            MavAddress::Serial {
                path: "/dev/serial/by-id/usb-PX4:fmu".into(),
                baud: 57600
            },
            "the baud rate is after the last colon, so a path may contain colons"
        );
    }

    #[test]
    fn malformed_addresses_are_refused_with_the_reason() {
        let cases: &[(&str, AddressError)] = &[
            (
                "14550",
                AddressError::MissingScheme {
                    text: "14550".into(),
                },
            ),
            (
                "UDPIN:0.0.0.0:1",
                AddressError::UnknownScheme {
                    scheme: "UDPIN".into(),
                },
            ),
            (
                "udp:0.0.0.0:1",
                AddressError::UnknownScheme {
                    scheme: "udp".into(),
                },
            ),
            (
                "udpin:0.0.0.0",
                AddressError::BadSocketAddr {
                    rest: "0.0.0.0".into(),
                },
            ),
            (
                "udpin:0.0.0.0:70000",
                AddressError::BadSocketAddr {
                    rest: "0.0.0.0:70000".into(),
                },
            ),
            (
                "udpout:localhost:14550",
                AddressError::BadSocketAddr {
                    rest: "localhost:14550".into(),
                },
            ),
            (
                "udpout:127.0.0.1:0",
                AddressError::ZeroDestinationPort { scheme: "udpout" },
            ),
            (
                "tcpout:host",
                AddressError::MissingPort {
                    rest: "host".into(),
                },
            ),
            ("tcpout:host:x", AddressError::BadPort { port: "x".into() }),
            ("tcpout::5760", AddressError::EmptyHost { port: 5760 }),
            (
                "tcpout:host:0",
                AddressError::ZeroDestinationPort { scheme: "tcpout" },
            ),
            (
                "serial:/dev/ttyUSB0",
                AddressError::MissingBaud {
                    rest: "/dev/ttyUSB0".into(),
                },
            ),
            (
                "serial:/dev/ttyUSB0:fast",
                AddressError::BadBaud {
                    baud: "fast".into(),
                },
            ),
            (
                "serial:ttyUSB0",
                AddressError::MissingBaud {
                    rest: "ttyUSB0".into(),
                },
            ),
            (
                "serial:/dev/ttyUSB0:0",
                AddressError::BadBaud { baud: "0".into() },
            ),
            (":921600", AddressError::UnknownScheme { scheme: "".into() }),
            ("serial::921600", AddressError::EmptyDevice),
        ];
        for (text, expected) in cases {
            assert_eq!(
                text.parse::<MavAddress>().as_ref(),
                Err(expected),
                "parsing {text}"
            );
        }
    }

    #[test]
    fn listening_addresses_claim_a_port_and_connecting_ones_claim_nothing() {
        assert_eq!(
            addr("udpin:0.0.0.0:14550").resources(),
            vec![Resource::Port {
                protocol: Protocol::Udp,
                addr: "0.0.0.0:14550".parse().unwrap()
            }]
        );
        assert_eq!(
            addr("tcpin:127.0.0.1:5760").resources(),
            vec![Resource::Port {
                protocol: Protocol::Tcp,
                addr: "127.0.0.1:5760".parse().unwrap()
            }]
        );
        assert!(addr("udpout:127.0.0.1:14550").resources().is_empty());
        assert!(addr("tcpout:host:5760").resources().is_empty());
        assert_eq!(
            addr("serial:/dev/ttyACM0:115200").resources(),
            vec![Resource::SerialDevice("/dev/ttyACM0".into())]
        );
    }

    fn conflict(a: &str, b: &str) -> bool {
        let ra = addr(a).resources();
        let rb = addr(b).resources();
        let forward = ra.iter().any(|x| rb.iter().any(|y| x.conflicts_with(y)));
        let backward = rb.iter().any(|y| ra.iter().any(|x| y.conflicts_with(x)));
        assert_eq!(
            forward, backward,
            "conflict must be symmetric for {a} / {b}"
        );
        forward
    }

    #[test]
    fn overlapping_listeners_on_one_port_and_protocol_conflict() {
        assert!(conflict("udpin:0.0.0.0:14550", "udpin:0.0.0.0:14550"));
        assert!(conflict("udpin:0.0.0.0:14550", "udpin:127.0.0.1:14550"));
        assert!(conflict("udpin:127.0.0.1:14550", "udpin:127.0.0.1:14550"));
        assert!(conflict("udpin:[::]:14550", "udpin:127.0.0.1:14550"));
        assert!(conflict("tcpin:0.0.0.0:5760", "tcpin:0.0.0.0:5760"));
        assert!(conflict(
            "serial:/dev/ttyUSB0:921600",
            "serial:/dev/ttyUSB0:57600"
        ));
    }

    #[test]
    fn distinct_ports_protocols_addresses_devices_and_port_zero_do_not_conflict() {
        assert!(!conflict("udpin:0.0.0.0:14550", "udpin:0.0.0.0:14551"));
        assert!(!conflict("udpin:0.0.0.0:5760", "tcpin:0.0.0.0:5760"));
        assert!(!conflict("udpin:127.0.0.1:14550", "udpin:127.0.0.2:14550"));
        assert!(!conflict("udpin:127.0.0.1:14550", "udpin:[::1]:14550"));
        assert!(!conflict("udpin:0.0.0.0:0", "udpin:0.0.0.0:0"));
        assert!(!conflict("udpin:0.0.0.0:14550", "udpout:127.0.0.1:14550"));
        assert!(!conflict(
            "serial:/dev/ttyUSB0:921600",
            "serial:/dev/ttyUSB1:921600"
        ));
    }
}
