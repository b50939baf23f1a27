//! The client side of the NTRIP handshake, sans-IO: the request bytes to send to a caster, the
//! parsing of its reply into "streaming" or a typed refusal, the chunked transfer decoding of
//! NTRIP 2.0 bodies, and the NMEA GGA sentence a VRS caster wants to hear from the rover.
//!
//! Why our own code: the `ntrip-client` crate brings reqwest, rustls and its own runtime plumbing;
//! the handshake is a few lines of HTTP, and owning it lets the RTK actor drive it over any byte
//! pipe (TCP now, TLS later) and test it without a network.
//!
//! Protocol references: NTRIP 1.0 (RTCM 10410.0, "ICY 200 OK" and "SOURCETABLE 200 OK" replies)
//! and NTRIP 2.0 (RTCM 10410.1: HTTP/1.1, `Ntrip-Version: Ntrip/2.0`, chunked transfer encoding,
//! `Ntrip-GGA`). HTTP basic authentication per RFC 7617, chunked encoding per RFC 9112 §7.1, GGA
//! per NMEA 0183.
//!
//! What the replies mean here:
//! - `ICY 200 OK` (v1) and `HTTP/1.x 200` with anything but a source table: streaming.
//! - `SOURCETABLE 200 OK`, or `HTTP/1.x 200` with `Content-Type: gnss/sourcetable`, or 404: the
//!   caster does not know the mountpoint ([`NtripError::WrongMountpoint`]).
//! - 401 (and RTKLIB's `ERROR - Bad Password`): [`NtripError::BadCredentials`].
//! - Any other status or `ERROR - ...` line: a typed error carrying what the caster said.
//!
//! Known limits: v1 casters differ in what follows `ICY 200 OK`. Some start the data at once
//! (RTKLIB), some send an empty line first (pygnssutils), some send header lines. The handshake
//! reports the connection as soon as the status line is in, and the body decoder skips an empty
//! line or text lines at the start of the body; the first other byte (RTCM3 starts with 0xD3)
//! begins the data. Such v1 header lines are skipped, not reported. Content encodings (gzip) are
//! not supported; casters do not use them for RTCM.

use std::fmt::Write as _;

use thiserror::Error;

/// The `User-Agent` parcelgcs announces; NTRIP requires it to start with "NTRIP".
pub const USER_AGENT: &str = concat!("NTRIP parcelgcs/", env!("CARGO_PKG_VERSION"));

/// The longest reply header accepted. Casters send well under 1 KiB; the limit only guards
/// memory against a peer that never ends its header.
pub const MAX_HEADER_LEN: usize = 16 * 1024;

/// The largest chunk accepted in a chunked body: a caster sends one RTCM burst per chunk, a few
/// KiB at most; anything far beyond is a corrupted size line.
pub const MAX_CHUNK_LEN: usize = 1 << 20;

/// Everything that can go wrong in the handshake or the body.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum NtripError {
    /// The caster answered with its source table (or 404): it does not serve that mountpoint.
    #[error("wrong mountpoint: the caster answered with {reply:?}")]
    WrongMountpoint { reply: String },
    /// The caster refused the user name or password.
    #[error("bad credentials: the caster answered with {reply:?}")]
    BadCredentials { reply: String },
    /// Any other HTTP status.
    #[error("caster answered status {code} {reason:?}")]
    Status { code: u16, reason: String },
    /// An `ERROR - ...` line that is neither a password nor a mountpoint error.
    #[error("caster reported {message:?}")]
    CasterError { message: String },
    /// A status or header line that is not NTRIP or HTTP.
    #[error("malformed caster reply line {line:?}")]
    MalformedReply { line: String },
    /// The reply header did not end within the limit.
    #[error("caster reply header exceeds {limit} bytes")]
    HeaderTooLong { limit: usize },
    /// A transfer encoding other than chunked.
    #[error("unsupported transfer encoding {encoding:?}")]
    UnsupportedTransferEncoding { encoding: String },
    /// A chunked body that breaks RFC 9112's syntax.
    #[error("malformed chunked body: {reason}")]
    BadChunk { reason: &'static str },
    /// Bytes pushed after the handshake finished.
    #[error("the handshake is already finished; feed the body decoder instead")]
    HandshakeFinished,
    /// A request field that would break the request (line breaks, a colon in a user name).
    #[error("request field {field} is invalid: {reason}")]
    BadRequest {
        field: &'static str,
        reason: &'static str,
    },
    /// A GGA input out of range (latitude beyond ±90°, a NaN...).
    #[error("gga field {field} is out of range")]
    BadGga { field: &'static str },
}

/// The NTRIP revision spoken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NtripVersion {
    /// NTRIP 1.0: `GET ... HTTP/1.0`, `ICY 200 OK` replies.
    V1,
    /// NTRIP 2.0: HTTP/1.1 with `Ntrip-Version: Ntrip/2.0`.
    V2,
}

/// A user name and password for basic authentication.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Credentials<'a> {
    pub user: &'a str,
    pub password: &'a str,
}

/// A request for one mountpoint's stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request<'a> {
    pub version: NtripVersion,
    /// The caster's host name or address (for the v2 `Host` header).
    pub host: &'a str,
    pub port: u16,
    /// With or without the leading '/'.
    pub mountpoint: &'a str,
    pub credentials: Option<Credentials<'a>>,
    /// `None` sends [`USER_AGENT`]; a value not starting with "NTRIP" gets that prefix.
    pub user_agent: Option<&'a str>,
    /// A GGA sentence for VRS casters: sent in the `Ntrip-GGA` header (v2) or as a line right
    /// after the request (v1). Later updates go on the connection as plain lines.
    pub gga: Option<&'a str>,
}

fn check_field(field: &'static str, value: &str) -> Result<(), NtripError> {
    if value.chars().any(|c| c.is_control()) {
        return Err(NtripError::BadRequest {
            field,
            reason: "contains a control character",
        });
    }
    Ok(())
}

impl Request<'_> {
    /// The request bytes to write to the caster.
    pub fn to_bytes(&self) -> Result<Vec<u8>, NtripError> {
        let mount = self.mountpoint.trim_start_matches('/');
        check_field("mountpoint", mount)?;
        if mount.contains(' ') {
            return Err(NtripError::BadRequest {
                field: "mountpoint",
                reason: "contains a space",
            });
        }
        check_field("host", self.host)?;
        if self.host.is_empty() || self.host.contains(' ') {
            return Err(NtripError::BadRequest {
                field: "host",
                reason: "is empty or contains a space",
            });
        }
        let agent = self.user_agent.unwrap_or(USER_AGENT);
        check_field("user_agent", agent)?;
        let gga = self.gga.map(|g| g.trim_end_matches(['\r', '\n']));
        if let Some(g) = gga {
            check_field("gga", g)?;
        }

        let mut out = String::with_capacity(256);
        let http = match self.version {
            NtripVersion::V1 => "HTTP/1.0",
            NtripVersion::V2 => "HTTP/1.1",
        };
        // Writing to a String cannot fail; the results are ignored for that reason.
        let _ = write!(out, "GET /{mount} {http}\r\n");
        if self.version == NtripVersion::V2 {
            // An IPv6 literal needs brackets in a Host header (RFC 9110 §7.2).
            if self.host.contains(':') && !self.host.starts_with('[') {
                let _ = write!(out, "Host: [{}]:{}\r\n", self.host, self.port);
            } else {
                let _ = write!(out, "Host: {}:{}\r\n", self.host, self.port);
            }
            out.push_str("Ntrip-Version: Ntrip/2.0\r\n");
        }
        if agent.starts_with("NTRIP") {
            let _ = write!(out, "User-Agent: {agent}\r\n");
        } else {
            let _ = write!(out, "User-Agent: NTRIP {agent}\r\n");
        }
        if let Some(c) = self.credentials {
            check_field("user", c.user)?;
            check_field("password", c.password)?;
            if c.user.contains(':') {
                return Err(NtripError::BadRequest {
                    field: "user",
                    reason: "contains a colon (RFC 7617)",
                });
            }
            let token = base64(format!("{}:{}", c.user, c.password).as_bytes());
            let _ = write!(out, "Authorization: Basic {token}\r\n");
        }
        if self.version == NtripVersion::V2 {
            if let Some(g) = gga {
                let _ = write!(out, "Ntrip-GGA: {g}\r\n");
            }
            out.push_str("Connection: close\r\n");
        }
        out.push_str("\r\n");
        if self.version == NtripVersion::V1
            && let Some(g) = gga
        {
            let _ = write!(out, "{g}\r\n");
        }
        Ok(out.into_bytes())
    }
}

/// Standard base64 with padding (RFC 4648 §4), for the basic-auth token.
pub fn base64(input: &[u8]) -> String {
    const TABLE: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let sym = |i: u32| char::from(TABLE[(i & 63) as usize]);
    let mut out = String::with_capacity(input.len().div_ceil(3) * 4);
    for chunk in input.chunks(3) {
        let b = |i: usize| u32::from(chunk.get(i).copied().unwrap_or(0));
        let n = (b(0) << 16) | (b(1) << 8) | b(2);
        out.push(sym(n >> 18));
        out.push(sym(n >> 12));
        out.push(if chunk.len() > 1 { sym(n >> 6) } else { '=' });
        out.push(if chunk.len() > 2 { sym(n) } else { '=' });
    }
    out
}

/// How the caster framed its acceptance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Protocol {
    /// `ICY 200 OK` (NTRIP 1.0).
    Icy,
    /// `HTTP/1.x 200` (NTRIP 2.0, or a v1 caster speaking HTTP): the minor version.
    Http { minor: u8 },
}

/// The caster accepted the request: the stream begins.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connected {
    pub protocol: Protocol,
    /// Header lines as sent, in order.
    pub headers: Vec<(String, String)>,
    /// Decodes the rest of the body; feed it every later byte from the connection.
    pub body: BodyDecoder,
    /// Stream bytes (RTCM) that arrived with the header, already decoded.
    pub data: Vec<u8>,
    /// Whether the body already ended inside the first bytes (a chunked body's last chunk).
    pub ended: bool,
}

impl Connected {
    /// The value of a header, its name compared case-insensitively.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Status,
    /// After an HTTP status line: header lines up to the empty line.
    HttpHeaders,
    Done,
}

/// Parses a caster's reply, fed with the bytes as they arrive.
#[derive(Debug, Clone)]
pub struct Handshake {
    buf: Vec<u8>,
    phase: Phase,
    protocol: Protocol,
    status: (u16, String),
    headers: Vec<(String, String)>,
    /// Header bytes parsed and drained in earlier pushes.
    consumed: usize,
}

impl Default for Handshake {
    fn default() -> Self {
        Self::new()
    }
}

/// Splits the first line (without its line end) off `buf`, if a whole line is there.
fn take_line(buf: &[u8]) -> Option<(&[u8], usize)> {
    let nl = buf.iter().position(|&b| b == b'\n')?;
    let line = buf.get(..nl)?;
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    Some((line, nl + 1))
}

fn lossy(line: &[u8]) -> String {
    String::from_utf8_lossy(line).into_owned()
}

fn starts_with_ignore_case(s: &str, prefix: &str) -> bool {
    s.get(..prefix.len())
        .is_some_and(|p| p.eq_ignore_ascii_case(prefix))
}

/// Whether `line` reads as an HTTP header line: a token, a colon, a value.
fn header_line(line: &[u8]) -> Option<(String, String)> {
    let colon = line.iter().position(|&b| b == b':')?;
    let name = line.get(..colon)?;
    let is_token = !name.is_empty()
        && name
            .iter()
            .all(|&b| b.is_ascii_alphanumeric() || b"!#$%&'*+-.^_`|~".contains(&b));
    if !is_token {
        return None;
    }
    let value = line.get(colon + 1..).unwrap_or_default();
    Some((lossy(name), lossy(value).trim().to_owned()))
}

impl Handshake {
    /// A parser waiting for the status line.
    pub fn new() -> Self {
        Self {
            buf: Vec::new(),
            phase: Phase::Status,
            protocol: Protocol::Icy,
            status: (0, String::new()),
            headers: Vec::new(),
            consumed: 0,
        }
    }

    /// Feeds reply bytes. `Ok(None)`: more bytes needed. `Ok(Some(_))`: the stream started; feed
    /// later bytes to [`Connected::body`]. `Err(_)`: the caster refused or spoke nonsense.
    pub fn push(&mut self, bytes: &[u8]) -> Result<Option<Connected>, NtripError> {
        if self.phase == Phase::Done {
            return Err(NtripError::HandshakeFinished);
        }
        self.buf.extend_from_slice(bytes);
        let mut at = 0usize;
        let result = self.parse(&mut at);
        if result.is_err() {
            self.phase = Phase::Done;
        }
        let result = result?;
        if let Some(connected) = result {
            self.phase = Phase::Done;
            self.buf.clear();
            return Ok(Some(connected));
        }
        let at = at.min(self.buf.len());
        self.buf.drain(..at);
        self.consumed += at;
        Ok(None)
    }

    /// Fails once the header so far (`header_bytes` of it) exceeds the limit.
    fn header_budget(&self, header_bytes: usize) -> Result<(), NtripError> {
        if header_bytes > MAX_HEADER_LEN {
            return Err(NtripError::HeaderTooLong {
                limit: MAX_HEADER_LEN,
            });
        }
        Ok(())
    }

    /// Header bytes seen when waiting for more: everything buffered is still header.
    fn waiting_budget(&self) -> Result<(), NtripError> {
        self.header_budget(self.consumed + self.buf.len())
    }

    fn parse(&mut self, at: &mut usize) -> Result<Option<Connected>, NtripError> {
        loop {
            let rest = self.buf.get(*at..).unwrap_or_default();
            match self.phase {
                Phase::Done => return Err(NtripError::HandshakeFinished),
                Phase::Status => {
                    let Some((line, used)) = take_line(rest) else {
                        self.waiting_budget()?;
                        return Ok(None);
                    };
                    let line = lossy(line);
                    *at += used;
                    self.status_line(&line)?;
                    if self.protocol == Protocol::Icy {
                        return self
                            .connect(*at, BodyDecoder::Icy(IcyTail::default()))
                            .map(Some);
                    }
                }
                Phase::HttpHeaders => {
                    let Some((line, used)) = take_line(rest) else {
                        self.waiting_budget()?;
                        return Ok(None);
                    };
                    if line.is_empty() {
                        *at += used;
                        return self.http_done(*at).map(Some);
                    }
                    let Some(h) = header_line(line) else {
                        return Err(NtripError::MalformedReply { line: lossy(line) });
                    };
                    *at += used;
                    self.headers.push(h);
                    self.header_budget(self.consumed + *at)?;
                }
            }
        }
    }

    fn status_line(&mut self, line: &str) -> Result<(), NtripError> {
        let trimmed = line.trim();
        if starts_with_ignore_case(trimmed, "ICY 200") {
            self.protocol = Protocol::Icy;
            return Ok(());
        }
        if starts_with_ignore_case(trimmed, "SOURCETABLE 200") {
            return Err(NtripError::WrongMountpoint {
                reply: trimmed.to_owned(),
            });
        }
        if starts_with_ignore_case(trimmed, "ERROR") {
            let message = trimmed
                .get(5..)
                .unwrap_or_default()
                .trim_start_matches([' ', '-'])
                .trim()
                .to_owned();
            let lower = message.to_ascii_lowercase();
            // RTKLIB's caster spells it "Bad Pasword"; match the stem.
            if lower.contains("pas") && lower.contains("word") {
                return Err(NtripError::BadCredentials {
                    reply: trimmed.to_owned(),
                });
            }
            if lower.contains("mountpoint") {
                return Err(NtripError::WrongMountpoint {
                    reply: trimmed.to_owned(),
                });
            }
            return Err(NtripError::CasterError { message });
        }
        if let Some(after) = trimmed.strip_prefix("HTTP/1.") {
            let malformed = || NtripError::MalformedReply {
                line: trimmed.to_owned(),
            };
            let mut parts = after.splitn(3, ' ');
            let minor = parts
                .next()
                .and_then(|m| m.parse::<u8>().ok())
                .ok_or_else(malformed)?;
            let code_text = parts.next().ok_or_else(malformed)?;
            if code_text.len() != 3 {
                return Err(malformed());
            }
            let code = code_text.parse::<u16>().map_err(|_| malformed())?;
            let reason = parts.next().unwrap_or_default().trim().to_owned();
            match code {
                401 | 407 => {
                    return Err(NtripError::BadCredentials {
                        reply: trimmed.to_owned(),
                    });
                }
                404 => {
                    return Err(NtripError::WrongMountpoint {
                        reply: trimmed.to_owned(),
                    });
                }
                200..=299 => {}
                _ => return Err(NtripError::Status { code, reason }),
            }
            self.protocol = Protocol::Http { minor };
            self.status = (code, reason);
            self.phase = Phase::HttpHeaders;
            return Ok(());
        }
        Err(NtripError::MalformedReply {
            line: trimmed.to_owned(),
        })
    }

    fn http_done(&mut self, at: usize) -> Result<Connected, NtripError> {
        let header = |name: &str| {
            self.headers
                .iter()
                .find(|(n, _)| n.eq_ignore_ascii_case(name))
                .map(|(_, v)| v.clone())
        };
        if header("Content-Type").is_some_and(|t| {
            t.split(';')
                .next()
                .is_some_and(|t| t.trim().eq_ignore_ascii_case("gnss/sourcetable"))
        }) {
            return Err(NtripError::WrongMountpoint {
                reply: format!(
                    "HTTP {} {} with Content-Type gnss/sourcetable",
                    self.status.0, self.status.1
                ),
            });
        }
        let body = match header("Transfer-Encoding") {
            None => BodyDecoder::Identity,
            Some(enc) => {
                let codings: Vec<_> = enc.split(',').map(|c| c.trim().to_owned()).collect();
                match codings.as_slice() {
                    [] => BodyDecoder::Identity,
                    [one] if one.is_empty() || one.eq_ignore_ascii_case("identity") => {
                        BodyDecoder::Identity
                    }
                    [one] if one.eq_ignore_ascii_case("chunked") => {
                        BodyDecoder::Chunked(ChunkedDecoder::default())
                    }
                    _ => {
                        return Err(NtripError::UnsupportedTransferEncoding { encoding: enc });
                    }
                }
            }
        };
        self.connect(at, body)
    }

    fn connect(&mut self, at: usize, mut body: BodyDecoder) -> Result<Connected, NtripError> {
        let mut data = Vec::new();
        let rest = self.buf.get(at..).unwrap_or_default();
        let ended = body.decode(rest, &mut data)? == StreamState::Ended;
        Ok(Connected {
            protocol: self.protocol.clone(),
            headers: std::mem::take(&mut self.headers),
            body,
            data,
            ended,
        })
    }
}

/// Whether the body goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamState {
    /// More data may come.
    Open,
    /// A chunked body sent its last chunk: the caster ended the stream.
    Ended,
}

/// Turns body bytes into stream bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BodyDecoder {
    /// The body is the stream (v2 without chunking, or a v1 caster speaking HTTP).
    Identity,
    /// After `ICY 200 OK`: an optional empty line or header lines, then the stream.
    Icy(IcyTail),
    /// `Transfer-Encoding: chunked` (NTRIP 2.0).
    Chunked(ChunkedDecoder),
}

impl BodyDecoder {
    /// Decodes `input`, appending stream bytes to `out`.
    pub fn decode(&mut self, input: &[u8], out: &mut Vec<u8>) -> Result<StreamState, NtripError> {
        match self {
            Self::Identity => {
                out.extend_from_slice(input);
                Ok(StreamState::Open)
            }
            Self::Icy(t) => {
                t.decode(input, out);
                Ok(StreamState::Open)
            }
            Self::Chunked(c) => c.decode(input, out),
        }
    }
}

/// Where an [`IcyTail`] stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum IcyState {
    /// At the start of a line: text (a header line) or a line end is skipped, anything else is
    /// stream data.
    #[default]
    LineStart,
    /// Inside a skipped text line, `len` bytes so far.
    InLine { len: usize },
    /// Past the header: everything is stream data.
    Data,
}

/// Skips what some v1 casters send between `ICY 200 OK` and the data: an empty line
/// (pygnssutils) or `Name: value` lines. RTCM3 data starts with 0xD3, never with text.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IcyTail {
    state: IcyState,
}

/// A skipped line longer than this is taken for data after all.
const MAX_ICY_LINE: usize = 1024;

impl IcyTail {
    fn decode(&mut self, input: &[u8], out: &mut Vec<u8>) {
        let mut i = 0usize;
        while let Some(&b) = input.get(i) {
            match self.state {
                IcyState::Data => {
                    out.extend_from_slice(input.get(i..).unwrap_or_default());
                    return;
                }
                IcyState::LineStart => match b {
                    b'\r' => {}
                    b'\n' => self.state = IcyState::Data,
                    _ if b.is_ascii_alphabetic() => self.state = IcyState::InLine { len: 1 },
                    _ => {
                        self.state = IcyState::Data;
                        continue;
                    }
                },
                IcyState::InLine { len } => match b {
                    b'\n' => self.state = IcyState::LineStart,
                    _ if len >= MAX_ICY_LINE => {
                        self.state = IcyState::Data;
                        continue;
                    }
                    _ => self.state = IcyState::InLine { len: len + 1 },
                },
            }
            i += 1;
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ChunkState {
    /// Reading the hex size; `ext` once a ';' or whitespace started the extension.
    Size {
        value: usize,
        digits: u8,
        ext: bool,
    },
    /// Inside chunk data.
    Data {
        left: usize,
    },
    /// The CRLF after chunk data.
    DataEnd {
        seen_cr: bool,
    },
    /// Trailer lines after the last chunk; `line` counts the current line's bytes.
    Trailer {
        line: usize,
    },
    Ended,
}

/// An incremental decoder of `Transfer-Encoding: chunked` (RFC 9112 §7.1). Bare LF line ends are
/// accepted too (RFC 9112 §2.2 allows a recipient to).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkedDecoder {
    state: ChunkState,
}

impl Default for ChunkedDecoder {
    fn default() -> Self {
        Self {
            state: ChunkState::Size {
                value: 0,
                digits: 0,
                ext: false,
            },
        }
    }
}

/// The longest trailer line accepted (trailers are skipped; the limit bounds a garbage tail).
const MAX_CHUNK_LINE: usize = 4096;

impl ChunkedDecoder {
    /// Decodes `input`, appending chunk data to `out`. Bytes after the last chunk's trailer are
    /// ignored (the caster closes the connection there).
    pub fn decode(&mut self, input: &[u8], out: &mut Vec<u8>) -> Result<StreamState, NtripError> {
        let mut i = 0usize;
        while let Some(&b) = input.get(i) {
            match self.state {
                ChunkState::Ended => return Ok(StreamState::Ended),
                ChunkState::Data { left } => {
                    let take = left.min(input.len() - i);
                    out.extend_from_slice(input.get(i..i + take).unwrap_or_default());
                    i += take;
                    self.state = if left == take {
                        ChunkState::DataEnd { seen_cr: false }
                    } else {
                        ChunkState::Data { left: left - take }
                    };
                    continue;
                }
                ChunkState::Size { value, digits, ext } => {
                    if b == b'\n' {
                        if digits == 0 {
                            return Err(NtripError::BadChunk {
                                reason: "chunk size line without digits",
                            });
                        }
                        self.state = if value == 0 {
                            ChunkState::Trailer { line: 0 }
                        } else {
                            ChunkState::Data { left: value }
                        };
                    } else if b == b'\r' {
                        // Part of the line end; the LF decides.
                    } else if ext {
                        // Chunk extensions carry nothing NTRIP uses; they are skipped unstored.
                    } else if let Some(d) = char::from(b).to_digit(16) {
                        let value = value
                            .checked_mul(16)
                            .and_then(|v| v.checked_add(d as usize))
                            .filter(|&v| v <= MAX_CHUNK_LEN)
                            .ok_or(NtripError::BadChunk {
                                reason: "chunk size too large",
                            })?;
                        self.state = ChunkState::Size {
                            value,
                            digits: digits.saturating_add(1),
                            ext,
                        };
                    } else if (b == b';' || b == b' ' || b == b'\t') && digits > 0 {
                        self.state = ChunkState::Size {
                            value,
                            digits,
                            ext: true,
                        };
                    } else {
                        return Err(NtripError::BadChunk {
                            reason: "invalid byte in chunk size",
                        });
                    }
                }
                ChunkState::DataEnd { seen_cr } => match b {
                    b'\r' if !seen_cr => self.state = ChunkState::DataEnd { seen_cr: true },
                    b'\n' => {
                        self.state = ChunkState::Size {
                            value: 0,
                            digits: 0,
                            ext: false,
                        }
                    }
                    _ => {
                        return Err(NtripError::BadChunk {
                            reason: "chunk data not followed by a line end",
                        });
                    }
                },
                ChunkState::Trailer { line } => match b {
                    b'\n' if line == 0 => self.state = ChunkState::Ended,
                    b'\n' => self.state = ChunkState::Trailer { line: 0 },
                    b'\r' => {}
                    _ if line >= MAX_CHUNK_LINE => {
                        return Err(NtripError::BadChunk {
                            reason: "trailer line too long",
                        });
                    }
                    _ => self.state = ChunkState::Trailer { line: line + 1 },
                },
            }
            i += 1;
        }
        Ok(if self.state == ChunkState::Ended {
            StreamState::Ended
        } else {
            StreamState::Open
        })
    }
}

/// The GGA fix-quality field (NMEA 0183 GGA field 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GgaQuality {
    Invalid = 0,
    Gps = 1,
    Dgps = 2,
    Pps = 3,
    RtkFixed = 4,
    RtkFloat = 5,
    DeadReckoning = 6,
    Manual = 7,
    Simulation = 8,
}

impl GgaQuality {
    /// Maps MAVLink's GPS_FIX_TYPE (GPS_RAW_INT.fix_type) to GGA quality: 0–1 no fix, 2–3 GPS,
    /// 4 DGPS, 5 RTK float, 6 RTK fixed, 7 static (manual), 8 PPP (reported as GPS).
    pub fn from_mavlink_fix_type(fix_type: u8) -> Self {
        match fix_type {
            2 | 3 | 8 => Self::Gps,
            4 => Self::Dgps,
            5 => Self::RtkFloat,
            6 => Self::RtkFixed,
            7 => Self::Manual,
            _ => Self::Invalid,
        }
    }
}

/// A position for a GGA sentence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GgaFix {
    /// UTC time of the fix, seconds since midnight (0 to 86400).
    pub utc_seconds_of_day: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub quality: GgaQuality,
    /// Satellites used (capped at 99 in the sentence).
    pub satellites: u8,
    pub hdop: f64,
    /// Altitude above mean sea level.
    pub altitude_msl_m: f64,
    /// Geoid height above the WGS-84 ellipsoid.
    pub geoid_separation_m: f64,
}

/// The NMEA checksum: the xor of the bytes between '$' and '*'.
pub fn nmea_checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |c, b| c ^ b)
}

/// `ddmm.mmmmm` (or `dddmm.mmmmm` with `deg_digits` 3) and the hemisphere letter.
fn nmea_angle(value: f64, deg_digits: usize, pos: char, neg: char) -> (String, char) {
    // Work in integer 1e-5 minutes so rounding can never print "60.00000" minutes.
    let units = (value.abs() * 60.0 * 1e5).round() as u64;
    let deg = units / 6_000_000;
    let minutes = (units % 6_000_000) / 100_000;
    let frac = units % 100_000;
    let hemisphere = if value < 0.0 { neg } else { pos };
    (
        format!("{deg:0deg_digits$}{minutes:02}.{frac:05}"),
        hemisphere,
    )
}

/// A `$GPGGA` sentence with checksum and CRLF, for VRS casters.
pub fn gga_sentence(fix: &GgaFix) -> Result<String, NtripError> {
    let finite_in = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
    if !finite_in(fix.lat_deg, -90.0, 90.0) {
        return Err(NtripError::BadGga { field: "lat_deg" });
    }
    if !finite_in(fix.lon_deg, -180.0, 180.0) {
        return Err(NtripError::BadGga { field: "lon_deg" });
    }
    if !finite_in(fix.utc_seconds_of_day, 0.0, 86_400.0) {
        return Err(NtripError::BadGga {
            field: "utc_seconds_of_day",
        });
    }
    if !finite_in(fix.hdop, 0.0, 99.9) {
        return Err(NtripError::BadGga { field: "hdop" });
    }
    if !finite_in(fix.altitude_msl_m, -1e5, 1e6) {
        return Err(NtripError::BadGga {
            field: "altitude_msl_m",
        });
    }
    if !finite_in(fix.geoid_separation_m, -1e3, 1e3) {
        return Err(NtripError::BadGga {
            field: "geoid_separation_m",
        });
    }
    let centis = ((fix.utc_seconds_of_day * 100.0).round() as u64) % 8_640_000;
    let (h, m, s, cs) = (
        centis / 360_000,
        (centis / 6_000) % 60,
        (centis / 100) % 60,
        centis % 100,
    );
    let (lat, ns) = nmea_angle(fix.lat_deg, 2, 'N', 'S');
    let (lon, ew) = nmea_angle(fix.lon_deg, 3, 'E', 'W');
    let body = format!(
        "GPGGA,{h:02}{m:02}{s:02}.{cs:02},{lat},{ns},{lon},{ew},{q},{sats:02},{hdop:.1},{alt:.3},M,{sep:.3},M,,",
        q = fix.quality as u8,
        sats = fix.satellites.min(99),
        hdop = fix.hdop,
        alt = fix.altitude_msl_m,
        sep = fix.geoid_separation_m,
    );
    let checksum = nmea_checksum(body.as_bytes());
    Ok(format!("${body}*{checksum:02X}\r\n"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (input, want) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(input.as_bytes()), want);
        }
    }

    #[test]
    fn angles_never_print_sixty_minutes() {
        assert_eq!(nmea_angle(47.999_999_999, 2, 'N', 'S').0, "4800.00000");
        assert_eq!(nmea_angle(-8.5, 3, 'E', 'W'), ("00830.00000".into(), 'W'));
    }
}
