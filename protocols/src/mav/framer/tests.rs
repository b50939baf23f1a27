use super::*;
use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType};

/// HEARTBEAT from PX4 (sys 1, comp 1, seq 0) as pymavlink 2.4.50 packs it.
const PYMAVLINK_HEARTBEAT: &str = concat!(
    "fd", // STX, MAVLink 2
    "09", // payload length 9
    "00", "00", // incompat, compat flags
    "00", // sequence
    "01", "01",       // system 1, component 1
    "000000",   // message id 0 (HEARTBEAT)
    "00000300", // custom_mode = 0x00030000: POSCTL
    "02",       // type: quadrotor
    "0c",       // autopilot: PX4
    "81",       // base_mode: armed | custom mode enabled
    "04",       // system_status: active
    "03",       // mavlink_version 3
    "b306",     // CRC (X.25 with CRC_EXTRA 50)
);

/// TIMESYNC{tc1 = 0, ts1 = 123456789} (sys 1, comp 1, seq 7): MAVLink 2 truncates the
/// payload's trailing zeros, so only 12 of 16 bytes travel.
const PYMAVLINK_TIMESYNC: &str = concat!(
    "fd0c0000070101",
    "6f0000", // header: len 12, seq 7, msg id 111
    "0000000000000000",
    "15cd5b07", // tc1 = 0, ts1 = 0x075bcd15 (trailing zeros cut)
    "ad0a",     // CRC
);

/// HEARTBEAT signed by pymavlink: key 00..1f, link id 3, timestamp 1000.
const PYMAVLINK_SIGNED: &str = concat!(
    "fd09010000ffbe000000", // header: incompat flag 0x01 = signed, sys 255, comp 190
    "000000000608000403",   // payload: GCS heartbeat
    "dab0",                 // CRC
    "03",                   // link id
    "e80300000000",         // timestamp 1000 (10 µs units since 2015)
    "47522d3611b9",         // signature: first 6 bytes of SHA-256
);

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn key() -> SigningKey {
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        *k = i as u8;
    }
    SigningKey {
        key,
        link_id: 3,
        accept_unsigned: false,
    }
}

#[test]
fn a_pymavlink_heartbeat_decodes_with_its_fields() {
    let mut f = Framer::new(None);
    let frames = f.decode_datagram(&hex(PYMAVLINK_HEARTBEAT));
    assert_eq!(frames.len(), 1);
    let frame = frames[0].as_ref().unwrap();
    assert_eq!(
        (frame.system_id, frame.component_id, frame.msg_id),
        (1, 1, 0)
    );
    let Some(MavMessage::HEARTBEAT(hb)) = &frame.message else {
        panic!("not a heartbeat")
    };
    assert_eq!(hb.custom_mode, 0x0003_0000);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(frame.raw, hex(PYMAVLINK_HEARTBEAT));
}

#[test]
fn a_truncated_payload_decodes_with_zeros_restored() {
    let mut f = Framer::new(None);
    let frames = f.decode_datagram(&hex(PYMAVLINK_TIMESYNC));
    let Some(MavMessage::TIMESYNC(ts)) = &frames[0].as_ref().unwrap().message else {
        panic!()
    };
    assert_eq!((ts.tc1, ts.ts1), (0, 123_456_789));
}

#[test]
fn our_encoder_matches_pymavlink_byte_for_byte() {
    let mut enc = Encoder::new(1, 1, None);
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0003_0000,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::from_bits_truncate(0x81),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    assert_eq!(enc.encode(&hb, 0), hex(PYMAVLINK_HEARTBEAT));
}

#[test]
fn a_signature_from_pymavlink_verifies_and_a_replay_is_refused() {
    let mut f = Framer::new(Some(key()));
    let bytes = hex(PYMAVLINK_SIGNED);
    let first = f.decode_datagram(&bytes);
    assert!(first[0].as_ref().unwrap().signed);
    let replay = f.decode_datagram(&bytes);
    assert!(matches!(replay[0], Err(FrameError::StaleSignature { .. })));
    let mut wrong = key();
    wrong.key[0] = 0xff;
    let mut g = Framer::new(Some(wrong));
    assert!(matches!(
        g.decode_datagram(&bytes)[0],
        Err(FrameError::BadSignature { .. })
    ));
    assert_eq!(g.stats().bad_signature, 1);
}

#[test]
fn unsigned_frames_are_refused_when_signing_is_required_and_accepted_when_allowed() {
    let mut f = Framer::new(Some(key()));
    assert!(matches!(
        f.decode_datagram(&hex(PYMAVLINK_HEARTBEAT))[0],
        Err(FrameError::Unsigned { msg_id: 0 })
    ));
    let mut lax = key();
    lax.accept_unsigned = true;
    let mut g = Framer::new(Some(lax));
    assert!(g.decode_datagram(&hex(PYMAVLINK_HEARTBEAT))[0].is_ok());
}

#[test]
fn our_signed_frames_verify_in_our_decoder_with_increasing_timestamps() {
    let mut enc = Encoder::new(255, 190, Some(key()));
    let mut dec = Framer::new(Some(key()));
    let wall_us = (SIGNING_EPOCH_UNIX_S + 10) * 1_000_000;
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    for _ in 0..3 {
        // The same wall time three times: the timestamp must still increase.
        let frame = enc.encode(&hb, wall_us);
        assert!(dec.decode_datagram(&frame)[0].is_ok());
    }
}

#[test]
fn garbage_between_frames_is_skipped_and_counted_and_a_bad_crc_resyncs() {
    let good = hex(PYMAVLINK_HEARTBEAT);
    let mut bad = good.clone();
    bad[12] ^= 0x55; // corrupt a payload byte
    let mut stream = vec![0x00, 0x11, 0x22];
    stream.extend(&bad);
    stream.extend([0xfe, 0x03]); // a false MAVLink 1 start with too little after it… until more
    stream.extend(&good);
    let mut f = Framer::new(None);
    let out = f.decode_datagram(&stream);
    let ok: Vec<_> = out.iter().filter_map(|r| r.as_ref().ok()).collect();
    assert_eq!(ok.len(), 1, "exactly the good heartbeat survives: {out:?}");
    assert!(f.stats().bad_crc >= 1);
    assert!(f.stats().garbage_bytes >= 3);
}

#[test]
fn a_stream_split_anywhere_yields_the_same_frames() {
    let mut all = hex(PYMAVLINK_HEARTBEAT);
    all.extend(hex(PYMAVLINK_TIMESYNC));
    for cut in 0..all.len() {
        let mut f = Framer::new(None);
        let mut n = 0;
        for chunk in [&all[..cut], &all[cut..]] {
            f.push(chunk);
            while let Some(r) = f.next_frame() {
                r.unwrap();
                n += 1;
            }
        }
        assert_eq!(n, 2, "cut at {cut}");
    }
}

#[test]
fn unknown_message_ids_pass_raw_for_routing_and_are_counted() {
    // A MAVLink 2 frame with message id 0x123456, not in the common dialect.
    let frame = [0xfd, 1, 0, 0, 0, 9, 9, 0x56, 0x34, 0x12, 0xaa, 0x00, 0x00];
    let mut f = Framer::new(None);
    let out = f.decode_datagram(&frame);
    let got = out[0].as_ref().unwrap();
    assert!(got.message.is_none());
    assert_eq!(got.msg_id, 0x12_3456);
    assert_eq!(f.stats().unknown_message, 1);
}

#[test]
fn unsupported_incompat_flags_are_refused() {
    let mut bytes = hex(PYMAVLINK_HEARTBEAT);
    bytes[2] = 0x02;
    let mut f = Framer::new(None);
    assert!(matches!(
        f.decode_datagram(&bytes)[0],
        Err(FrameError::IncompatFlags { flags: 2 })
    ));
}

#[test]
fn random_bytes_never_panic_the_framer() {
    // A deterministic xorshift stream with start bytes sprinkled in.
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for _ in 0..2000 {
        let mut data = Vec::new();
        for _ in 0..(x % 300) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let b = (x & 0xff) as u8;
            data.push(if b < 20 {
                0xfd
            } else if b < 30 {
                0xfe
            } else {
                b
            });
        }
        let mut f = Framer::new(Some(key()));
        let _ = f.decode_datagram(&data);
        let mut g = Framer::new(None);
        let _ = g.decode_datagram(&data);
    }
}
