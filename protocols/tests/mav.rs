//! Property tests of the MAVLink stream as the vehicle link reads it (issue 11): whatever bytes
//! arrive, in whatever chunks, the framer never panics, accounts for every byte, and recovers
//! every valid frame that garbage surrounds, signed or not.
use parcelgcs_protocols::mav::common::*;
use parcelgcs_protocols::mav::{Encoder, Frame, FrameError, Framer, SigningKey};
use proptest::prelude::*;

/// A message of one of the kinds the link carries most (telemetry, commands, corrections,
/// odometry), with arbitrary field values.
fn message() -> impl Strategy<Value = MavMessage> {
    prop_oneof![
        (any::<u32>(), any::<u8>()).prop_map(|(custom_mode, status)| {
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: status,
                ..HEARTBEAT_DATA::default()
            })
        }),
        (any::<u64>(), any::<[f32; 3]>(), any::<[f32; 4]>()).prop_map(|(t, p, q)| {
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: t,
                x: p[0],
                y: p[1],
                z: p[2],
                q,
                ..ODOMETRY_DATA::default()
            })
        }),
        (any::<u8>(), proptest::collection::vec(any::<u8>(), 0..=180)).prop_map(|(flags, d)| {
            let mut data = [0u8; 180];
            data[..d.len()].copy_from_slice(&d);
            MavMessage::GPS_RTCM_DATA(GPS_RTCM_DATA_DATA {
                flags,
                len: d.len() as u8,
                data,
            })
        }),
        (any::<[f32; 7]>(), any::<u8>()).prop_map(|(p, confirmation)| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                target_system: 1,
                target_component: 1,
                confirmation,
            })
        }),
    ]
}

/// Garbage that contains no start byte, so it can never begin a frame of its own.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(
        any::<u8>().prop_filter("no start byte", |b| *b != 0xFD && *b != 0xFE),
        0..40,
    )
}

fn key(accept_unsigned: bool) -> SigningKey {
    SigningKey {
        key: [0x5A; 32],
        link_id: 3,
        accept_unsigned,
    }
}

/// Feeds `stream` to a fresh framer in the given chunk sizes (cycled) and collects everything.
fn feed(framer: &mut Framer, stream: &[u8], chunks: &[usize]) -> Vec<Result<Frame, FrameError>> {
    let mut out = Vec::new();
    let mut at = 0;
    let mut i = 0;
    while at < stream.len() {
        let n = chunks
            .get(i % chunks.len().max(1))
            .copied()
            .unwrap_or(stream.len())
            .max(1);
        let end = (at + n).min(stream.len());
        framer.push(&stream[at..end]);
        while let Some(r) = framer.next_frame() {
            out.push(r);
        }
        at = end;
        i += 1;
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(384))]

    #[test]
    fn random_bytes_never_panic_the_stream_framer_and_every_byte_is_counted(
        bytes in proptest::collection::vec(any::<u8>(), 0..600),
        chunks in proptest::collection::vec(1usize..64, 1..8),
        signed in any::<bool>(),
    ) {
        let mut framer = Framer::new(signed.then(|| key(false)));
        let _ = feed(&mut framer, &bytes, &chunks);
        prop_assert_eq!(framer.stats().bytes, bytes.len() as u64);
    }

    #[test]
    fn random_datagrams_never_panic_and_leave_nothing_buffered(
        datagrams in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 0..6),
    ) {
        let mut framer = Framer::new(None);
        for d in &datagrams {
            let _ = framer.decode_datagram(d);
        }
        // Nothing of one datagram may leak into the next: a valid frame alone still decodes.
        let mut enc = Encoder::new(1, 1, None);
        let frame = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), 0);
        let out = framer.decode_datagram(&frame);
        prop_assert_eq!(out.len(), 1);
        prop_assert!(out[0].is_ok());
    }

    #[test]
    fn every_frame_between_garbage_is_recovered_byte_exact_in_any_chunking(
        items in proptest::collection::vec((garbage(), message()), 1..12),
        tail in garbage(),
        chunks in proptest::collection::vec(1usize..97, 1..6),
        signed in any::<bool>(),
    ) {
        let signing = signed.then(|| key(false));
        let mut enc = Encoder::new(7, 42, signing.clone());
        let mut stream = Vec::new();
        let mut sent = Vec::new();
        for (i, (junk, msg)) in items.iter().enumerate() {
            stream.extend_from_slice(junk);
            // Strictly increasing signing timestamps, as a real sender's clock gives.
            let frame = enc.encode(msg, 1_700_000_000_000_000 + i as u64 * 1_000);
            stream.extend_from_slice(&frame);
            sent.push(frame);
        }
        stream.extend_from_slice(&tail);

        let mut framer = Framer::new(signing);
        let got: Vec<Vec<u8>> = feed(&mut framer, &stream, &chunks)
            .into_iter()
            .filter_map(Result::ok)
            .map(|f| f.raw)
            .collect();
        prop_assert_eq!(&got, &sent);
        prop_assert_eq!(framer.stats().frames, sent.len() as u64);
    }

    #[test]
    fn a_damaged_frame_never_panics_and_the_next_frame_still_arrives(
        msg in message(),
        at in any::<prop::sample::Index>(),
        flip in 1u8..=255,
    ) {
        let mut enc = Encoder::new(1, 1, None);
        let mut damaged = enc.encode(&msg, 0);
        let i = at.index(damaged.len());
        damaged[i] ^= flip;
        let good = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), 0);
        // A flipped length byte may make the damaged frame claim up to 280 bytes, swallowing
        // what follows; after more than that of filler the framer must be back in sync.
        let mut stream = damaged;
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&[0u8; 300]);
        stream.extend_from_slice(&good);

        let mut framer = Framer::new(None);
        let frames: Vec<Frame> = feed(&mut framer, &stream, &[stream.len()])
            .into_iter()
            .filter_map(Result::ok)
            .collect();
        prop_assert!(
            frames.last().is_some_and(|f| f.raw == good),
            "lost sync after a damaged frame: {frames:?}"
        );
        prop_assert_eq!(framer.stats().bytes, stream.len() as u64);
    }

    #[test]
    fn unsigned_frames_are_refused_by_a_signing_link_and_counted(msg in message()) {
        let mut enc = Encoder::new(1, 1, None);
        let frame = enc.encode(&msg, 0);
        let mut framer = Framer::new(Some(key(false)));
        let out = framer.decode_datagram(&frame);
        prop_assert!(out.iter().all(Result::is_err));
        prop_assert_eq!(framer.stats().frames, 0);
        let accepting = Framer::new(Some(key(true))).decode_datagram(&frame);
        prop_assert!(accepting.iter().any(Result::is_ok));
    }
}
