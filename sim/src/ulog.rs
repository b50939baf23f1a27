//! A ULog writer: PX4's self-describing flight-log format, as the PX4 dev guide's "ULog File
//! Format" page specifies it (version 1), so that pyulog, PlotJuggler and Flight Review read what
//! the simulated vehicle logs.
//!
//! What it owns: the byte layout. A file is the 16-byte header (magic `ULog` 0x01 0x12 0x35,
//! version 1, start timestamp in µs), then the flag-bits message `B` (which must follow the
//! header), the definitions section (formats `F`, information `I`, parameters `P`), then the data
//! section (subscriptions `A`, data `D`, logged strings `L`; parameter changes `P` may also come
//! there). Every message is a 3-byte header — `u16` payload size, `u8` type — and its payload, all
//! little-endian, fields packed without padding in the order the format lists them.
//!
//! Pure: bytes in memory, no file or clock; the caller gives every timestamp. Errors instead of
//! panics for anything a caller could get wrong (unknown format, a record of the wrong size, a
//! definition after data started, a message above 65 535 bytes).
//!
//! Known limits: no appended data (incompatible flag 0), no default-parameter `Q`, multi-info `M`,
//! tagged logging `C`, sync `S` or dropout `O` messages, no nested-type resolution beyond summing
//! the sizes of formats defined earlier.

use std::collections::HashMap;

/// The file magic: "ULog" then 0x01 0x12 0x35 (dev guide, header section).
pub const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
/// The file-format version this writer produces (dev guide: "currently 1").
pub const VERSION: u8 = 1;

/// What a caller can get wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ULogError {
    #[error("format {name:?} is already defined")]
    DuplicateFormat { name: String },
    #[error("format {name:?}: bad field {field:?}")]
    BadField { name: String, field: String },
    #[error("format {name:?} is not defined")]
    UnknownFormat { name: String },
    #[error("no subscription with msg_id {msg_id}")]
    UnknownMsgId { msg_id: u16 },
    #[error("record for {name:?} is {got} bytes, its format says {expected}")]
    WrongSize {
        name: String,
        got: usize,
        expected: usize,
    },
    #[error("{kind} message after the data section started")]
    DefinitionAfterData { kind: char },
    #[error("{kind} message of {len} bytes exceeds the 65535-byte limit")]
    TooLong { kind: char, len: usize },
    #[error("key {key:?} is longer than 255 bytes")]
    KeyTooLong { key: String },
}

/// A log string's level: the Linux kernel's, as ASCII digits (dev guide, 'L' message).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    Emerg,
    Alert,
    Crit,
    Err,
    Warning,
    Notice,
    Info,
    Debug,
}

impl LogLevel {
    fn byte(self) -> u8 {
        b'0' + self as u8
    }
}

/// The size in bytes of one primitive type name (dev guide, "Data types").
fn primitive_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "int8_t" | "uint8_t" | "bool" | "char" => 1,
        "int16_t" | "uint16_t" => 2,
        "int32_t" | "uint32_t" | "float" => 4,
        "int64_t" | "uint64_t" | "double" => 8,
        _ => return None,
    })
}

/// A record payload under construction: fields appended little-endian, packed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record(Vec<u8>);

impl Record {
    pub fn new() -> Self {
        Self(Vec::with_capacity(64))
    }
    pub fn u64(mut self, v: u64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u16(mut self, v: u16) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    pub fn bool(self, v: bool) -> Self {
        self.u8(u8::from(v))
    }
    pub fn f32(mut self, v: f32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32s(mut self, vs: &[f32]) -> Self {
        for v in vs {
            self.0.extend_from_slice(&v.to_le_bytes());
        }
        self
    }
    pub fn bytes(&self) -> &[u8] {
        &self.0
    }
}

/// Writes one ULog file into memory.
#[derive(Debug, Clone)]
pub struct ULogWriter {
    buf: Vec<u8>,
    /// Format name → payload size of one record.
    formats: HashMap<String, usize>,
    /// msg_id → (format name, record size); ids are handed out in order from 0.
    subscriptions: Vec<(String, usize)>,
    data_started: bool,
}

impl ULogWriter {
    /// The header and the flag-bits message; `start_us` is the header's timestamp (µs since the
    /// vehicle booted, as PX4's logger writes it).
    pub fn new(start_us: u64) -> Self {
        let mut buf = Vec::with_capacity(64 * 1024);
        buf.extend_from_slice(&MAGIC);
        buf.push(VERSION);
        buf.extend_from_slice(&start_us.to_le_bytes());
        // Flag bits: compat_flags[8], incompat_flags[8], appended_offsets[3] (u64): all zero —
        // no default parameters, no appended data.
        let flags = [0u8; 8 + 8 + 24];
        let mut w = Self {
            buf,
            formats: HashMap::new(),
            subscriptions: Vec::new(),
            data_started: false,
        };
        // 40 bytes always fit the u16 size.
        let _ = w.message(b'B', &flags);
        w
    }

    fn message(&mut self, kind: u8, payload: &[u8]) -> Result<(), ULogError> {
        let len = u16::try_from(payload.len()).map_err(|_| ULogError::TooLong {
            kind: char::from(kind),
            len: payload.len(),
        })?;
        self.buf.extend_from_slice(&len.to_le_bytes());
        self.buf.push(kind);
        self.buf.extend_from_slice(payload);
        Ok(())
    }

    fn definition(&self, kind: u8) -> Result<(), ULogError> {
        if self.data_started {
            Err(ULogError::DefinitionAfterData {
                kind: char::from(kind),
            })
        } else {
            Ok(())
        }
    }

    /// Defines a format `F`: `fields` as the dev guide writes them, `"uint64_t timestamp;float
    /// x;float[4] q;"` (the trailing `;` optional). Returns the record size.
    pub fn format(&mut self, name: &str, fields: &str) -> Result<usize, ULogError> {
        self.definition(b'F')?;
        if self.formats.contains_key(name) {
            return Err(ULogError::DuplicateFormat { name: name.into() });
        }
        let bad = |field: &str| ULogError::BadField {
            name: name.into(),
            field: field.into(),
        };
        let mut size = 0usize;
        let mut canonical = String::with_capacity(fields.len() + 1);
        for field in fields.split(';').map(str::trim).filter(|f| !f.is_empty()) {
            let (ty, fname) = field.split_once(' ').ok_or_else(|| bad(field))?;
            if fname.is_empty() || fname.contains(|c: char| c.is_whitespace() || c == ':') {
                return Err(bad(field));
            }
            let (base, count) = match ty.split_once('[') {
                Some((base, rest)) => {
                    let n: usize = rest
                        .strip_suffix(']')
                        .and_then(|n| n.parse().ok())
                        .filter(|n| *n > 0)
                        .ok_or_else(|| bad(field))?;
                    (base, n)
                }
                None => (ty, 1),
            };
            let one = primitive_size(base)
                .or_else(|| self.formats.get(base).copied())
                .ok_or_else(|| bad(field))?;
            size += one * count;
            canonical.push_str(field);
            canonical.push(';');
        }
        let text = format!("{name}:{canonical}");
        self.message(b'F', text.as_bytes())?;
        self.formats.insert(name.into(), size);
        Ok(size)
    }

    fn key_value(&mut self, kind: u8, key: &str, value: &[u8]) -> Result<(), ULogError> {
        let key_len =
            u8::try_from(key.len()).map_err(|_| ULogError::KeyTooLong { key: key.into() })?;
        let mut payload = Vec::with_capacity(1 + key.len() + value.len());
        payload.push(key_len);
        payload.extend_from_slice(key.as_bytes());
        payload.extend_from_slice(value);
        self.message(kind, &payload)
    }

    /// An information message `I` holding a string (`char[len] key`).
    pub fn info_str(&mut self, key: &str, value: &str) -> Result<(), ULogError> {
        self.definition(b'I')?;
        self.key_value(
            b'I',
            &format!("char[{}] {key}", value.len()),
            value.as_bytes(),
        )
    }

    /// An information message `I` holding an `int32_t`.
    pub fn info_i32(&mut self, key: &str, value: i32) -> Result<(), ULogError> {
        self.definition(b'I')?;
        self.key_value(b'I', &format!("int32_t {key}"), &value.to_le_bytes())
    }

    /// An information message `I` holding a `uint32_t`.
    pub fn info_u32(&mut self, key: &str, value: u32) -> Result<(), ULogError> {
        self.definition(b'I')?;
        self.key_value(b'I', &format!("uint32_t {key}"), &value.to_le_bytes())
    }

    /// A parameter `P` of type float (allowed in both sections: in the data section it records
    /// a change).
    pub fn param_f32(&mut self, name: &str, value: f32) -> Result<(), ULogError> {
        self.key_value(b'P', &format!("float {name}"), &value.to_le_bytes())
    }

    /// A parameter `P` of type int32.
    pub fn param_i32(&mut self, name: &str, value: i32) -> Result<(), ULogError> {
        self.key_value(b'P', &format!("int32_t {name}"), &value.to_le_bytes())
    }

    /// Subscribes `A` to a defined format (instance `multi_id`); returns the msg_id its data
    /// messages carry. Starts the data section.
    pub fn add_logged(&mut self, format: &str, multi_id: u8) -> Result<u16, ULogError> {
        let size = *self
            .formats
            .get(format)
            .ok_or_else(|| ULogError::UnknownFormat {
                name: format.into(),
            })?;
        let msg_id = u16::try_from(self.subscriptions.len()).map_err(|_| ULogError::TooLong {
            kind: 'A',
            len: self.subscriptions.len(),
        })?;
        let mut payload = Vec::with_capacity(3 + format.len());
        payload.push(multi_id);
        payload.extend_from_slice(&msg_id.to_le_bytes());
        payload.extend_from_slice(format.as_bytes());
        self.message(b'A', &payload)?;
        self.subscriptions.push((format.into(), size));
        self.data_started = true;
        Ok(msg_id)
    }

    /// A data message `D`: `record` must be exactly the subscribed format's size.
    pub fn data(&mut self, msg_id: u16, record: &Record) -> Result<(), ULogError> {
        let (name, expected) = self
            .subscriptions
            .get(usize::from(msg_id))
            .ok_or(ULogError::UnknownMsgId { msg_id })?;
        if record.0.len() != *expected {
            return Err(ULogError::WrongSize {
                name: name.clone(),
                got: record.0.len(),
                expected: *expected,
            });
        }
        let mut payload = Vec::with_capacity(2 + record.0.len());
        payload.extend_from_slice(&msg_id.to_le_bytes());
        payload.extend_from_slice(&record.0);
        self.data_started = true;
        self.message(b'D', &payload)
    }

    /// A logged string `L` (what PX4_INFO/PX4_WARN and mavlink_log write).
    pub fn log(&mut self, level: LogLevel, timestamp_us: u64, text: &str) -> Result<(), ULogError> {
        let mut payload = Vec::with_capacity(9 + text.len());
        payload.push(level.byte());
        payload.extend_from_slice(&timestamp_us.to_le_bytes());
        payload.extend_from_slice(text.as_bytes());
        self.data_started = true;
        self.message(b'L', &payload)
    }

    pub fn len(&self) -> usize {
        self.buf.len()
    }

    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_and_flag_bits_are_the_documented_bytes() {
        let w = ULogWriter::new(0x0102_0304_0506_0708);
        let b = w.bytes();
        #[rustfmt::skip]
        let want: Vec<u8> = [
            // Magic "ULog" 0x01 0x12 0x35.
            &[0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35][..],
            // Version 1.
            &[0x01],
            // Timestamp, u64 little-endian.
            &[0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01],
            // Message header: msg_size 40 (u16 LE), msg_type 'B' (0x42).
            &[0x28, 0x00, 0x42],
            // compat_flags[8]: none.
            &[0; 8],
            // incompat_flags[8]: none (no appended data).
            &[0; 8],
            // appended_offsets[3]: zero.
            &[0; 24],
        ]
        .concat();
        assert_eq!(b, &want[..]);
        assert_eq!(b.len(), 16 + 3 + 40);
    }

    #[test]
    fn a_format_definition_is_name_colon_fields_with_its_size_header() {
        let mut w = ULogWriter::new(0);
        let start = w.len();
        let size = w
            .format("att", "uint64_t timestamp;float[4] q;uint8_t n")
            .unwrap();
        assert_eq!(size, 8 + 16 + 1);
        let text = b"att:uint64_t timestamp;float[4] q;uint8_t n;";
        let mut want = vec![
            // msg_size: the text's length, u16 LE.
            text.len() as u8,
            0x00,
            // msg_type 'F'.
            b'F',
        ];
        want.extend_from_slice(text);
        assert_eq!(&w.bytes()[start..], &want[..]);
    }

    #[test]
    fn info_parameter_subscription_data_and_logging_messages_encode_as_documented() {
        let mut w = ULogWriter::new(0);
        w.format("t", "uint64_t timestamp;float x").unwrap();
        let a = w.len();
        w.info_str("sys_name", "PX4").unwrap();
        #[rustfmt::skip]
        let info: &[u8] = &[
            // msg_size 1 + 16 + 3 = 20, type 'I'.
            20, 0, b'I',
            // key_len 16: "char[3] sys_name".
            16,
            b'c', b'h', b'a', b'r', b'[', b'3', b']', b' ',
            b's', b'y', b's', b'_', b'n', b'a', b'm', b'e',
            // value: "PX4", no terminating NUL.
            b'P', b'X', b'4',
        ];
        assert_eq!(&w.bytes()[a..], info);
        let b = w.len();
        w.param_i32("SYS_AUTOSTART", 4001).unwrap();
        #[rustfmt::skip]
        let param: &[u8] = &[
            // msg_size 1 + 21 + 4 = 26, type 'P'.
            26, 0, b'P',
            // key_len 21: "int32_t SYS_AUTOSTART".
            21,
            b'i', b'n', b't', b'3', b'2', b'_', b't', b' ',
            b'S', b'Y', b'S', b'_', b'A', b'U', b'T', b'O', b'S', b'T', b'A', b'R', b'T',
            // 4001 = 0x0FA1, i32 LE.
            0xa1, 0x0f, 0x00, 0x00,
        ];
        assert_eq!(&w.bytes()[b..], param);
        let c = w.len();
        let id = w.add_logged("t", 0).unwrap();
        assert_eq!(id, 0);
        #[rustfmt::skip]
        let add: &[u8] = &[
            // msg_size 1 + 2 + 1 = 4, type 'A'.
            4, 0, b'A',
            // multi_id 0, msg_id 0 (u16 LE), message_name "t".
            0, 0, 0, b't',
        ];
        assert_eq!(&w.bytes()[c..], add);
        let d = w.len();
        w.data(id, &Record::new().u64(1).f32(-2.0)).unwrap();
        #[rustfmt::skip]
        let data: &[u8] = &[
            // msg_size 2 + 8 + 4 = 14, type 'D'.
            14, 0, b'D',
            // msg_id 0.
            0, 0,
            // timestamp 1, u64 LE.
            1, 0, 0, 0, 0, 0, 0, 0,
            // x = -2.0f32 = 0xC0000000, LE.
            0x00, 0x00, 0x00, 0xc0,
        ];
        assert_eq!(&w.bytes()[d..], data);
        let e = w.len();
        w.log(LogLevel::Info, 2, "hi").unwrap();
        #[rustfmt::skip]
        let log: &[u8] = &[
            // msg_size 1 + 8 + 2 = 11, type 'L'.
            11, 0, b'L',
            // log_level INFO is ASCII '6'.
            b'6',
            // timestamp 2.
            2, 0, 0, 0, 0, 0, 0, 0,
            b'h', b'i',
        ];
        assert_eq!(&w.bytes()[e..], log);
    }

    #[test]
    fn mistakes_are_errors_not_corrupt_files() {
        let mut w = ULogWriter::new(0);
        assert!(matches!(
            w.format("x", "float"),
            Err(ULogError::BadField { .. })
        ));
        assert!(matches!(
            w.format("x", "vec3 v"),
            Err(ULogError::BadField { .. })
        ));
        assert!(matches!(
            w.format("x", "float[0] v"),
            Err(ULogError::BadField { .. })
        ));
        w.format("v", "float x;float y").unwrap();
        // A nested type sums the earlier format's size.
        assert_eq!(w.format("n", "uint64_t timestamp;v[2] p").unwrap(), 8 + 16);
        assert!(matches!(
            w.format("v", "float x"),
            Err(ULogError::DuplicateFormat { .. })
        ));
        assert!(matches!(
            w.add_logged("nope", 0),
            Err(ULogError::UnknownFormat { .. })
        ));
        let id = w.add_logged("v", 0).unwrap();
        assert!(matches!(
            w.data(id, &Record::new().f32(1.0)),
            Err(ULogError::WrongSize {
                got: 4,
                expected: 8,
                ..
            })
        ));
        assert!(matches!(
            w.data(7, &Record::new()),
            Err(ULogError::UnknownMsgId { msg_id: 7 })
        ));
        assert!(matches!(
            w.format("late", "float x"),
            Err(ULogError::DefinitionAfterData { kind: 'F' })
        ));
        assert!(matches!(
            w.info_str("late", "x"),
            Err(ULogError::DefinitionAfterData { kind: 'I' })
        ));
        let long = "x".repeat(70_000);
        assert!(matches!(
            w.log(LogLevel::Info, 0, &long),
            Err(ULogError::TooLong { kind: 'L', .. })
        ));
    }
}
