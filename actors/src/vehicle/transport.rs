//! The byte transports a MAVLink link runs over: UDP (listening or sending), TCP (listening or
//! connecting) and serial ports. A transport delivers chunks of bytes: whole datagrams for UDP,
//! arbitrary pieces of a stream for TCP and serial (the framer reassembles those).

use std::io;
use std::net::SocketAddr;
use std::sync::Arc;

use parcelgcs_config::MavAddress;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio_serial::SerialPortBuilderExt;

/// An open link.
#[derive(Debug)]
pub enum Transport {
    /// `udpin`: reply to whoever sent last. `udpout`: always to the configured peer.
    Udp {
        /// Shared with the priority lane, which writes datagrams from its callers' tasks.
        sock: Arc<UdpSocket>,
        peer: Option<SocketAddr>,
        learn_peer: bool,
    },
    Tcp(TcpStream),
    Serial(Box<tokio_serial::SerialStream>),
}

/// Whether a chunk is a whole datagram or a piece of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chunk {
    Datagram(usize),
    Stream(usize),
}

impl Transport {
    /// Opens the link: binds, listens and accepts one connection, connects, or opens the port.
    pub async fn open(addr: &MavAddress) -> io::Result<Self> {
        Ok(match addr {
            MavAddress::UdpIn(local) => Transport::Udp {
                sock: Arc::new(UdpSocket::bind(local).await?),
                peer: None,
                learn_peer: true,
            },
            MavAddress::UdpOut(remote) => {
                let local: SocketAddr = if remote.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                Transport::Udp {
                    sock: Arc::new(UdpSocket::bind(local).await?),
                    peer: Some(*remote),
                    learn_peer: false,
                }
            }
            MavAddress::TcpIn(local) => {
                let listener = TcpListener::bind(local).await?;
                let (stream, _) = listener.accept().await?;
                stream.set_nodelay(true)?;
                Transport::Tcp(stream)
            }
            MavAddress::TcpOut(host, port) => {
                let stream = TcpStream::connect((host.as_str(), *port)).await?;
                stream.set_nodelay(true)?;
                Transport::Tcp(stream)
            }
            MavAddress::Serial { path, baud } => {
                let port = tokio_serial::new(path, *baud)
                    .open_native_async()
                    .map_err(|e| {
                        io::Error::new(io::ErrorKind::NotFound, format!("serial port {path}: {e}"))
                    })?;
                Transport::Serial(Box::new(port))
            }
        })
    }

    /// The local address of a socket transport (what a test binding port 0 needs to know).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Transport::Udp { sock, .. } => sock.local_addr().ok(),
            Transport::Tcp(s) => s.local_addr().ok(),
            Transport::Serial(_) => None,
        }
    }

    /// A UDP transport's socket and current peer (for the priority lane); `None` for streams.
    pub fn udp(&self) -> Option<(Arc<UdpSocket>, Option<SocketAddr>)> {
        match self {
            Transport::Udp { sock, peer, .. } => Some((sock.clone(), *peer)),
            _ => None,
        }
    }

    /// The peer a UDP transport sends to now (learned from the last datagram on `udpin`).
    pub fn udp_peer(&self) -> Option<SocketAddr> {
        match self {
            Transport::Udp { peer, .. } => *peer,
            _ => None,
        }
    }

    /// Receives the next chunk into `buf`.
    pub async fn recv(&mut self, buf: &mut [u8]) -> io::Result<Chunk> {
        match self {
            Transport::Udp {
                sock,
                peer,
                learn_peer,
            } => {
                let (n, from) = sock.recv_from(buf).await?;
                if *learn_peer {
                    *peer = Some(from);
                }
                Ok(Chunk::Datagram(n))
            }
            Transport::Tcp(s) => match s.read(buf).await? {
                0 => Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "tcp peer closed",
                )),
                n => Ok(Chunk::Stream(n)),
            },
            Transport::Serial(s) => match s.read(buf).await? {
                0 => Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "serial port closed",
                )),
                n => Ok(Chunk::Stream(n)),
            },
        }
    }

    /// Sends one frame. On `udpin` before any peer has spoken there is nobody to send to: the
    /// frame is dropped and `Ok(false)` returned.
    pub async fn send(&mut self, bytes: &[u8]) -> io::Result<bool> {
        match self {
            Transport::Udp { sock, peer, .. } => match peer {
                Some(p) => sock.send_to(bytes, *p).await.map(|_| true),
                None => Ok(false),
            },
            Transport::Tcp(s) => s.write_all(bytes).await.map(|_| true),
            Transport::Serial(s) => s.write_all(bytes).await.map(|_| true),
        }
    }
}
