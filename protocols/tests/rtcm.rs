//! RTCM3 framing, GPS_RTCM_DATA fragmenting and the NTRIP handshake: golden vectors, interop with
//! pyrtcm (frames), pymavlink (GPS_RTCM_DATA, reassembled by PX4's rules in Python) and pynmeagps
//! (GGA), and property tests that random input never panics the parsers.

use std::time::Duration;

use mavlink::dialects::common::{GPS_RTCM_DATA_DATA, MavMessage};
use parcelgcs_protocols::ntrip::{
    self, BodyDecoder, ChunkedDecoder, Credentials, GgaFix, GgaQuality, Handshake, NtripError,
    NtripVersion, Protocol, Request, StreamState,
};
use parcelgcs_protocols::rtcm::bits::BitWriter;
use parcelgcs_protocols::rtcm::gps_rtcm::{Flags, Fragmenter, Reassembler};
use parcelgcs_protocols::rtcm::messages::{Msm, MsmCell, MsmSatellite, StationArp};
use parcelgcs_protocols::rtcm::{
    Constellation, Frame, FrameError, Framer, MessageType, encode_frame,
};
use proptest::prelude::*;

use crate::common::run_python;

// ---------------------------------------------------------------------------------------------
// Test data
// ---------------------------------------------------------------------------------------------

/// A small deterministic generator (xorshift64*), so no test depends on a random seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

fn station() -> StationArp {
    StationArp {
        station_id: 2003,
        itrf_year: 0,
        gps: true,
        glonass: true,
        galileo: true,
        non_physical: false,
        single_receiver_oscillator: true,
        quarter_cycle: 0,
        ecef_m: [4_027_893.671_9, 307_045.906_4, 4_919_475.170_4],
        antenna_height_m: None,
    }
}

/// An MSM of `nsat` satellites on two signals, one cell missing, with values spread over each
/// field's range so sign and width errors would show.
fn msm(constellation: Constellation, level: u8, signals: [u8; 2], nsat: u8) -> Msm {
    let msm7 = level == 7;
    let satellites: Vec<MsmSatellite> = (0..nsat)
        .map(|i| MsmSatellite {
            id: 2 + 2 * i,
            rough_range_ms: 64 + i,
            extended_info: if msm7 { i % 14 } else { 0 },
            rough_range_mod_ms: 100 + 37 * u16::from(i),
            rough_phase_range_rate: if msm7 { -800 + 150 * i16::from(i) } else { 0 },
        })
        .collect();
    let mut cells = Vec::new();
    for (si, s) in satellites.iter().enumerate() {
        for (gi, &signal) in signals.iter().enumerate() {
            if si == 1 && gi == 1 {
                continue; // the second satellite lacks the second signal
            }
            let k = (si * 2 + gi) as i32;
            cells.push(MsmCell {
                satellite: s.id,
                signal,
                fine_pseudorange: if msm7 {
                    -300_000 + 35_000 * k
                } else {
                    -9000 + 1100 * k
                },
                fine_phase_range: if msm7 {
                    -4_000_000 + 390_000 * k
                } else {
                    -1_000_000 + 99_000 * k
                },
                lock_time: if msm7 {
                    500 + k as u16
                } else {
                    (k % 16) as u16
                },
                half_cycle: k % 3 == 0,
                cnr: if msm7 {
                    640 + k as u16
                } else {
                    40 + (k % 10) as u16
                },
                fine_phase_range_rate: if msm7 { -1200 + 130 * k as i16 } else { 0 },
            });
        }
    }
    Msm {
        constellation,
        level,
        station_id: 2003,
        epoch_time: 345_600_000, // 96 h into the week, in ms; fits the 30-bit field
        multiple_message: level == 4,
        iods: 3,
        clock_steering: 1,
        external_clock: 0,
        smoothing: false,
        smoothing_interval: 0,
        satellites,
        signals: signals.to_vec(),
        cells,
    }
}

/// The RTK set: 1005, 1006, MSM4 and MSM7 of GPS, GLONASS, Galileo and BeiDou, 1230, 4072.
fn rtk_bodies() -> Vec<Vec<u8>> {
    let mut bodies = vec![
        station().encode().unwrap(),
        StationArp {
            antenna_height_m: Some(1.2345),
            ..station()
        }
        .encode()
        .unwrap(),
    ];
    for (c, signals, nsat) in [
        (Constellation::Gps, [2, 15], 10),
        (Constellation::Glonass, [2, 8], 8),
        (Constellation::Galileo, [2, 15], 9),
        (Constellation::Beidou, [2, 14], 12),
    ] {
        for level in [4, 7] {
            bodies.push(msm(c, level, signals, nsat).encode().unwrap());
        }
    }
    bodies.push(glonass_biases_1230());
    bodies.push(ublox_4072(200));
    bodies
}

/// 1230 (RTCM 10403.3 table 3.5-101): number, station, DF421 bias indicator, 3 reserved bits,
/// DF422 mask of the four signals, then a 16-bit signed bias (0.02 m) per signal in the mask.
fn glonass_biases_1230() -> Vec<u8> {
    let mut w = BitWriter::new();
    w.put_u(1230, 12).unwrap();
    w.put_u(2003, 12).unwrap();
    w.put_bool(true);
    w.put_u(0, 3).unwrap();
    w.put_u(0b1111, 4).unwrap();
    for bias in [-120i64, 45, 3000, -32000] {
        w.put_i(bias, 16).unwrap();
    }
    w.into_bytes()
}

/// 4072 (u-blox proprietary): number, 12-bit sub-type 0, then `extra` opaque bytes.
fn ublox_4072(extra: usize) -> Vec<u8> {
    let mut w = BitWriter::new();
    w.put_u(4072, 12).unwrap();
    w.put_u(0, 12).unwrap();
    let mut body = w.into_bytes();
    body.extend(Rng(4072).bytes(extra));
    body
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
        .collect()
}

fn frames_of(framer: &mut Framer) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    while let Some(f) = framer.next_frame() {
        out.push(f.as_bytes().to_vec());
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Golden frames
// ---------------------------------------------------------------------------------------------

/// Message 1005 of station 2003 at ECEF (4027893.6719, 307045.9064, 4919475.1704) m, built bit by
/// bit in Python and checked by pyrtcm when this vector was made.
const GOLDEN_1005: [u8; 25] = [
    0xD3, // preamble
    0x00, // 6 reserved bits 000000, length bits 9-8 = 00
    0x13, // length bits 7-0: 19 payload bytes (152 bits)
    0x3E, // DF002 message number 1005 = 0x3ED: bits 11-4 (0011 1110)
    0xD7, // DF002 bits 3-0 (1101) | DF003 station 2003 = 0x7D3: bits 11-8 (0111)
    0xD3, // DF003 bits 7-0 (1101 0011)
    0x03, // DF021 ITRF year 000000 | DF022 GPS 1 | DF023 GLONASS 1
    0x89, // DF024 Galileo 1 | DF141 physical station 0 | DF025 ECEF-X bits 37-32 (001001)
    0x60, 0xCF, 0xCC, 0x8F, // DF025 bits 31-0: X = 40278936719 x 0.1 mm
    0x80, // DF142 single oscillator 1 | DF001 reserved 0 | DF026 ECEF-Y bits 37-32 (000000)
    0xB7, 0x03, 0x7C, 0xB8, // DF026 bits 31-0: Y = 3070459064 x 0.1 mm
    0x0B, // DF364 quarter cycle 00 | DF027 ECEF-Z bits 37-32 (001011)
    0x74, 0x3C, 0x56, 0xD8, // DF027 bits 31-0: Z = 49194751704 x 0.1 mm
    0x69, 0xA1, 0xE2, // CRC-24Q over the 22 bytes above
];

/// The empty frame some casters send as a keep-alive: preamble, length 0, CRC-24Q 0x47EA4B.
const GOLDEN_EMPTY: [u8; 6] = [0xD3, 0x00, 0x00, 0x47, 0xEA, 0x4B];

#[test]
fn the_1005_encoder_reproduces_the_golden_frame() {
    let body = station().encode().unwrap();
    assert_eq!(encode_frame(&body).unwrap(), GOLDEN_1005);
    let frame = Frame::parse(&GOLDEN_1005).unwrap();
    assert_eq!(frame.message_number(), Some(1005));
    assert_eq!(frame.message_type(), Some(MessageType::StationArp));
    let back = StationArp::decode(frame.payload()).unwrap();
    assert_eq!(back.station_id, 2003);
    assert!((back.ecef_m[2] - 4_919_475.170_4).abs() < 1e-6);
}

#[test]
fn the_empty_frame_is_the_known_keepalive() {
    assert_eq!(encode_frame(&[]).unwrap(), GOLDEN_EMPTY);
    let frame = Frame::parse(&GOLDEN_EMPTY).unwrap();
    assert_eq!(
        frame.message_number(),
        None,
        "no payload, no message number"
    );
}

#[test]
fn a_flipped_bit_fails_the_crc_and_counts() {
    let mut bad = GOLDEN_1005;
    bad[10] ^= 0x04;
    assert!(matches!(Frame::parse(&bad), Err(FrameError::BadCrc { .. })));
    let mut framer = Framer::new();
    framer.push(&bad);
    framer.push(&GOLDEN_EMPTY);
    assert_eq!(frames_of(&mut framer), vec![GOLDEN_EMPTY.to_vec()]);
    let s = framer.stats();
    assert_eq!(s.crc_failures, 1);
    assert_eq!(
        s.discarded_bytes,
        bad.len() as u64,
        "the corrupted frame is discarded whole"
    );
}

#[test]
fn oversized_payloads_are_refused_by_the_encoder() {
    assert!(encode_frame(&[0u8; 1023]).is_ok());
    assert!(encode_frame(&[0u8; 1024]).is_err());
}

#[test]
fn reserved_bits_are_ignored_like_px4_does() {
    let mut frame = encode_frame(&[0x3E, 0xD0]).unwrap();
    frame[1] |= 0xFC;
    // The CRC covers the reserved bits: recompute it for the altered header.
    let crc = parcelgcs_protocols::rtcm::crc24q(&frame[..frame.len() - 3]);
    let n = frame.len();
    frame[n - 3..].copy_from_slice(&[(crc >> 16) as u8, (crc >> 8) as u8, crc as u8]);
    let mut framer = Framer::new();
    framer.push(&frame);
    assert_eq!(framer.next_frame().unwrap().message_number(), Some(1005));
}

#[test]
fn a_false_preamble_does_not_hold_back_the_next_frame() {
    // 0xD3 0x03 0xFF claims a 1023-byte frame; the real frame after it must come out at once.
    let mut framer = Framer::new();
    framer.push(&[0x00, 0xD3, 0x03, 0xFF, 0x12]);
    framer.push(&GOLDEN_1005);
    assert_eq!(frames_of(&mut framer), vec![GOLDEN_1005.to_vec()]);
    assert_eq!(framer.stats().discarded_bytes, 5);
    assert_eq!(framer.buffered(), 0);
}

// ---------------------------------------------------------------------------------------------
// pyrtcm interop
// ---------------------------------------------------------------------------------------------

/// Reads a stream of frames with pyrtcm (CRC validated, errors raised) and prints one JSON line
/// per message: identity, raw frame and the fields the test compares.
const PYRTCM_READ: &str = r#"
import sys, json
from pyrtcm import RTCMReader
from pyrtcm.rtcmtypes_core import VALCKSUM, ERR_RAISE
r = RTCMReader(sys.stdin.buffer, validate=VALCKSUM, quitonerror=ERR_RAISE)
for raw, msg in r:
    d = {"id": str(msg.identity), "raw": raw.hex()}
    for k in ("DF003", "DF025", "DF026", "DF027", "DF028", "NSat", "NSig", "NCell",
              "DF397_01", "DF398_01", "DF399_01", "DF405_01", "DF406_01", "DF407_01",
              "DF408_01", "DF404_01", "DF400_01", "DF401_01", "DF403_02", "DF423", "DF426"):
        if hasattr(msg, k):
            d[k] = getattr(msg, k)
    print(json.dumps(d))
"#;

fn json_field(line: &str, key: &str) -> Option<f64> {
    let pat = format!("\"{key}\": ");
    let at = line.find(&pat)? + pat.len();
    let rest = &line[at..];
    let end = rest.find([',', '}']).unwrap_or(rest.len());
    rest[..end].trim().trim_matches('"').parse().ok()
}

fn json_str<'a>(line: &'a str, key: &str) -> &'a str {
    let pat = format!("\"{key}\": \"");
    let at = line.find(&pat).unwrap() + pat.len();
    let rest = &line[at..];
    &rest[..rest.find('"').unwrap()]
}

#[test]
fn pyrtcm_parses_every_frame_we_emit() {
    let bodies = rtk_bodies();
    let frames: Vec<Vec<u8>> = bodies.iter().map(|b| encode_frame(b).unwrap()).collect();
    assert!(
        frames.iter().filter(|f| f.len() > 180).count() >= 4,
        "the MSM7 frames exceed one GPS_RTCM_DATA"
    );
    let stream: Vec<u8> = frames.concat();
    let out = run_python(PYRTCM_READ, &stream);
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines.len(),
        frames.len(),
        "pyrtcm read every frame:\n{text}"
    );
    for (line, frame) in lines.iter().zip(&frames) {
        let number = Frame::parse(frame).unwrap().message_number().unwrap();
        assert_eq!(json_str(line, "id"), number.to_string());
        assert_eq!(json_str(line, "raw"), hex(frame), "pyrtcm saw our bytes");
    }
    // 1005 and 1006: coordinates to 0.1 mm, the antenna height.
    assert!((json_field(lines[0], "DF025").unwrap() - 4_027_893.671_9).abs() < 1e-6);
    assert!((json_field(lines[0], "DF026").unwrap() - 307_045.906_4).abs() < 1e-6);
    assert!((json_field(lines[0], "DF027").unwrap() - 4_919_475.170_4).abs() < 1e-6);
    assert_eq!(json_field(lines[0], "DF003"), Some(2003.0));
    assert!((json_field(lines[1], "DF028").unwrap() - 1.2345).abs() < 1e-6);
    // The MSMs: counts and the first cell's values in pyrtcm's scaled units.
    let mut i = 2;
    for (c, signals, nsat) in [
        (Constellation::Gps, [2, 15], 10),
        (Constellation::Glonass, [2, 8], 8),
        (Constellation::Galileo, [2, 15], 9),
        (Constellation::Beidou, [2, 14], 12),
    ] {
        for level in [4u8, 7] {
            let m = msm(c, level, signals, nsat);
            let line = lines[i];
            i += 1;
            assert_eq!(json_field(line, "NSat"), Some(f64::from(nsat)), "{line}");
            assert_eq!(json_field(line, "NCell"), Some(m.cells.len() as f64));
            let s0 = m.satellites[0];
            let c0 = m.cells[0];
            assert_eq!(
                json_field(line, "DF397_01"),
                Some(f64::from(s0.rough_range_ms))
            );
            let p2 = |e: i32| 2f64.powi(e);
            let close = |key: &str, want: f64| {
                let got = json_field(line, key).unwrap_or(f64::NAN);
                assert!(
                    (got - want).abs() <= want.abs() * 1e-9 + 1e-12,
                    "{key}: {got} vs {want}"
                );
            };
            close("DF398_01", f64::from(s0.rough_range_mod_ms) * p2(-10));
            if level == 7 {
                close("DF399_01", f64::from(s0.rough_phase_range_rate));
                close("DF405_01", f64::from(c0.fine_pseudorange) * p2(-29));
                close("DF406_01", f64::from(c0.fine_phase_range) * p2(-31));
                close("DF408_01", f64::from(c0.cnr) * p2(-4));
                close("DF404_01", f64::from(c0.fine_phase_range_rate) * 1e-4);
            } else {
                close("DF400_01", f64::from(c0.fine_pseudorange) * p2(-24));
                close("DF401_01", f64::from(c0.fine_phase_range) * p2(-29));
                close("DF403_02", f64::from(m.cells[1].cnr));
            }
        }
    }
    assert_eq!(json_str(lines[i], "id"), "1230");
    assert!((json_field(lines[i], "DF423").unwrap() - (-120.0 * 0.02)).abs() < 1e-9);
    assert_eq!(json_str(lines[i + 1], "id"), "4072");
}

/// Serialises frames with pyrtcm (it computes header and CRC) from our bodies plus random-sized
/// 4072 payloads up to the 1023-byte maximum, interleaves garbage full of false preambles, and
/// prints the stream's hex, then each frame's hex, one per line.
const PYRTCM_WRITE: &str = r#"
import sys, random
from pyrtcm import RTCMMessage
random.seed(20240611)
bodies = [bytes.fromhex(l) for l in sys.stdin.read().split()]
for n in (0, 1, 179, 500, 1020):  # 3 + 1020 = the 1023-byte maximum
    bodies.append(bytes([0xFE, 0x80, 0x00]) + bytes(random.getrandbits(8) for _ in range(n)))
frames = [RTCMMessage(payload=b).serialize() for b in bodies]
stream = bytearray()
for f in frames:
    k = random.choice((0, 1, 3, 17, 200))
    junk = bytearray(random.getrandbits(8) for _ in range(k))
    for _ in range(k // 8):
        # false preambles: 0xD3 followed by lengths both short and long
        at = random.randrange(len(junk))
        junk[at:at] = bytes([0xD3, random.getrandbits(2), random.getrandbits(8)])
    stream += junk + f
stream += bytes([0xD3, 0x01])
print(stream.hex())
for f in frames:
    print(f.hex())
"#;

#[test]
fn our_framer_recovers_every_frame_pyrtcm_serialises_between_garbage() {
    let input: String = rtk_bodies().iter().map(|b| hex(b) + "\n").collect();
    let out = run_python(PYRTCM_WRITE, input.as_bytes());
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    let stream = unhex(lines.next().unwrap());
    let want: Vec<Vec<u8>> = lines.map(unhex).collect();
    assert_eq!(want.len(), rtk_bodies().len() + 5);

    // Feed the stream in uneven chunks, as a serial port or socket delivers it.
    let mut rng = Rng(7);
    let mut framer = Framer::new();
    let mut got = Vec::new();
    let mut rest = &stream[..];
    while !rest.is_empty() {
        let n = (1 + rng.below(300) as usize).min(rest.len());
        framer.push(&rest[..n]);
        rest = &rest[n..];
        got.extend(frames_of(&mut framer));
    }
    for (i, w) in want.iter().enumerate() {
        assert!(got.contains(w), "frame {i} of {} bytes recovered", w.len());
    }
    assert_eq!(got.len(), want.len(), "every frame recovered");
    assert_eq!(got, want, "byte-exact and in order");
    let s = framer.stats();
    let frame_bytes: usize = want.iter().map(Vec::len).sum();
    assert_eq!(s.frame_bytes, frame_bytes as u64);
    assert_eq!(
        s.bytes_in,
        s.frame_bytes + s.discarded_bytes + framer.buffered() as u64,
        "every byte is accounted for"
    );
}

// ---------------------------------------------------------------------------------------------
// GPS_RTCM_DATA fragmenting
// ---------------------------------------------------------------------------------------------

const BOUNDARY_SIZES: [usize; 8] = [0, 179, 180, 181, 360, 720, 721, 1023];

#[test]
fn golden_flags_for_a_360_byte_frame_end_with_the_terminator() {
    let data = Rng(360).bytes(360);
    let msgs: Vec<GPS_RTCM_DATA_DATA> = Fragmenter::starting_at(5).fragment(&data).collect();
    let flags: Vec<(u8, u8)> = msgs.iter().map(|m| (m.flags, m.len)).collect();
    assert_eq!(
        flags,
        vec![
            (0x29, 180), // 00101 00 1: sequence 5, fragment 0, fragmented; 180 bytes
            (0x2B, 180), // 00101 01 1: sequence 5, fragment 1, fragmented; 180 bytes
            (0x2D, 0),   // 00101 10 1: sequence 5, fragment 2, fragmented; the empty terminator
        ]
    );
}

#[test]
fn golden_flags_around_the_fragment_boundaries() {
    let mut f = Fragmenter::starting_at(30);
    let flags = |f: &mut Fragmenter, n: usize| -> Vec<(u8, u8)> {
        f.fragment(&Rng(n as u64 + 1).bytes(n))
            .map(|m| (m.flags, m.len))
            .collect()
    };
    // 180 bytes: one unfragmented message, sequence 30 (11110 00 0).
    assert_eq!(flags(&mut f, 180), vec![(0xF0, 180)]);
    // 181 bytes: fragments 0 and 1 of sequence 31 (11111 0x 1).
    assert_eq!(flags(&mut f, 181), vec![(0xF9, 180), (0xFB, 1)]);
    // 720 bytes: four full fragments of sequence 0 after the wrap, no terminator.
    assert_eq!(
        flags(&mut f, 720),
        vec![(0x01, 180), (0x03, 180), (0x05, 180), (0x07, 180)]
    );
    // 721 bytes: QGC's way, five unfragmented chunks with sequences 1 to 5.
    assert_eq!(
        flags(&mut f, 721),
        vec![
            (0x08, 180),
            (0x10, 180),
            (0x18, 180),
            (0x20, 180),
            (0x28, 1)
        ]
    );
    // 0 bytes: nothing, and the sequence does not move.
    assert_eq!(flags(&mut f, 0), vec![]);
    assert_eq!(f.next_sequence(), 6);
}

/// What the fragmenter must deliver for `len` bytes: the data whole up to 720 bytes, in
/// 180-byte chunks above.
fn expected_deliveries(data: &[u8]) -> Vec<Vec<u8>> {
    match data.len() {
        0 => vec![],
        1..=720 => vec![data.to_vec()],
        _ => data.chunks(180).map(<[u8]>::to_vec).collect(),
    }
}

#[test]
fn boundary_sizes_fragment_and_reassemble_byte_exact() {
    let mut fragmenter = Fragmenter::new();
    let mut reassembler = Reassembler::new();
    for (k, &n) in BOUNDARY_SIZES.iter().enumerate() {
        let data = Rng(n as u64 + 11).bytes(n);
        let mut got = Vec::new();
        for (i, msg) in fragmenter.fragment(&data).enumerate() {
            let now = Duration::from_millis((k * 10 + i) as u64);
            if let Some(out) = reassembler.push(&msg, now).unwrap() {
                got.push(out.to_vec());
            }
        }
        assert_eq!(got, expected_deliveries(&data), "{n} bytes");
    }
    assert_eq!(reassembler.stats().dropped_partials, 0);
    assert_eq!(reassembler.stats().rejected, 0);
}

#[test]
fn rtcm_frames_of_every_payload_size_survive_the_round_trip() {
    let mut fragmenter = Fragmenter::new();
    let mut reassembler = Reassembler::new();
    let mut framer = Framer::new();
    let mut sent = 0;
    for payload_len in (0..=1023).step_by(7).chain([174, 175, 354, 714, 715, 1023]) {
        let mut body = ublox_4072(0);
        body.resize(payload_len.max(body.len()), 0x5A);
        body.truncate(payload_len);
        let frame = encode_frame(&body).unwrap();
        for msg in fragmenter.fragment(&frame) {
            if let Some(out) = reassembler.push(&msg, Duration::ZERO).unwrap() {
                framer.push(out);
            }
        }
        let got = frames_of(&mut framer);
        assert_eq!(got, vec![frame], "payload of {payload_len} bytes");
        sent += 1;
    }
    assert_eq!(framer.stats().frames, sent);
    assert_eq!(framer.stats().discarded_bytes, 0);
}

/// Decodes MAVLink v2 bytes with pymavlink and reassembles GPS_RTCM_DATA by PX4's rules
/// (src/lib/gnss/rtcm.cpp, GpsRtcmMessageAssembler), written afresh in Python; prints each
/// delivered buffer's hex on its own line ("-" for an empty one).
const PYMAVLINK_PX4: &str = r#"
import sys
from pymavlink.dialects.v20 import common as mavlink2
mav = mavlink2.MAVLink(None)
msgs = mav.parse_buffer(sys.stdin.buffer.read()) or []
slots = [None] * 4
seq = None
last = None
def reset():
    global slots, seq, last
    slots = [None] * 4; seq = None; last = None
for m in msgs:
    assert m.get_type() == "GPS_RTCM_DATA", m.get_type()
    data = bytes(m.data[:m.len])
    if not m.flags & 1:
        reset()
        print(data.hex() or "-")
        continue
    fid, s = (m.flags >> 1) & 3, m.flags >> 3
    short = len(data) < 180
    if seq != s:
        reset(); seq = s
    if last is not None and (fid > last or (fid < last and short)):
        reset(); continue
    if short and any(slots[i] is not None for i in range(fid + 1, 4)):
        reset(); continue
    if slots[fid] is not None and slots[fid] != data:
        reset(); seq = s
    slots[fid] = data
    if short or fid == 3:
        last = fid
    end = 3 if last is None else last
    if all(slots[i] is not None for i in range(end + 1)):
        print(b"".join(slots[: end + 1]).hex() or "-")
        reset()
"#;

fn mavlink_bytes(msgs: &[GPS_RTCM_DATA_DATA]) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, m) in msgs.iter().enumerate() {
        let header = mavlink::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: i as u8,
        };
        mavlink::write_v2_msg(&mut out, header, &MavMessage::GPS_RTCM_DATA(m.clone())).unwrap();
    }
    out
}

#[test]
fn pymavlink_reassembles_our_fragments_by_px4_rules_byte_exact() {
    let mut fragmenter = Fragmenter::starting_at(29); // crosses the 5-bit wrap
    let mut msgs = Vec::new();
    let mut want = Vec::new();
    for &n in &BOUNDARY_SIZES {
        let data = Rng(n as u64 + 99).bytes(n);
        msgs.extend(fragmenter.fragment(&data));
        want.extend(expected_deliveries(&data));
    }
    // Whole RTCM frames at the extremes of the 10-bit length: payloads of 0 and 1023 bytes.
    let mut frames = Vec::new();
    for payload_len in [0usize, 1023] {
        let mut body = ublox_4072(0);
        body.resize(payload_len.max(3), 0xA5);
        body.truncate(payload_len);
        let frame = encode_frame(&body).unwrap();
        msgs.extend(fragmenter.fragment(&frame));
        want.extend(expected_deliveries(&frame));
        frames.push(frame);
    }
    let out = run_python(PYMAVLINK_PX4, &mavlink_bytes(&msgs));
    let text = String::from_utf8(out.stdout).unwrap();
    let got: Vec<Vec<u8>> = text
        .lines()
        .map(|l| if l == "-" { vec![] } else { unhex(l) })
        .collect();
    assert_eq!(got.len(), want.len(), "deliveries:\n{text}");
    assert_eq!(got, want, "pymavlink + PX4 rules rebuild the bytes exactly");

    // Our reassembler agrees with the Python one message for message.
    let mut ours = Reassembler::new();
    let mine: Vec<Vec<u8>> = msgs
        .iter()
        .filter_map(|m| ours.push(m, Duration::ZERO).unwrap().map(<[u8]>::to_vec))
        .collect();
    assert_eq!(mine, got);

    // The vehicle side: what PX4 hands its GPS driver, through the framer, is the two frames.
    let mut framer = Framer::new();
    let tail: Vec<u8> = got[got.len() - 1 - frames[1].len().div_ceil(180)..].concat();
    framer.push(&tail);
    assert_eq!(frames_of(&mut framer), frames);
}

#[test]
fn a_missing_terminator_leaves_a_360_byte_frame_undelivered() {
    // The MAVROS/MAVSDK mistake: two full fragments and no empty third one.
    let data = Rng(1).bytes(360);
    let msgs: Vec<_> = Fragmenter::new().fragment(&data).take(2).collect();
    let mut r = Reassembler::new();
    for m in &msgs {
        assert_eq!(r.push(m, Duration::ZERO).unwrap(), None);
    }
    let flags = Flags::from_byte(msgs[1].flags);
    assert!(flags.fragmented && flags.fragment_id == 1 && flags.sequence == 0);
}

// ---------------------------------------------------------------------------------------------
// NTRIP
// ---------------------------------------------------------------------------------------------

const GGA: &str = "$GPGGA,123519.00,4807.03800,N,01131.00000,E,4,08,0.9,545.400,M,46.900,M,,*6C";

#[test]
fn the_v1_request_is_the_golden_text() {
    let req = Request {
        version: NtripVersion::V1,
        host: "127.0.0.1",
        port: 2101,
        mountpoint: "/BASE1",
        credentials: Some(Credentials {
            user: "user",
            password: "pass",
        }),
        user_agent: None,
        gga: Some(GGA),
    };
    let text = String::from_utf8(req.to_bytes().unwrap()).unwrap();
    let want = format!(
        "GET /BASE1 HTTP/1.0\r\n\
         User-Agent: {agent}\r\n\
         Authorization: Basic dXNlcjpwYXNz\r\n\
         \r\n\
         {GGA}\r\n",
        agent = ntrip::USER_AGENT
    );
    assert_eq!(text, want);
    assert!(ntrip::USER_AGENT.starts_with("NTRIP parcelgcs/"));
}

#[test]
fn the_v2_request_is_the_golden_text() {
    let req = Request {
        version: NtripVersion::V2,
        host: "caster.example",
        port: 2102,
        mountpoint: "RTK",
        credentials: Some(Credentials {
            user: "rover",
            password: "s3cr:t",
        }),
        user_agent: Some("rtk-relay/1"),
        gga: Some(GGA),
    };
    let text = String::from_utf8(req.to_bytes().unwrap()).unwrap();
    let want = format!(
        "GET /RTK HTTP/1.1\r\n\
         Host: caster.example:2102\r\n\
         Ntrip-Version: Ntrip/2.0\r\n\
         User-Agent: NTRIP rtk-relay/1\r\n\
         Authorization: Basic cm92ZXI6czNjcjp0\r\n\
         Ntrip-GGA: {GGA}\r\n\
         Connection: close\r\n\
         \r\n"
    );
    assert_eq!(text, want);
}

#[test]
fn requests_with_line_breaks_or_colon_users_are_refused() {
    let base = Request {
        version: NtripVersion::V2,
        host: "h",
        port: 1,
        mountpoint: "M",
        credentials: None,
        user_agent: None,
        gga: None,
    };
    for bad in [
        Request {
            mountpoint: "M\r\nX-Evil: 1",
            ..base
        },
        Request {
            mountpoint: "A B",
            ..base
        },
        Request { host: "", ..base },
        Request {
            credentials: Some(Credentials {
                user: "a:b",
                password: "c",
            }),
            ..base
        },
    ] {
        assert!(matches!(bad.to_bytes(), Err(NtripError::BadRequest { .. })));
    }
    let v6 = Request {
        host: "::1",
        ..base
    };
    let text = String::from_utf8(v6.to_bytes().unwrap()).unwrap();
    assert!(text.contains("Host: [::1]:1\r\n"), "{text}");
}

/// Feeds `reply` byte by byte, then as one push; both must agree.
fn handshake(reply: &[u8]) -> Result<(ntrip::Connected, Vec<u8>), NtripError> {
    let whole = {
        let mut h = Handshake::new();
        h.push(reply)
    };
    let mut h = Handshake::new();
    let mut bytewise = None;
    let mut data = Vec::new();
    for (i, b) in reply.iter().enumerate() {
        match h.push(std::slice::from_ref(b)) {
            Ok(None) => {}
            Ok(Some(mut c)) => {
                data.extend_from_slice(&c.data);
                c.body.decode(&reply[i + 1..], &mut data).unwrap();
                bytewise = Some(Ok(c));
                break;
            }
            Err(e) => {
                bytewise = Some(Err(e));
                break;
            }
        }
    }
    let bytewise = bytewise.unwrap_or_else(|| panic!("no outcome for {reply:?}"));
    match (&whole, &bytewise) {
        (Ok(Some(w)), Ok(b)) => assert_eq!(w.protocol, b.protocol),
        (Err(w), Err(b)) => assert_eq!(w, b),
        _ => panic!("whole {whole:?} vs bytewise {bytewise:?}"),
    }
    bytewise.map(|c| (c, data))
}

#[test]
fn icy_200_ok_starts_the_stream_at_once() {
    // RTKLIB's caster: the data follows the status line directly.
    let mut reply = b"ICY 200 OK\r\n".to_vec();
    reply.extend_from_slice(&GOLDEN_1005);
    let (c, data) = handshake(&reply).unwrap();
    assert_eq!(c.protocol, Protocol::Icy);
    assert_eq!(data, GOLDEN_1005);
}

#[test]
fn icy_200_ok_with_an_empty_line_or_headers_skips_them() {
    // pygnssutils' gnssserver sends "ICY 200 OK\r\n\r\n"; other v1 casters add header lines.
    for head in [
        &b"ICY 200 OK\r\n\r\n"[..],
        b"ICY 200 OK\r\nServer: NTRIP Caster 2.0\r\nDate: Mon, 14 Dec 2026 00:00:00 GMT\r\n\r\n",
    ] {
        let mut reply = head.to_vec();
        reply.extend_from_slice(&GOLDEN_EMPTY);
        reply.extend_from_slice(&GOLDEN_1005);
        let (_, data) = handshake(&reply).unwrap();
        assert_eq!(data, [&GOLDEN_EMPTY[..], &GOLDEN_1005[..]].concat());
    }
}

#[test]
fn http_200_with_chunked_encoding_is_decoded() {
    let mut reply = b"HTTP/1.1 200 OK\r\n\
        Ntrip-Version: Ntrip/2.0\r\n\
        Server: NTRIP ExampleCaster/2.0\r\n\
        Content-Type: gnss/data\r\n\
        Transfer-Encoding: chunked\r\n\
        \r\n"
        .to_vec();
    // Chunk sizes in hex: 0x19 = 25 (the 1005 frame), then 6 with an extension, then the end.
    reply.extend_from_slice(b"19\r\n");
    reply.extend_from_slice(&GOLDEN_1005);
    reply.extend_from_slice(b"\r\n6;name=value\r\n");
    reply.extend_from_slice(&GOLDEN_EMPTY);
    reply.extend_from_slice(b"\r\n0\r\nX-Trailer: 1\r\n\r\n");
    let (c, data) = handshake(&reply).unwrap();
    assert_eq!(c.protocol, Protocol::Http { minor: 1 });
    assert_eq!(c.header("ntrip-version"), Some("Ntrip/2.0"));
    assert!(matches!(c.body, BodyDecoder::Chunked(_)));
    assert_eq!(data, [&GOLDEN_1005[..], &GOLDEN_EMPTY[..]].concat());

    let mut whole = Handshake::new();
    let c = whole.push(&reply).unwrap().unwrap();
    assert!(c.ended, "the last chunk ends the stream");
    assert_eq!(whole.push(b"x"), Err(NtripError::HandshakeFinished));
}

#[test]
fn http_200_without_chunking_streams_as_is() {
    // pygnssutils' v2 reply, with its missing line break after "OK".
    let mut reply = b"HTTP/1.1 200 OKNtrip-Version: Ntrip/2.0\r\n\
        Server: PYGNSSUTILS_NTRIP_Caster_1.3.1/of:Mon, 14 Dec 2026\r\n\
        Cache-Control: no-store, no-cache, max-age=0\r\n\
        Connection: close\r\n\
        Content-Type: gnss/data\r\n\
        \r\n"
        .to_vec();
    reply.extend_from_slice(&GOLDEN_1005);
    let (c, data) = handshake(&reply).unwrap();
    assert_eq!(c.body, BodyDecoder::Identity);
    assert_eq!(data, GOLDEN_1005);
}

#[test]
fn source_table_replies_mean_wrong_mountpoint() {
    let v1 = b"SOURCETABLE 200 OK\r\nContent-Type: text/plain\r\n\r\nSTR;OTHER;...\r\nENDSOURCETABLE\r\n";
    let v2 = b"HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\n\
        Content-Type: gnss/sourcetable\r\nContent-Length: 20\r\n\r\nSTR;OTHER;\r\nENDSOURCETABLE\r\n";
    let not_found = b"HTTP/1.1 404 Not Found\r\n\r\n";
    let rtklib = b"ERROR - Bad Mountpoint\r\n";
    for reply in [&v1[..], v2, not_found, rtklib] {
        assert!(
            matches!(handshake(reply), Err(NtripError::WrongMountpoint { .. })),
            "{}",
            String::from_utf8_lossy(reply)
        );
    }
}

#[test]
fn unauthorized_replies_mean_bad_credentials() {
    for reply in [
        &b"HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"/RTK\"\r\n\r\n"[..],
        b"HTTP/1.0 401 Unauthorized\r\n",
        b"ERROR - Bad Pasword\r\n", // RTKLIB's spelling
        b"ERROR - Bad Password\r\n",
    ] {
        assert!(
            matches!(handshake(reply), Err(NtripError::BadCredentials { .. })),
            "{}",
            String::from_utf8_lossy(reply)
        );
    }
}

#[test]
fn other_replies_are_typed_errors() {
    assert_eq!(
        handshake(b"HTTP/1.1 503 Service Unavailable\r\n\r\n").unwrap_err(),
        NtripError::Status {
            code: 503,
            reason: "Service Unavailable".into()
        }
    );
    assert_eq!(
        handshake(b"ERROR - Too many clients\r\n").unwrap_err(),
        NtripError::CasterError {
            message: "Too many clients".into()
        }
    );
    assert!(matches!(
        handshake(b"SSH-2.0-OpenSSH_9.6\r\n"),
        Err(NtripError::MalformedReply { .. })
    ));
    assert!(matches!(
        handshake(b"HTTP/1.1 2000 OK\r\n"),
        Err(NtripError::MalformedReply { .. })
    ));
    assert!(matches!(
        handshake(b"HTTP/1.1 200 OK\r\nTransfer-Encoding: gzip, chunked\r\n\r\n"),
        Err(NtripError::UnsupportedTransferEncoding { .. })
    ));
    assert!(matches!(
        handshake(b"HTTP/1.1 200 OK\r\nno colon here\r\n\r\n"),
        Err(NtripError::MalformedReply { .. })
    ));
}

#[test]
fn a_reply_header_that_never_ends_is_cut_off() {
    let mut h = Handshake::new();
    assert_eq!(h.push(b"HTTP/1.1 200 OK\r\n").unwrap(), None);
    let line =
        b"X-Padding: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa\r\n";
    let mut result = Ok(None);
    for _ in 0..ntrip::MAX_HEADER_LEN / line.len() + 2 {
        result = h.push(line);
        if result.is_err() {
            break;
        }
    }
    assert_eq!(
        result.unwrap_err(),
        NtripError::HeaderTooLong {
            limit: ntrip::MAX_HEADER_LEN
        }
    );
}

#[test]
fn malformed_chunks_are_errors_not_panics() {
    for (body, reason) in [
        (&b"zz\r\n"[..], "invalid byte in chunk size"),
        (b"\r\n", "chunk size line without digits"),
        (b"2\r\nabX", "chunk data not followed by a line end"),
        (b"FFFFFFFFFFFFFFFFFFFF\r\n", "chunk size too large"),
    ] {
        let mut d = ChunkedDecoder::default();
        let mut out = Vec::new();
        assert_eq!(
            d.decode(body, &mut out),
            Err(NtripError::BadChunk { reason }),
            "{body:?}"
        );
    }
    let mut d = ChunkedDecoder::default();
    let mut out = Vec::new();
    assert_eq!(d.decode(b"3\nabc\n0\n\n", &mut out), Ok(StreamState::Ended));
    assert_eq!(out, b"abc", "bare LF line ends are accepted");
}

fn fix() -> GgaFix {
    GgaFix {
        utc_seconds_of_day: 12.0 * 3600.0 + 35.0 * 60.0 + 19.0,
        lat_deg: 48.0 + 7.038 / 60.0,
        lon_deg: 11.0 + 31.0 / 60.0,
        quality: GgaQuality::RtkFixed,
        satellites: 8,
        hdop: 0.9,
        altitude_msl_m: 545.4,
        geoid_separation_m: 46.9,
    }
}

#[test]
fn the_gga_sentence_is_the_golden_text() {
    assert_eq!(ntrip::gga_sentence(&fix()).unwrap(), format!("{GGA}\r\n"));
    let south_west = GgaFix {
        lat_deg: -33.5,
        lon_deg: -70.25,
        quality: GgaQuality::from_mavlink_fix_type(5),
        utc_seconds_of_day: 86_399.996,
        ..fix()
    };
    let s = ntrip::gga_sentence(&south_west).unwrap();
    assert!(
        s.starts_with("$GPGGA,000000.00,3330.00000,S,07015.00000,W,5,08,"),
        "{s}"
    );
    assert!(
        ntrip::gga_sentence(&GgaFix {
            lat_deg: f64::NAN,
            ..fix()
        })
        .is_err()
    );
}

#[test]
fn pynmeagps_accepts_our_gga_sentences() {
    let mut input = String::new();
    for (lat, lon, q) in [
        (48.1173, 11.5167, 4),
        (-33.5, -70.25, 5),
        (0.0, 179.999_999, 1),
    ] {
        input += &ntrip::gga_sentence(&GgaFix {
            lat_deg: lat,
            lon_deg: lon,
            quality: GgaQuality::from_mavlink_fix_type(match q {
                4 => 6,
                5 => 5,
                _ => 3,
            }),
            ..fix()
        })
        .unwrap();
    }
    let script = r#"
import sys
from pynmeagps import NMEAReader
for line in sys.stdin.read().splitlines():
    m = NMEAReader.parse(line + "\r\n", validate=1)  # raises on a bad checksum
    print(f"{m.lat:.7f} {m.lon:.7f} {m.quality} {m.alt}")
"#;
    let out = run_python(script, input.as_bytes());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        text.lines().collect::<Vec<_>>(),
        vec![
            "48.1173000 11.5167000 4 545.4",
            "-33.5000000 -70.2500000 5 545.4",
            "0.0000000 179.9999990 1 545.4",
        ]
    );
}

// ---------------------------------------------------------------------------------------------
// Property tests: outside bytes never panic anything
// ---------------------------------------------------------------------------------------------

fn valid_stream() -> Vec<u8> {
    rtk_bodies()
        .iter()
        .flat_map(|b| encode_frame(b).unwrap())
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic_the_framer(
        bytes in proptest::collection::vec(any::<u8>(), 0..4096),
        chunk in 1usize..600,
    ) {
        let mut framer = Framer::new();
        for part in bytes.chunks(chunk) {
            framer.push(part);
            while let Some(f) = framer.next_frame() {
                prop_assert!(Frame::parse(f.as_bytes()).is_ok());
                let _ = f.message_type();
            }
        }
        let s = framer.stats();
        prop_assert_eq!(s.bytes_in, s.frame_bytes + s.discarded_bytes + framer.buffered() as u64);
        let _ = Frame::parse(&bytes);
        let _ = StationArp::decode(&bytes);
    }

    #[test]
    fn truncated_and_spliced_streams_yield_only_real_frames(
        cut in 0usize..4000,
        skip in 0usize..64,
        junk in proptest::collection::vec(any::<u8>(), 0..64),
    ) {
        let stream = valid_stream();
        let originals: Vec<Vec<u8>> = {
            let mut f = Framer::new();
            f.push(&stream);
            frames_of(&mut f)
        };
        let cut = cut.min(stream.len());
        let skip = skip.min(cut);
        let mut spliced = stream[skip..cut].to_vec();
        spliced.extend_from_slice(&junk);
        spliced.extend_from_slice(&stream);
        let mut framer = Framer::new();
        framer.push(&spliced);
        for f in frames_of(&mut framer) {
            prop_assert!(originals.contains(&f), "only frames that were sent come out");
        }
    }

    #[test]
    fn random_bytes_never_panic_the_ntrip_parser(
        bytes in proptest::collection::vec(any::<u8>(), 0..2048),
        chunk in 1usize..300,
    ) {
        let mut h = Handshake::new();
        let mut body: Option<BodyDecoder> = None;
        let mut out = Vec::new();
        for part in bytes.chunks(chunk) {
            if let Some(b) = body.as_mut() {
                if b.decode(part, &mut out).is_err() { break; }
                continue;
            }
            match h.push(part) {
                Ok(Some(c)) => body = Some(c.body),
                Ok(None) => {}
                Err(_) => break,
            }
        }
        let mut c = ChunkedDecoder::default();
        let _ = c.decode(&bytes, &mut out);
    }

    #[test]
    fn truncated_golden_replies_never_panic_the_ntrip_parser(
        which in 0usize..4,
        cut in 0usize..400,
        tail in proptest::collection::vec(any::<u8>(), 0..64),
    ) {
        let replies: [&[u8]; 4] = [
            b"ICY 200 OK\r\nServer: x\r\n\r\n\xD3\x00\x00\x47\xEA\x4B",
            b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n6\r\n\xD3\x00\x00\x47\xEA\x4B\r\n0\r\n\r\n",
            b"SOURCETABLE 200 OK\r\n\r\nSTR;X;\r\nENDSOURCETABLE\r\n",
            b"HTTP/1.1 401 Unauthorized\r\n\r\n",
        ];
        let r = replies[which];
        let mut reply = r[..cut.min(r.len())].to_vec();
        reply.extend_from_slice(&tail);
        let mut h = Handshake::new();
        if let Ok(Some(mut c)) = h.push(&reply) {
            let mut out = Vec::new();
            let _ = c.body.decode(&tail, &mut out);
        }
    }

    #[test]
    fn random_gps_rtcm_data_never_panics_the_reassembler(
        msgs in proptest::collection::vec((any::<u8>(), any::<u8>(), any::<u8>(), 0u64..3000), 0..64),
    ) {
        let mut r = Reassembler::new();
        let mut t = 0u64;
        for (flags, len, fill, dt) in msgs {
            t += dt;
            let msg = GPS_RTCM_DATA_DATA { flags, len, data: [fill; 180] };
            if let Ok(Some(out)) = r.push(&msg, Duration::from_millis(t)) {
                prop_assert!(out.len() <= 720, "a buffer is at most 4 fragments");
            }
        }
    }

    #[test]
    fn any_data_fragments_and_reassembles_exactly(
        data in proptest::collection::vec(any::<u8>(), 0..1500),
        start in 0u8..32,
    ) {
        let mut r = Reassembler::new();
        let mut got = Vec::new();
        let msgs: Vec<_> = Fragmenter::starting_at(start).fragment(&data).collect();
        prop_assert_eq!(msgs.len(), Fragmenter::message_count(data.len()));
        for m in &msgs {
            prop_assert!(m.len as usize <= 180);
            if let Some(out) = r.push(m, Duration::ZERO).unwrap() {
                got.extend_from_slice(out);
            }
        }
        prop_assert_eq!(got, data);
    }
}
