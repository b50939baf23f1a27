//! The CAN transports the battery actor reads: a SocketCAN interface, an SLCAN adapter on a
//! serial port (or a pty), and a candump log replayed at its recorded pace.
//!
//! Each delivers plain [`CanFrame`]s; the DroneCAN reassembly is the actor's. The SLCAN side
//! opens the adapter the way Lawicel's manual says (`C`, `Sn`, `O`) without waiting for the
//! replies (an adapter that is already open answers BEL to `O`, which changes nothing), and it
//! answers set-up commands that reach it with an OK, as an adapter would: on a pty pair the other
//! end may be a host driver too (pydronecan's sends an empty command, `C`, `S8`, `O`, `F` and
//! waits for a CR after each), and two hosts must not wait on each other forever. A bare CR is
//! never answered, so two such ends cannot ping-pong.
//!
//! Known limits: SocketCAN needs an interface that exists (there is no vcan here, so its opening
//! is tested for its "No such device" error and its frame conversions only); CAN FD and error
//! frames are dropped (counted as not classic); a candump replay ends at the end of its file.

use std::io;
use std::path::PathBuf;
use std::time::Duration;

use parcelgcs_config::CanAddress;
use parcelgcs_protocols::candump;
use parcelgcs_protocols::dronecan::CanFrame;
use parcelgcs_protocols::slcan::{self, Bitrate, SlcanDecoder, SlcanMessage};
use socketcan::{EmbeddedFrame, ExtendedId, Frame as _, Id, StandardId};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader, Lines};
use tokio::time::Instant;
use tokio_serial::SerialPortBuilderExt;

/// Why a CAN transport failed.
#[derive(Debug, thiserror::Error)]
pub enum CanError {
    #[error("open {address}: {source}")]
    Open { address: String, source: io::Error },
    #[error("{address}: {source}")]
    Io { address: String, source: io::Error },
    #[error("{address}: the port closed")]
    Closed { address: String },
}

/// Counters of one open transport.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TransportStats {
    pub frames: u64,
    /// Malformed SLCAN or candump lines.
    pub line_errors: u64,
    /// Frames that are not classic CAN data or remote frames (error frames, CAN FD).
    pub not_classic: u64,
    /// Set-up commands answered (SLCAN).
    pub commands_answered: u64,
}

/// An open CAN source.
#[derive(Debug)]
pub struct CanTransport {
    address: String,
    kind: Kind,
    stats: TransportStats,
}

enum Kind {
    SocketCan(socketcan::tokio::CanSocket),
    Slcan {
        port: Box<tokio_serial::SerialStream>,
        decoder: SlcanDecoder,
        ready: std::collections::VecDeque<CanFrame>,
        buf: Vec<u8>,
        /// Answers to set-up commands, written before the next read.
        answers: Vec<u8>,
    },
    Candump {
        lines: Lines<BufReader<tokio::fs::File>>,
        line_no: usize,
        speed: f64,
        /// (first record's timestamp, when it was replayed)
        origin: Option<(Duration, Instant)>,
        pending: Option<candump::CandumpRecord>,
    },
}

impl std::fmt::Debug for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Kind::SocketCan(_) => "SocketCan",
            Kind::Slcan { .. } => "Slcan",
            Kind::Candump { .. } => "Candump",
        })
    }
}

/// The SLCAN command that sets `kbps`, when an adapter has one (`S7` is left out: 750 kbit/s
/// to CANable, 800 to Lawicel).
pub fn slcan_bitrate(kbps: u32) -> Option<Bitrate> {
    Bitrate::from_bits_per_second(kbps.saturating_mul(1000)).filter(|b| *b != Bitrate::Kbit750)
}

/// The bytes that open an SLCAN adapter at `bitrate`: close (an adapter refuses to re-open),
/// set the bit rate, open.
pub fn slcan_open_sequence(bitrate: Bitrate) -> Vec<u8> {
    let mut out = Vec::new();
    for m in [
        SlcanMessage::Close,
        SlcanMessage::SetBitrate(bitrate),
        SlcanMessage::Open,
    ] {
        slcan::encode(&m, &mut out);
    }
    out
}

/// What an adapter answers to a set-up command a host sent it; `None` for everything else
/// (frames, replies, and the bare CR, which is itself a reply).
pub fn slcan_answer(msg: &SlcanMessage) -> Option<SlcanMessage> {
    match msg {
        SlcanMessage::SetBitrate(_)
        | SlcanMessage::Open
        | SlcanMessage::ListenOnly
        | SlcanMessage::Close => Some(SlcanMessage::Ok),
        SlcanMessage::StatusFlagsRequest => Some(SlcanMessage::StatusFlags(0)),
        // Hardware 0.1, software 0.1, as four alphanumerics.
        SlcanMessage::VersionRequest => Some(SlcanMessage::Version(*b"0101")),
        _ => None,
    }
}

/// A SocketCAN frame as ours; `None` for error frames.
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Option<CanFrame> {
    match frame {
        socketcan::CanFrame::Data(_) => {
            CanFrame::new(frame.raw_id(), frame.is_extended(), frame.data()).ok()
        }
        socketcan::CanFrame::Remote(_) => {
            let dlc = u8::try_from(frame.dlc()).ok()?;
            CanFrame::remote(frame.raw_id(), frame.is_extended(), dlc).ok()
        }
        socketcan::CanFrame::Error(_) => None,
    }
}

/// Ours as a SocketCAN frame (for sending, and to test the conversions both ways).
pub fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    let id: Id = if frame.extended() {
        ExtendedId::new(frame.id())?.into()
    } else {
        StandardId::new(u16::try_from(frame.id()).ok()?)?.into()
    };
    if frame.rtr() {
        socketcan::CanFrame::new_remote(id, usize::from(frame.dlc()))
    } else {
        socketcan::CanFrame::new(id, frame.data())
    }
}

impl CanTransport {
    /// Opens `address`. SLCAN adapters are sent their opening sequence at `bitrate_kbps`;
    /// candump logs are replayed `replay_speed` times as fast as recorded.
    pub async fn open(
        address: &CanAddress,
        bitrate_kbps: u32,
        replay_speed: f64,
    ) -> Result<Self, CanError> {
        let name = address.to_string();
        let open_err = |source: io::Error| CanError::Open {
            address: name.clone(),
            source,
        };
        let kind = match address {
            CanAddress::SocketCan(iface) => {
                Kind::SocketCan(socketcan::tokio::CanSocket::open(iface).map_err(open_err)?)
            }
            CanAddress::Slcan { path, baud } => {
                let bitrate = slcan_bitrate(bitrate_kbps).ok_or_else(|| {
                    open_err(io::Error::new(
                        io::ErrorKind::InvalidInput,
                        format!("no slcan bit rate code for {bitrate_kbps} kbit/s"),
                    ))
                })?;
                let mut port = tokio_serial::new(path, *baud)
                    .open_native_async()
                    .map_err(|e| open_err(io::Error::other(e.to_string())))?;
                port.write_all(&slcan_open_sequence(bitrate))
                    .await
                    .map_err(open_err)?;
                Kind::Slcan {
                    port: Box::new(port),
                    decoder: SlcanDecoder::new(),
                    ready: Default::default(),
                    buf: vec![0; 4096],
                    answers: Vec::new(),
                }
            }
            CanAddress::Candump(path) => {
                let file = tokio::fs::File::open(PathBuf::from(path))
                    .await
                    .map_err(open_err)?;
                Kind::Candump {
                    lines: BufReader::new(file).lines(),
                    line_no: 0,
                    speed: if replay_speed > 0.0 {
                        replay_speed
                    } else {
                        1.0
                    },
                    origin: None,
                    pending: None,
                }
            }
        };
        Ok(Self {
            address: name,
            kind,
            stats: TransportStats::default(),
        })
    }

    pub fn address(&self) -> &str {
        &self.address
    }

    pub fn stats(&self) -> TransportStats {
        self.stats
    }

    /// The next frame; `Ok(None)` when a replayed log has ended.
    pub async fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        let address = &self.address;
        let stats = &mut self.stats;
        let io_err = |source: io::Error| CanError::Io {
            address: address.clone(),
            source,
        };
        match &mut self.kind {
            Kind::SocketCan(sock) => loop {
                let f = sock.read_frame().await.map_err(io_err)?;
                match from_socketcan(&f) {
                    Some(frame) => {
                        stats.frames += 1;
                        return Ok(Some(frame));
                    }
                    None => stats.not_classic += 1,
                }
            },
            Kind::Slcan {
                port,
                decoder,
                ready,
                buf,
                answers,
            } => loop {
                if let Some(frame) = ready.pop_front() {
                    stats.frames += 1;
                    return Ok(Some(frame));
                }
                if !answers.is_empty() {
                    port.write_all(answers).await.map_err(io_err)?;
                    answers.clear();
                }
                let n = port.read(buf).await.map_err(io_err)?;
                if n == 0 {
                    return Err(CanError::Closed {
                        address: address.clone(),
                    });
                }
                for item in decoder.feed(buf.get(..n).unwrap_or(&[])) {
                    match item {
                        Ok(SlcanMessage::Frame { frame, .. }) => ready.push_back(frame),
                        Ok(other) => {
                            if let Some(answer) = slcan_answer(&other) {
                                slcan::encode(&answer, answers);
                                stats.commands_answered += 1;
                            }
                        }
                        Err(_) => stats.line_errors += 1,
                    }
                }
            },
            Kind::Candump {
                lines,
                line_no,
                speed,
                origin,
                pending,
            } => loop {
                // The record waits in `pending` while its time comes, so a cancelled `recv`
                // (the actor's select! took another branch) loses nothing.
                if pending.is_none() {
                    let Some(line) = lines.next_line().await.map_err(io_err)? else {
                        return Ok(None);
                    };
                    *line_no += 1;
                    if line.trim().is_empty() {
                        continue;
                    }
                    match candump::parse_line(&line) {
                        Ok(r) => *pending = Some(r),
                        Err(e) => {
                            stats.line_errors += 1;
                            tracing::debug!(line = *line_no, error = %e, "skipped a candump line");
                            continue;
                        }
                    }
                }
                let Some(ts) = pending.as_ref().map(|r| r.timestamp) else {
                    continue;
                };
                let (t0, start) = *origin.get_or_insert((ts, Instant::now()));
                let offset = ts.saturating_sub(t0).as_secs_f64() / *speed;
                if let Ok(wait) = Duration::try_from_secs_f64(offset) {
                    tokio::time::sleep_until(start + wait).await;
                }
                if let Some(record) = pending.take() {
                    stats.frames += 1;
                    return Ok(Some(record.frame));
                }
            },
        }
    }
}
