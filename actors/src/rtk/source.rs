//! The relay's I/O: opening each kind of correction source and reading its RTCM bytes.
//!
//! Every source becomes a [`Source`] whose [`Source::read`] appends stream bytes (the NTRIP body
//! already decoded: v1's ICY tail skipped, v2's chunks unwrapped) and fails with
//! [`SourceError::Closed`] at the end of the stream. An NTRIP connection can also carry GGA
//! sentences upstream ([`Source::send_gga`]).
//!
//! Known limits: a `tcpin:` source serves one client at a time (a second one waits in the
//! listen backlog until the first leaves); a `file:` replay sends frames at a fixed rate, not at
//! the timing they were recorded with (a raw RTCM file has no timestamps), and starts again from
//! the top when the relay reopens it.

use std::sync::Arc;
use std::time::Duration;

use parcelgcs_config::{RtkConfig, RtkSource};
use parcelgcs_protocols::ntrip::{self, BodyDecoder, Credentials, NtripError, NtripVersion};
use parcelgcs_protocols::rtcm::Framer;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_serial::SerialPortBuilderExt;

/// A TCP connect or an NTRIP handshake that takes longer than this has failed: casters answer
/// within a second; 10 s is what RTKLIB's `str2str` waits (`-t` default).
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// Why a source could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("ntrip: {0}")]
    Ntrip(#[from] NtripError),
    #[error("{what} timed out after {after_ms} ms")]
    Timeout { what: &'static str, after_ms: u64 },
    #[error("the source closed the stream")]
    Closed,
    #[error("replay file {path} holds no rtcm3 frame")]
    EmptyReplay { path: String },
}

impl SourceError {
    /// A refusal that retrying soon cannot fix: the caster does not know the mountpoint or the
    /// credentials.
    pub fn is_refusal(&self) -> bool {
        matches!(
            self,
            SourceError::Ntrip(
                NtripError::WrongMountpoint { .. } | NtripError::BadCredentials { .. }
            )
        )
    }
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> SourceError {
    let what = what.into();
    move |source| SourceError::Io { what, source }
}

type Reader = Box<dyn AsyncRead + Unpin + Send>;
type Writer = Box<dyn AsyncWrite + Unpin + Send>;

enum Kind {
    Stream {
        reader: Reader,
        /// The write half, for GGA upstream (NTRIP only).
        writer: Option<Writer>,
        body: BodyDecoder,
    },
    Replay {
        frames: Vec<Vec<u8>>,
        index: usize,
        tick: tokio::time::Interval,
    },
}

/// An open correction source.
pub struct Source {
    kind: Kind,
    buf: Vec<u8>,
    /// Stream bytes that arrived with the NTRIP header, handed out by the first read.
    pending: Vec<u8>,
    /// What the peer is (an address, a path), for events.
    pub peer: String,
}

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Source").field("peer", &self.peer).finish()
    }
}

impl Source {
    fn stream(reader: Reader, writer: Option<Writer>, body: BodyDecoder, peer: String) -> Self {
        Self {
            kind: Kind::Stream {
                reader,
                writer,
                body,
            },
            buf: vec![0; 16 * 1024],
            pending: Vec::new(),
            peer,
        }
    }

    /// Appends the next stream bytes to `out`. Cancel-safe: nothing is lost when the future is
    /// dropped before it completes.
    pub async fn read(&mut self, out: &mut Vec<u8>) -> Result<(), SourceError> {
        if !self.pending.is_empty() {
            out.append(&mut self.pending);
            return Ok(());
        }
        match &mut self.kind {
            Kind::Stream { reader, body, .. } => {
                let n = reader.read(&mut self.buf).await.map_err(io("read"))?;
                if n == 0 {
                    return Err(SourceError::Closed);
                }
                let state = body.decode(self.buf.get(..n).unwrap_or_default(), out)?;
                if state == ntrip::StreamState::Ended {
                    return Err(SourceError::Closed);
                }
                Ok(())
            }
            Kind::Replay {
                frames,
                index,
                tick,
            } => {
                if *index >= frames.len() {
                    return Err(SourceError::Closed);
                }
                tick.tick().await;
                if let Some(f) = frames.get(*index) {
                    out.extend_from_slice(f);
                }
                *index += 1;
                Ok(())
            }
        }
    }

    /// Sends a GGA sentence upstream; false when this source has no upstream.
    pub async fn send_gga(&mut self, sentence: &str) -> Result<bool, SourceError> {
        match &mut self.kind {
            Kind::Stream {
                writer: Some(w), ..
            } => {
                w.write_all(sentence.as_bytes())
                    .await
                    .map_err(io("send gga"))?;
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

/// Opens the configured source. `listener` is the bound socket of a `tcpin:` source (bound once
/// by the actor, so its port survives reconnects); `gga` is the first GGA sentence for an NTRIP
/// caster, if the vehicle's position is known.
pub async fn open(
    cfg: &RtkConfig,
    listener: Option<Arc<TcpListener>>,
    gga: Option<String>,
) -> Result<Source, SourceError> {
    match &cfg.source {
        RtkSource::Serial { path, baud } => {
            let port = tokio_serial::new(path, *baud)
                .open_native_async()
                .map_err(|e| SourceError::Io {
                    what: format!("open {path}"),
                    source: std::io::Error::other(e.to_string()),
                })?;
            Ok(Source::stream(
                Box::new(port),
                None,
                BodyDecoder::Identity,
                path.clone(),
            ))
        }
        RtkSource::TcpClient { host, port } => {
            let stream = connect(host, *port).await?;
            let (r, _w) = stream.into_split();
            Ok(Source::stream(
                Box::new(r),
                None,
                BodyDecoder::Identity,
                format!("{host}:{port}"),
            ))
        }
        RtkSource::TcpServer(addr) => {
            let Some(listener) = listener else {
                return Err(SourceError::Io {
                    what: format!("listen on {addr}"),
                    source: std::io::Error::other("listener not bound"),
                });
            };
            let (stream, peer) = listener.accept().await.map_err(io("accept"))?;
            let (r, _w) = stream.into_split();
            Ok(Source::stream(
                Box::new(r),
                None,
                BodyDecoder::Identity,
                peer.to_string(),
            ))
        }
        RtkSource::Ntrip {
            host,
            port,
            mountpoint,
        } => {
            let version = if cfg.ntrip_version == 1 {
                NtripVersion::V1
            } else {
                NtripVersion::V2
            };
            let credentials = cfg.user.as_deref().map(|user| Credentials {
                user,
                password: cfg.password.as_deref().unwrap_or(""),
            });
            let request = ntrip::Request {
                version,
                host,
                port: *port,
                mountpoint,
                credentials,
                user_agent: None,
                gga: gga.as_deref(),
            }
            .to_bytes()?;
            let mut stream = connect(host, *port).await?;
            let handshake = async {
                stream
                    .write_all(&request)
                    .await
                    .map_err(io("send ntrip request"))?;
                let mut hs = ntrip::Handshake::new();
                let mut buf = [0u8; 4096];
                loop {
                    let n = stream
                        .read(&mut buf)
                        .await
                        .map_err(io("read ntrip reply"))?;
                    if n == 0 {
                        // A caster that hangs up mid-header: what it said so far decides.
                        return Err(SourceError::Closed);
                    }
                    if let Some(c) = hs.push(buf.get(..n).unwrap_or_default())? {
                        return Ok(c);
                    }
                }
            };
            let connected = tokio::time::timeout(CONNECT_TIMEOUT, handshake)
                .await
                .map_err(|_| SourceError::Timeout {
                    what: "ntrip handshake",
                    after_ms: CONNECT_TIMEOUT.as_millis() as u64,
                })??;
            let (r, w) = stream.into_split();
            let mut source = Source::stream(
                Box::new(r),
                Some(Box::new(w)),
                connected.body,
                format!("{host}:{port}/{mountpoint}"),
            );
            source.pending = connected.data;
            Ok(source)
        }
        RtkSource::File(path) => {
            let bytes = tokio::fs::read(path)
                .await
                .map_err(io(format!("read {path}")))?;
            let mut framer = Framer::new();
            framer.push(&bytes);
            let mut frames = Vec::new();
            while let Some(f) = framer.next_frame() {
                frames.push(f.as_bytes().to_vec());
            }
            if frames.is_empty() {
                return Err(SourceError::EmptyReplay { path: path.clone() });
            }
            let period = Duration::from_secs_f64(1.0 / cfg.replay_frames_per_s.max(0.1));
            let mut tick = tokio::time::interval(period);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            Ok(Source {
                kind: Kind::Replay {
                    frames,
                    index: 0,
                    tick,
                },
                buf: Vec::new(),
                pending: Vec::new(),
                peer: path.clone(),
            })
        }
    }
}

async fn connect(host: &str, port: u16) -> Result<TcpStream, SourceError> {
    let stream = tokio::time::timeout(CONNECT_TIMEOUT, TcpStream::connect((host, port)))
        .await
        .map_err(|_| SourceError::Timeout {
            what: "tcp connect",
            after_ms: CONNECT_TIMEOUT.as_millis() as u64,
        })?
        .map_err(io(format!("connect {host}:{port}")))?;
    // Corrections are latency-sensitive and small: no Nagle delay on the GGA upstream.
    let _ = stream.set_nodelay(true);
    Ok(stream)
}
