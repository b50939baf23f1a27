//! DroneCAN, SLCAN and candump: golden frames, reassembler behaviour, interop with pydronecan
//! and python-can, and never-panic properties.

use std::collections::HashMap;
use std::time::Duration;

use parcelgcs_protocols::candump::{self, CandumpError, CandumpRecord};
use parcelgcs_protocols::dronecan::{
    BATTERY_INFO_DTID, BATTERY_INFO_SIGNATURE, BatteryInfo, BatteryStatusFlags, CanFrame,
    DataTypeKind, DroneCanId, Health, IdError, Message, Mode, NODE_STATUS_SIGNATURE, NodeStatus,
    Reassembler, ReassemblerConfig, TailByte, Transfer, TransferError, TransferKind,
    encode_transfer, float16, known_signature, transfer_crc,
};
use parcelgcs_protocols::slcan::{self, Bitrate, MAX_LINE, SlcanDecoder, SlcanError, SlcanMessage};
use proptest::prelude::*;

use crate::common::run_python;

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

fn frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new(id, true, data).unwrap()
}

fn reassembler() -> Reassembler {
    Reassembler::new(ReassemblerConfig::default(), known_signature)
}

/// Feeds frames 1 ms apart and returns the completed transfers.
fn reassemble(r: &mut Reassembler, frames: &[CanFrame]) -> Vec<Transfer> {
    frames
        .iter()
        .enumerate()
        .filter_map(|(i, f)| r.push(f, ms(i as u64)).unwrap())
        .collect()
}

/// The BatteryInfo of the golden vector; pydronecan 1.0.27 encodes the same value to the same
/// bytes (checked by `pydronecan_encodes_the_golden_battery_info_to_the_same_frames`).
fn golden_battery() -> BatteryInfo {
    BatteryInfo {
        temperature_k: 298.0,
        voltage_v: 16.5,
        current_a: 12.25,
        average_power_10sec_w: 200.0,
        remaining_capacity_wh: 40.0,
        full_charge_capacity_wh: 80.0,
        hours_to_full_charge_h: 0.0,
        status_flags: BatteryStatusFlags::IN_USE | BatteryStatusFlags::BMS_ERROR,
        state_of_health_pct: 95,
        state_of_charge_pct: 50,
        state_of_charge_pct_stdev: 2,
        battery_id: 3,
        model_instance_id: 0x1234_5678,
        model_name: b"PG-4S".to_vec(),
    }
}

/// Priority 16, data type 1092, node 42: (16 << 24) | (1092 << 8) | 42.
const GOLDEN_BATTERY_ID: u32 = 0x1004_442A;

/// The five frames of the golden BatteryInfo, transfer id 5.
#[rustfmt::skip]
const GOLDEN_BATTERY_FRAMES: [&[u8]; 5] = [
    &[
        0xF5, 0x4C, // transfer CRC 0x4CF5, little-endian, over signature then payload
        0xA8, 0x5C, // temperature 298.0 K = float16 0x5CA8, little-endian
        0x20, 0x4C, // voltage 16.5 V = 0x4C20
        0x20,       // current 12.25 A = 0x4A20, low byte (high byte in the next frame)
        0x85,       // tail: start 1, end 0, toggle 0, transfer id 5
    ],
    &[
        0x4A,       // current, high byte
        0x40, 0x5A, // average_power_10sec 200.0 W = 0x5A40
        0x00, 0x51, // remaining_capacity 40.0 Wh = 0x5100
        0x00, 0x55, // full_charge_capacity 80.0 Wh = 0x5500
        0x25,       // tail: start 0, end 0, toggle 1, transfer id 5
    ],
    &[
        0x00, 0x00, // hours_to_full_charge 0.0
        0x01,       // status_flags 0x101 (IN_USE | BMS_ERROR), low 8 bits
        0x37,       // 0b001 flags high 3 bits, 0b10111 state_of_health 95 = 0b1011111 top 5 bits
        0xD9,       // 0b11 soh low 2 bits, 0b011001 state_of_charge 50 = 0b0110010 top 6 bits
        0x02,       // 0b0 soc low bit, 0b0000010 state_of_charge_pct_stdev 2
        0x03,       // battery_id 3
        0x05,       // tail: start 0, end 0, toggle 0, transfer id 5
    ],
    &[
        0x78, 0x56, 0x34, 0x12, // model_instance_id 0x12345678, little-endian
        0x50, 0x47, 0x2D,       // model_name "PG-" (tail array: no length prefix)
        0x25,                   // tail: start 0, end 0, toggle 1, transfer id 5
    ],
    &[
        0x34, 0x53, // model_name "4S"
        0x45,       // tail: start 0, end 1, toggle 0, transfer id 5
    ],
];

#[test]
fn battery_info_encodes_to_the_golden_multi_frame_transfer() {
    let frames = Message::BatteryInfo(golden_battery())
        .to_frames(16, 42, 5)
        .unwrap();
    let expected: Vec<CanFrame> = GOLDEN_BATTERY_FRAMES
        .iter()
        .map(|d| frame(GOLDEN_BATTERY_ID, d))
        .collect();
    assert_eq!(frames, expected);
}

#[test]
fn the_golden_battery_frames_reassemble_and_decode_to_the_golden_value() {
    let frames: Vec<CanFrame> = GOLDEN_BATTERY_FRAMES
        .iter()
        .map(|d| frame(GOLDEN_BATTERY_ID, d))
        .collect();
    let mut r = reassembler();
    let transfers = reassemble(&mut r, &frames);
    assert_eq!(transfers.len(), 1, "five frames make one transfer");
    let t = &transfers[0];
    assert_eq!(t.id, DroneCanId::message(16, BATTERY_INFO_DTID, 42));
    assert_eq!(t.transfer_id, 5);
    assert_eq!(
        t.timestamp,
        ms(0),
        "a transfer is stamped with its first frame"
    );
    assert_eq!(t.payload.len(), 28, "23 fixed bytes and a 5-byte name");
    assert_eq!(
        Message::decode(t).unwrap(),
        Some(Message::BatteryInfo(golden_battery()))
    );
    assert_eq!(r.stats().transfers, 1);
    assert_eq!(r.stats().errors(), 0);
    assert_eq!(r.sessions(), 0, "a finished transfer leaves no session");
}

#[test]
fn the_crc_of_the_signature_alone_is_pydronecans_base_crc() {
    // pydronecan 1.0.27: get_dronecan_data_type(..).base_crc.
    assert_eq!(transfer_crc(BATTERY_INFO_SIGNATURE, &[]), 0xF674);
    assert_eq!(transfer_crc(NODE_STATUS_SIGNATURE, &[]), 0xBE5F);
}

#[test]
fn the_transfer_crc_is_seeded_with_the_data_type_signature() {
    let payload = golden_battery().encode().unwrap();
    assert_eq!(transfer_crc(BATTERY_INFO_SIGNATURE, &payload), 0x4CF5);
    assert_ne!(
        transfer_crc(NODE_STATUS_SIGNATURE, &payload),
        0x4CF5,
        "another signature gives another crc"
    );
}

fn golden_node_status() -> NodeStatus {
    NodeStatus {
        uptime_sec: 3600,
        health: Health::Warning,
        mode: Mode::Operational,
        sub_mode: 0,
        vendor_specific_status_code: 0xBEEF,
    }
}

#[rustfmt::skip]
const GOLDEN_NODE_STATUS_FRAME: [u8; 8] = [
    0x10, 0x0E, 0x00, 0x00, // uptime_sec 3600 = 0x00000E10, little-endian
    0x40,                   // 0b01 health WARNING, 0b000 mode OPERATIONAL, 0b000 sub_mode
    0xEF, 0xBE,             // vendor_specific_status_code 0xBEEF, little-endian
    0xC7,                   // tail: start 1, end 1, toggle 0, transfer id 7 (no crc: one frame)
];

/// Priority 16, data type 341, node 42: (16 << 24) | (341 << 8) | 42.
const GOLDEN_NODE_STATUS_ID: u32 = 0x1001_552A;

#[test]
fn node_status_travels_in_one_golden_frame_without_a_crc() {
    let frames = Message::NodeStatus(golden_node_status())
        .to_frames(16, 42, 7)
        .unwrap();
    assert_eq!(
        frames,
        vec![frame(GOLDEN_NODE_STATUS_ID, &GOLDEN_NODE_STATUS_FRAME)]
    );
    let mut r = reassembler();
    let t = r.push(&frames[0], ms(3)).unwrap().unwrap();
    assert_eq!(t.payload, &GOLDEN_NODE_STATUS_FRAME[..7]);
    assert_eq!(
        Message::decode(&t).unwrap(),
        Some(Message::NodeStatus(golden_node_status()))
    );
}

#[test]
fn identifiers_of_all_three_frame_kinds_parse_and_rebuild() {
    // Message: priority 16, type 1092, source 42.
    let msg = DroneCanId::from_raw(0x1004_442A).unwrap();
    assert_eq!(msg, DroneCanId::message(16, 1092, 42));
    // Anonymous: priority 24, discriminator 0x1234 (bits 23..10), type low bits 1 (bits 9..8),
    // source 0: 0x18000000 | 0x1234 << 10 | 1 << 8.
    let anon = DroneCanId::from_raw(0x1848_D100).unwrap();
    assert_eq!(
        anon.kind,
        TransferKind::Anonymous {
            discriminator: 0x1234,
            data_type_id_low: 1
        }
    );
    assert_eq!(anon.source_node_id, 0);
    // Service: priority 30, type 1 (GetNodeInfo, bits 23..16), request (bit 15), destination
    // 10 (bits 14..8), service bit 7, source 42.
    let srv = DroneCanId::from_raw(0x1E01_8AAA).unwrap();
    assert_eq!(
        srv.kind,
        TransferKind::Service {
            data_type_id: 1,
            request: true,
            destination: 10
        }
    );
    assert_eq!((srv.priority, srv.source_node_id), (30, 42));
    for (id, raw) in [(msg, 0x1004_442A), (anon, 0x1848_D100), (srv, 0x1E01_8AAA)] {
        assert_eq!(id.to_raw().unwrap(), raw, "{id:?} rebuilds its raw id");
    }
}

#[test]
fn malformed_identifiers_are_refused() {
    assert_eq!(
        DroneCanId::from_raw(0x2000_0000),
        Err(IdError::TooWide { raw: 0x2000_0000 })
    );
    // Service bit set, source 0.
    assert_eq!(
        DroneCanId::from_raw(0x1E01_8A80),
        Err(IdError::AnonymousService)
    );
    // Service to destination 0.
    assert_eq!(
        DroneCanId::from_raw(0x1E01_80AA),
        Err(IdError::ServiceToNodeZero)
    );
    assert!(
        DroneCanId::message(32, 1, 1).to_raw().is_err(),
        "priority has 5 bits"
    );
    assert!(
        DroneCanId::message(1, 1, 128).to_raw().is_err(),
        "node id has 7 bits"
    );
    assert!(
        DroneCanId::message(1, 1, 0).to_raw().is_err(),
        "source 0 means anonymous"
    );
}

#[test]
fn tail_bytes_carry_start_end_toggle_and_transfer_id() {
    let t = TailByte::from_byte(0b1010_0011);
    assert_eq!(
        t,
        TailByte {
            start_of_transfer: true,
            end_of_transfer: false,
            toggle: true,
            transfer_id: 3
        }
    );
    for b in 0..=255u8 {
        assert_eq!(TailByte::from_byte(b).to_byte(), b);
    }
}

#[test]
fn an_empty_payload_is_one_frame_of_just_a_tail_byte() {
    let id = DroneCanId::message(0, 20, 1);
    let frames = encode_transfer(&id, 31, 0, &[]).unwrap();
    assert_eq!(frames, vec![frame(id.to_raw().unwrap(), &[0xDF])]);
    let t = reassembler().push(&frames[0], ms(0)).unwrap().unwrap();
    assert!(t.payload.is_empty());
}

#[test]
fn seven_bytes_fit_one_frame_and_eight_need_two_with_a_crc() {
    let id = DroneCanId::message(0, BATTERY_INFO_DTID, 1);
    let seven = encode_transfer(&id, 0, BATTERY_INFO_SIGNATURE, &[1; 7]).unwrap();
    assert_eq!(seven.len(), 1);
    let eight = encode_transfer(&id, 0, BATTERY_INFO_SIGNATURE, &[1; 8]).unwrap();
    assert_eq!(
        eight.len(),
        2,
        "2 crc bytes + 8 = 10 bytes in 7-byte pieces"
    );
    assert_eq!(eight[1].data().len(), 4, "3 payload bytes and the tail");
}

#[test]
fn anonymous_transfers_are_single_frame_only() {
    let id = DroneCanId {
        priority: 0,
        source_node_id: 0,
        kind: TransferKind::Anonymous {
            discriminator: 7,
            data_type_id_low: 1,
        },
    };
    assert!(encode_transfer(&id, 0, 0, &[0; 8]).is_err());
    let single = encode_transfer(&id, 0, 0, &[9; 6]).unwrap();
    let t = reassembler().push(&single[0], ms(0)).unwrap().unwrap();
    assert_eq!(t.payload, vec![9; 6]);
    // A start-without-end frame from an anonymous node is refused and counted.
    let mut r = reassembler();
    let bad = frame(id.to_raw().unwrap(), &[0, 0, 0, 0, 0, 0, 0, 0x80]);
    assert_eq!(r.push(&bad, ms(0)), Err(TransferError::AnonymousMultiFrame));
    assert_eq!(r.stats().anonymous_multi_frame, 1);
}

fn battery_frames(node: u8, transfer_id: u8, soc: u8) -> Vec<CanFrame> {
    let mut b = golden_battery();
    b.state_of_charge_pct = soc;
    Message::BatteryInfo(b)
        .to_frames(16, node, transfer_id)
        .unwrap()
}

#[test]
fn interleaved_transfers_from_many_nodes_reassemble_side_by_side() {
    let per_node: Vec<Vec<CanFrame>> = (1..=16).map(|n| battery_frames(n, n % 32, n)).collect();
    let mut interleaved = Vec::new();
    for i in 0..5 {
        for frames in &per_node {
            interleaved.push(frames[i]);
        }
    }
    let mut r = reassembler();
    let transfers = reassemble(&mut r, &interleaved);
    assert_eq!(transfers.len(), 16);
    for t in &transfers {
        let Some(Message::BatteryInfo(b)) = Message::decode(t).unwrap() else {
            panic!("battery info expected");
        };
        assert_eq!(
            b.state_of_charge_pct, t.id.source_node_id,
            "each node's frames end up in its own transfer"
        );
    }
    assert_eq!(r.stats().errors(), 0);
}

#[test]
fn transfers_with_different_transfer_ids_from_one_node_do_not_mix() {
    let a = battery_frames(5, 1, 10);
    let b = battery_frames(5, 2, 20);
    let mut interleaved = Vec::new();
    for (x, y) in a.iter().zip(&b) {
        interleaved.push(*x);
        interleaved.push(*y);
    }
    let mut r = reassembler();
    let socs: Vec<u8> = reassemble(&mut r, &interleaved)
        .iter()
        .map(|t| match Message::decode(t).unwrap() {
            Some(Message::BatteryInfo(b)) => b.state_of_charge_pct,
            other => panic!("battery info expected, got {other:?}"),
        })
        .collect();
    assert_eq!(socs, vec![10, 20]);
}

#[test]
fn service_requests_and_responses_reassemble_as_separate_sessions() {
    // GetNodeInfo (service 1) between nodes 42 and 10, with a made-up signature the lookup knows.
    fn lookup(kind: DataTypeKind, id: u16) -> Option<u64> {
        (kind == DataTypeKind::Service && id == 1).then_some(0xEE46_8A81_2167_C2E6)
    }
    let request = DroneCanId {
        priority: 30,
        source_node_id: 42,
        kind: TransferKind::Service {
            data_type_id: 1,
            request: true,
            destination: 10,
        },
    };
    let response = DroneCanId {
        kind: TransferKind::Service {
            data_type_id: 1,
            request: false,
            destination: 10,
        },
        ..request
    };
    let sig = 0xEE46_8A81_2167_C2E6;
    let req = encode_transfer(&request, 3, sig, &[7; 12]).unwrap();
    let resp = encode_transfer(&response, 3, sig, &[8; 12]).unwrap();
    let mut r = Reassembler::new(ReassemblerConfig::default(), lookup);
    let frames = [req[0], resp[0], req[1], resp[1]];
    let done = reassemble(&mut r, &frames);
    assert_eq!(done.len(), 2);
    assert_eq!((done[0].id, &done[0].payload), (request, &vec![7; 12]));
    assert_eq!((done[1].id, &done[1].payload), (response, &vec![8; 12]));
    assert_eq!(
        Message::decode(&done[0]),
        Ok(None),
        "services are not messages we decode"
    );
}

#[test]
fn a_corrupted_byte_fails_the_crc_and_is_counted() {
    let mut frames = battery_frames(9, 1, 50);
    let mut data = frames[2].data().to_vec();
    data[0] ^= 0x01;
    frames[2] = frame(frames[2].id(), &data);
    let mut r = reassembler();
    let results: Vec<_> = frames.iter().map(|f| r.push(f, ms(0))).collect();
    assert!(matches!(
        results.last(),
        Some(Err(TransferError::BadCrc {
            expected: _,
            found: 0x4CF5
        }))
    ));
    assert_eq!(r.stats().crc_errors, 1);
    assert_eq!(r.stats().transfers, 0);
}

#[test]
fn a_lost_frame_breaks_the_toggle_sequence() {
    let mut frames = battery_frames(9, 1, 50);
    frames.remove(1);
    let mut r = reassembler();
    assert_eq!(r.push(&frames[0], ms(0)), Ok(None));
    assert_eq!(
        r.push(&frames[1], ms(1)),
        Err(TransferError::ToggleMismatch { transfer_id: 1 })
    );
    // The rest of the transfer has no session any more.
    assert!(matches!(
        r.push(&frames[2], ms(2)),
        Err(TransferError::MissedStart {
            source_node_id: 9,
            transfer_id: 1
        })
    ));
    assert_eq!(r.stats().toggle_errors, 1);
    assert_eq!(r.stats().missed_start, 1);
}

#[test]
fn joining_mid_transfer_counts_missed_starts_until_the_next_transfer() {
    let frames = battery_frames(3, 4, 50);
    let mut r = reassembler();
    for f in &frames[2..] {
        assert!(r.push(f, ms(0)).is_err());
    }
    assert_eq!(r.stats().missed_start, 3);
    let next = battery_frames(3, 5, 50);
    assert_eq!(reassemble(&mut r, &next).len(), 1);
}

#[test]
fn a_transfer_idle_past_the_timeout_is_dropped() {
    let frames = battery_frames(3, 4, 50);
    let mut r = Reassembler::new(
        ReassemblerConfig {
            transfer_timeout: ms(100),
            ..ReassemblerConfig::default()
        },
        known_signature,
    );
    assert_eq!(r.push(&frames[0], ms(0)), Ok(None));
    assert_eq!(
        r.push(&frames[1], ms(100)),
        Ok(None),
        "100 ms idle is still on time"
    );
    assert!(matches!(
        r.push(&frames[2], ms(201)),
        Err(TransferError::TimedOut { idle_ms: 101, .. })
    ));
    assert_eq!(r.stats().timed_out, 1);
    // expire() clears abandoned sessions on a tick.
    assert_eq!(r.push(&frames[0], ms(300)), Ok(None));
    assert_eq!(r.expire(ms(350)), 0);
    assert_eq!(r.expire(ms(401)), 1);
    assert_eq!(r.sessions(), 0);
    assert_eq!(r.stats().timed_out, 2);
}

#[test]
fn a_new_start_with_the_same_transfer_id_restarts_the_session() {
    let frames = battery_frames(3, 4, 50);
    let mut r = reassembler();
    r.push(&frames[0], ms(0)).unwrap();
    r.push(&frames[1], ms(1)).unwrap();
    let transfers = reassemble(&mut r, &frames);
    assert_eq!(transfers.len(), 1);
    assert_eq!(r.stats().restarted, 1);
}

#[test]
fn multi_frame_transfers_of_unknown_types_are_refused_for_want_of_a_signature() {
    let id = DroneCanId::message(0, 2000, 5);
    let frames = encode_transfer(&id, 0, 0x1234, &[0; 20]).unwrap();
    let mut r = reassembler();
    assert_eq!(
        r.push(&frames[0], ms(0)),
        Err(TransferError::UnknownDataType {
            kind: DataTypeKind::Message,
            data_type_id: 2000
        })
    );
    // With a lookup that knows it, it reassembles.
    fn lookup(kind: DataTypeKind, id: u16) -> Option<u64> {
        (kind == DataTypeKind::Message && id == 2000).then_some(0x1234)
    }
    let mut r = Reassembler::new(ReassemblerConfig::default(), lookup);
    let t = reassemble(&mut r, &frames);
    assert_eq!(t.len(), 1);
    assert_eq!(
        Message::decode(&t[0]),
        Ok(None),
        "known transfer, unknown message"
    );
}

#[test]
fn the_session_table_stays_within_its_bound() {
    let mut r = Reassembler::new(
        ReassemblerConfig {
            max_sessions: 4,
            ..ReassemblerConfig::default()
        },
        known_signature,
    );
    for node in 1..=10u8 {
        r.push(&battery_frames(node, 0, 1)[0], ms(node.into()))
            .unwrap();
        assert!(r.sessions() <= 4);
    }
    assert_eq!(r.stats().evicted, 6);
    // The newest survive: node 10's transfer still completes.
    let rest = &battery_frames(10, 0, 1)[1..];
    let done: Vec<_> = rest
        .iter()
        .filter_map(|f| r.push(f, ms(20)).unwrap())
        .collect();
    assert_eq!(done.len(), 1);
}

#[test]
fn oversized_transfers_are_cut_off_at_the_payload_bound() {
    let mut r = Reassembler::new(
        ReassemblerConfig {
            max_payload: 20,
            ..ReassemblerConfig::default()
        },
        known_signature,
    );
    let frames = battery_frames(1, 0, 1);
    let results: Vec<_> = frames.iter().map(|f| r.push(f, ms(0))).collect();
    assert!(
        results
            .iter()
            .any(|x| matches!(x, Err(TransferError::TooLong { max: 20, .. })))
    );
    assert_eq!(r.stats().too_long, 1);
}

#[test]
fn standard_remote_and_empty_frames_are_not_dronecan() {
    let mut r = reassembler();
    let std_frame = CanFrame::new(0x123, false, &[0xC0]).unwrap();
    assert!(matches!(
        r.push(&std_frame, ms(0)),
        Err(TransferError::NotDroneCan { .. })
    ));
    let rtr = CanFrame::remote(GOLDEN_NODE_STATUS_ID, true, 8).unwrap();
    assert!(matches!(
        r.push(&rtr, ms(0)),
        Err(TransferError::NotDroneCan { .. })
    ));
    assert_eq!(
        r.push(&frame(GOLDEN_NODE_STATUS_ID, &[]), ms(0)),
        Err(TransferError::Empty)
    );
    assert_eq!(r.stats().not_dronecan, 2);
    assert_eq!(r.stats().empty, 1);
    assert_eq!(r.stats().frames, 3);
}

#[test]
fn battery_info_payloads_of_the_wrong_size_are_errors() {
    let payload = golden_battery().encode().unwrap();
    assert!(
        BatteryInfo::decode(&payload[..22]).is_err(),
        "fixed part cut short"
    );
    let mut long = payload[..23].to_vec();
    long.extend_from_slice(&[b'x'; 32]);
    assert!(BatteryInfo::decode(&long).is_err(), "name over 31 bytes");
    let mut b = golden_battery();
    b.model_name = vec![b'x'; 32];
    assert!(
        b.encode().is_err(),
        "we refuse to send a name over 31 bytes"
    );
    assert!(NodeStatus::decode(&[0; 6]).is_err());
}

#[test]
fn out_of_range_fields_saturate_as_dsdl_says() {
    let mut b = golden_battery();
    b.state_of_health_pct = 200;
    b.voltage_v = 1.0e6;
    b.current_a = f32::NAN;
    let back = BatteryInfo::decode(&b.encode().unwrap()).unwrap();
    assert_eq!(back.state_of_health_pct, 127);
    assert_eq!(back.voltage_v, float16::F16_MAX);
    assert!(back.current_a.is_nan(), "nan means unknown and survives");
}

// ---------------------------------------------------------------------------------------------
// SLCAN

fn decode_all(dec: &mut SlcanDecoder, bytes: &[u8]) -> Vec<Result<SlcanMessage, SlcanError>> {
    dec.feed(bytes).collect()
}

fn slcan_frame(frame: CanFrame) -> SlcanMessage {
    SlcanMessage::Frame {
        frame,
        timestamp_ms: None,
    }
}

#[test]
fn slcan_frames_encode_to_the_golden_lines() {
    let cases: [(CanFrame, &[u8]); 5] = [
        // 't', id 0x123 in 3 digits, length 2, data 0xDE 0xAD, CR.
        (
            CanFrame::new(0x123, false, &[0xDE, 0xAD]).unwrap(),
            b"t1232DEAD\r",
        ),
        // 'T', id in 8 digits, length 8, data, CR: the golden NodeStatus frame.
        (
            frame(GOLDEN_NODE_STATUS_ID, &GOLDEN_NODE_STATUS_FRAME),
            b"T1001552A8100E000040EFBEC7\r",
        ),
        // 'r', id 0x7FF, requested length 3, no data.
        (CanFrame::remote(0x7FF, false, 3).unwrap(), b"r7FF3\r"),
        // 'R', 29-bit id, requested length 0.
        (
            CanFrame::remote(0x1FFF_FFFF, true, 0).unwrap(),
            b"R1FFFFFFF0\r",
        ),
        // Empty data frame.
        (CanFrame::new(0x000, false, &[]).unwrap(), b"t0000\r"),
    ];
    for (f, line) in cases {
        let mut out = Vec::new();
        slcan::encode_frame(&f, &mut out);
        assert_eq!(out, line, "{f:?}");
        let mut dec = SlcanDecoder::new();
        assert_eq!(decode_all(&mut dec, line), vec![Ok(slcan_frame(f))]);
    }
}

#[test]
fn slcan_setup_commands_and_replies_round_trip() {
    let messages = [
        SlcanMessage::SetBitrate(Bitrate::Kbit10),
        SlcanMessage::SetBitrate(Bitrate::Mbit1),
        SlcanMessage::Open,
        SlcanMessage::ListenOnly,
        SlcanMessage::Close,
        SlcanMessage::VersionRequest,
        SlcanMessage::Version(*b"1013"),
        SlcanMessage::StatusFlagsRequest,
        SlcanMessage::StatusFlags(0xA5),
        SlcanMessage::TxAck { extended: true },
        SlcanMessage::TxAck { extended: false },
        SlcanMessage::Ok,
        SlcanMessage::Error,
    ];
    let mut out = Vec::new();
    for m in &messages {
        slcan::encode(m, &mut out);
    }
    assert_eq!(out, b"S0\rS8\rO\rL\rC\rV\rV1013\rF\rFA5\rZ\rz\r\r\x07");
    let mut dec = SlcanDecoder::new();
    let back: Vec<_> = dec.feed(&out).map(Result::unwrap).collect();
    assert_eq!(back, messages);
    for code in 0..=8 {
        let b = Bitrate::from_code(code).unwrap();
        assert_eq!(Bitrate::from_bits_per_second(b.bits_per_second()), Some(b));
    }
    assert_eq!(Bitrate::from_code(6).unwrap().bits_per_second(), 500_000);
    assert_eq!(Bitrate::from_code(9), None);
}

#[test]
fn slcan_frames_may_carry_a_millisecond_timestamp() {
    let mut dec = SlcanDecoder::new();
    let got = decode_all(&mut dec, b"t12320102EA5F\r");
    assert_eq!(
        got,
        vec![Ok(SlcanMessage::Frame {
            frame: CanFrame::new(0x123, false, &[0x01, 0x02]).unwrap(),
            timestamp_ms: Some(0xEA5F)
        })]
    );
}

#[test]
fn the_slcan_decoder_resyncs_after_garbage_and_counts_it() {
    let mut dec = SlcanDecoder::new();
    let mut input = Vec::new();
    input.extend_from_slice(b"\x00\xFF\x13"); // line noise while the adapter powers up
    input.extend_from_slice(b"t1230\r"); // a frame right behind it: recovered
    input.extend_from_slice(b"hello\r"); // a line that is nothing
    input.extend_from_slice(b"t12G0\r"); // a frame with a bad hex digit
    input.extend_from_slice(b"t1239\r"); // length code 9
    input.extend_from_slice(b"t1232AA\r"); // one data byte short
    input.extend_from_slice(b"T200000000\r"); // extended id over 29 bits
    input.extend_from_slice(b"xx\x07"); // noise cut short by a BEL reply
    input.extend_from_slice(b"t0011FF\r");
    let got = decode_all(&mut dec, &input);
    let f123 = CanFrame::new(0x123, false, &[]).unwrap();
    let f001 = CanFrame::new(0x001, false, &[0xFF]).unwrap();
    assert_eq!(got[0], Ok(slcan_frame(f123)));
    assert_eq!(got[1], Err(SlcanError::UnknownCommand { byte: b'h' }));
    assert!(matches!(
        got[2],
        Err(SlcanError::BadHex {
            command: 't',
            position: 3
        })
    ));
    assert_eq!(got[3], Err(SlcanError::BadDlc { dlc: b'9' }));
    assert!(matches!(
        got[4],
        Err(SlcanError::BadLength { command: 't', .. })
    ));
    assert_eq!(got[5], Err(SlcanError::IdOutOfRange { id: 0x2000_0000 }));
    assert_eq!(got[6], Err(SlcanError::Unterminated { len: 2 }));
    assert_eq!(got[7], Ok(SlcanMessage::Error));
    assert_eq!(got[8], Ok(slcan_frame(f001)));
    assert_eq!(got.len(), 9);
    let s = dec.stats();
    assert_eq!(s.frames, 2);
    assert_eq!(s.errors, 6);
    assert_eq!(s.resyncs, 1);
    assert_eq!(s.bytes, input.len() as u64);
}

#[test]
fn an_endless_slcan_line_is_bounded_and_the_frame_after_it_survives() {
    let mut dec = SlcanDecoder::new();
    let mut input = vec![b'5'; 1000];
    input.extend_from_slice(b"t1230\r");
    input.extend_from_slice(b"\r");
    let got = decode_all(&mut dec, &input);
    assert_eq!(
        got,
        vec![
            Ok(slcan_frame(CanFrame::new(0x123, false, &[]).unwrap())),
            Ok(SlcanMessage::Ok)
        ]
    );
    let mut dec = SlcanDecoder::new();
    let got = decode_all(&mut dec, &[b'5'; 100]);
    assert!(got.is_empty(), "no terminator, nothing yet");
    assert_eq!(
        decode_all(&mut dec, b"\r"),
        vec![Err(SlcanError::LineTooLong {
            len: 100,
            max: MAX_LINE
        })]
    );
}

#[test]
fn slcan_lines_split_across_reads_decode_once_complete() {
    let mut out = Vec::new();
    for f in &battery_frames(7, 3, 42) {
        slcan::encode_frame(f, &mut out);
    }
    let mut dec = SlcanDecoder::new();
    let mut frames = Vec::new();
    for chunk in out.chunks(3) {
        for m in dec.feed(chunk) {
            if let Ok(SlcanMessage::Frame { frame, .. }) = m {
                frames.push(frame);
            }
        }
    }
    assert_eq!(frames, battery_frames(7, 3, 42));
}

// ---------------------------------------------------------------------------------------------
// candump

#[test]
fn candump_lines_parse_and_format_exactly() {
    let line = "(1700000000.123456) can0 1234ABCD#DEADBEEF";
    let rec = candump::parse_line(line).unwrap();
    assert_eq!(rec.timestamp, Duration::new(1_700_000_000, 123_456_000));
    assert_eq!(rec.interface, "can0");
    assert_eq!(
        rec.frame,
        CanFrame::new(0x1234_ABCD, true, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap()
    );
    assert_eq!(rec.to_line(), line);

    let cases: [(&str, CanFrame); 5] = [
        (
            "(0.000001) vcan0 123#",
            CanFrame::new(0x123, false, &[]).unwrap(),
        ),
        (
            "(1.500000) can1 7FF#R",
            CanFrame::remote(0x7FF, false, 0).unwrap(),
        ),
        (
            "(2.000000) can1 00000001#R8",
            CanFrame::remote(1, true, 8).unwrap(),
        ),
        (
            "(3.000000) slcan0 1001552A#100E000040EFBEC7",
            frame(GOLDEN_NODE_STATUS_ID, &GOLDEN_NODE_STATUS_FRAME),
        ),
        (
            "(4.000000) can0 000#00",
            CanFrame::new(0, false, &[0]).unwrap(),
        ),
    ];
    for (line, f) in cases {
        let rec = candump::parse_line(line).unwrap();
        assert_eq!(rec.frame, f, "{line}");
        assert_eq!(rec.to_line(), line);
    }
}

#[test]
fn candump_accepts_what_cansend_and_candump_x_write() {
    let rec = candump::parse_line("  (10.5) can0 123#de.ad.be.ef T\n").unwrap();
    assert_eq!(rec.timestamp, Duration::from_millis(10_500));
    assert_eq!(rec.frame.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
    assert_eq!(rec.to_line(), "(10.500000) can0 123#DEADBEEF");
}

#[test]
fn malformed_candump_lines_say_what_is_wrong() {
    let cases: [(&str, CandumpError); 12] = [
        ("", CandumpError::BadTimestamp),
        ("1700000000.1 can0 123#00", CandumpError::BadTimestamp),
        ("(17x.1) can0 123#00", CandumpError::BadTimestamp),
        ("(1.1234567890) can0 123#00", CandumpError::BadTimestamp),
        ("(1.0)", CandumpError::BadInterface),
        ("(1.0) can0", CandumpError::MissingHash),
        ("(1.0) can0 123##500", CandumpError::FdUnsupported),
        (
            "(1.0) can0 1234#00",
            CandumpError::BadIdLength { digits: 4 },
        ),
        (
            "(1.0) can0 800#00",
            CandumpError::IdOutOfRange { id: 0x800 },
        ),
        ("(1.0) can0 123#0", CandumpError::BadData),
        (
            "(1.0) can0 123#000102030405060708",
            CandumpError::DataTooLong { len: 9 },
        ),
        ("(1.0) can0 123#00 extra", CandumpError::Trailing),
    ];
    for (line, err) in cases {
        assert_eq!(candump::parse_line(line), Err(err), "{line:?}");
    }
    assert_eq!(
        candump::parse_line("(1.0) can0 123#R9"),
        Err(CandumpError::BadRemoteLength)
    );
}

#[test]
fn a_candump_log_replays_through_the_reassembler() {
    let mut log = String::new();
    for (i, f) in battery_frames(12, 9, 77).iter().enumerate() {
        let rec = CandumpRecord {
            timestamp: Duration::from_micros(1_700_000_000_000_000 + 250 * i as u64),
            interface: "can0".into(),
            frame: *f,
        };
        log.push_str(&rec.to_line());
        log.push('\n');
    }
    log.push('\n');
    let mut r = reassembler();
    let mut transfers = Vec::new();
    for (_, rec) in candump::parse_log(&log) {
        let rec = rec.unwrap();
        if let Some(t) = r.push(&rec.frame, rec.timestamp).unwrap() {
            transfers.push(t);
        }
    }
    assert_eq!(transfers.len(), 1);
    let Some(Message::BatteryInfo(b)) = Message::decode(&transfers[0]).unwrap() else {
        panic!("battery info expected");
    };
    assert_eq!(b.state_of_charge_pct, 77);
}

// ---------------------------------------------------------------------------------------------
// Interop with pydronecan and python-can

/// A Python function `describe(transfer)` that prints one "key=value ..." line for a decoded
/// pydronecan transfer; shared by the scripts below.
macro_rules! py_describe {
    () => {
        r#"
import dronecan
from dronecan import transport

def describe(t):
    m = t.payload
    head = "src=%d tid=%d prio=%d" % (t.source_node_id, t.transfer_id, t.transfer_priority)
    name = dronecan.get_dronecan_data_type(m).full_name
    if name == "uavcan.equipment.power.BatteryInfo":
        print("battery", head, "temperature=%r voltage=%r current=%r power=%r remaining=%r full=%r hours=%r flags=%d soh=%d soc=%d stdev=%d battery_id=%d instance=%d name=%s" % (
            m.temperature, m.voltage, m.current, m.average_power_10sec, m.remaining_capacity_wh,
            m.full_charge_capacity_wh, m.hours_to_full_charge, m.status_flags, m.state_of_health_pct,
            m.state_of_charge_pct, m.state_of_charge_pct_stdev, m.battery_id, m.model_instance_id,
            bytes(m.model_name).hex() or "-"), flush=True)
    elif name == "uavcan.protocol.NodeStatus":
        print("node", head, "uptime=%d health=%d mode=%d sub_mode=%d vendor=%d" % (
            m.uptime_sec, m.health, m.mode, m.sub_mode, m.vendor_specific_status_code), flush=True)
    else:
        print("other", name, flush=True)
"#
    };
}

/// Reassembles and decodes "ID DATA" hex lines with pydronecan's own transport classes and
/// prints one line per transfer.
const PYDRONECAN_DECODE: &str = concat!(
    py_describe!(),
    r#"
import sys
mgr = transport.TransferManager()
for line in sys.stdin.read().split("\n"):
    if not line.strip():
        continue
    mid, data = line.split()
    frames = mgr.receive_frame(transport.Frame(int(mid, 16), bytes.fromhex(data)))
    if frames:
        t = transport.Transfer()
        t.from_frames(frames)
        describe(t)
"#
);

/// Encodes 16 modules' BatteryInfo and NodeStatus with pydronecan, interleaves their frames as
/// a bus would, and prints "F id data" per frame and "E ..." (pydronecan's own decoding of each
/// transfer, the ground truth) per transfer.
const PYDRONECAN_ENCODE: &str = r#"
import dronecan
from dronecan import transport
P = dronecan.uavcan.equipment.power.BatteryInfo
per_node, expected = [], []
for i in range(16):
    node = 10 + i
    m = P(temperature=293.15 + i * 1.7, voltage=14.8 + i * 0.137, current=-3.3 + i * 2.71,
          average_power_10sec=150.5 + i * 11.1, remaining_capacity_wh=44.4 - i * 2.2,
          full_charge_capacity_wh=81.0, hours_to_full_charge=float("nan") if i == 3 else 0.25 * i,
          status_flags=(1 | (64 if i % 5 == 0 else 0) | (i << 7)) & 0x7FF, state_of_health_pct=90 + (i % 8),
          state_of_charge_pct=100 - 5 * i, state_of_charge_pct_stdev=i % 4, battery_id=i,
          model_instance_id=0xA0000000 + i)
    m.model_name = ("Module %d LiPo 4S" % i)[: (i * 2) % 32]
    bt = transport.Transfer(transfer_id=i % 32, source_node_id=node, payload=m, transfer_priority=16)
    ns = dronecan.uavcan.protocol.NodeStatus(uptime_sec=1000 * i + 7, health=i % 4, mode=[0, 1, 2, 3, 7][i % 5],
          sub_mode=i % 8, vendor_specific_status_code=0x1234 + i)
    nt = transport.Transfer(transfer_id=(i + 3) % 32, source_node_id=node, payload=ns, transfer_priority=20)
    for t in (bt, nt):
        frames = t.to_frames()
        per_node.append(frames)
        back = transport.Transfer()
        back.from_frames(frames)
        v = back.payload
        if dronecan.get_dronecan_data_type(v).full_name.endswith("BatteryInfo"):
            expected.append("E battery src=%d temperature=%r voltage=%r current=%r power=%r remaining=%r full=%r hours=%r flags=%d soh=%d soc=%d stdev=%d battery_id=%d instance=%d name=%s" % (
                node, v.temperature, v.voltage, v.current, v.average_power_10sec, v.remaining_capacity_wh,
                v.full_charge_capacity_wh, v.hours_to_full_charge, v.status_flags, v.state_of_health_pct,
                v.state_of_charge_pct, v.state_of_charge_pct_stdev, v.battery_id, v.model_instance_id,
                bytes(v.model_name).hex() or "-"))
        else:
            expected.append("E node src=%d uptime=%d health=%d mode=%d sub_mode=%d vendor=%d" % (
                node, v.uptime_sec, v.health, v.mode, v.sub_mode, v.vendor_specific_status_code))
depth = max(len(f) for f in per_node)
for k in range(depth):
    for frames in per_node:
        if k < len(frames):
            print("F %08x %s" % (frames[k].message_id, bytes(frames[k].bytes).hex()))
for e in expected:
    print(e)
"#;

fn fields(line: &str) -> HashMap<String, String> {
    line.split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

fn py_float(s: &str) -> f64 {
    match s {
        "nan" => f64::NAN,
        "inf" => f64::INFINITY,
        "-inf" => f64::NEG_INFINITY,
        _ => s.parse().unwrap(),
    }
}

fn same_float(ours: f32, theirs: &str) -> bool {
    let theirs = py_float(theirs);
    (theirs.is_nan() && ours.is_nan()) || f64::from(ours) == theirs
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn check_battery(b: &BatteryInfo, f: &HashMap<String, String>) {
    for (key, ours) in [
        ("temperature", b.temperature_k),
        ("voltage", b.voltage_v),
        ("current", b.current_a),
        ("power", b.average_power_10sec_w),
        ("remaining", b.remaining_capacity_wh),
        ("full", b.full_charge_capacity_wh),
        ("hours", b.hours_to_full_charge_h),
    ] {
        assert!(
            same_float(ours, &f[key]),
            "{key}: ours {ours}, theirs {}",
            f[key]
        );
    }
    assert_eq!(f["flags"], b.status_flags.bits().to_string());
    assert_eq!(f["soh"], b.state_of_health_pct.to_string());
    assert_eq!(f["soc"], b.state_of_charge_pct.to_string());
    assert_eq!(f["stdev"], b.state_of_charge_pct_stdev.to_string());
    assert_eq!(f["battery_id"], b.battery_id.to_string());
    assert_eq!(f["instance"], b.model_instance_id.to_string());
    let name = if b.model_name.is_empty() {
        "-".to_owned()
    } else {
        hex(&b.model_name)
    };
    assert_eq!(f["name"], name);
}

fn check_node(n: &NodeStatus, f: &HashMap<String, String>) {
    assert_eq!(f["uptime"], n.uptime_sec.to_string());
    assert_eq!(f["health"], n.health.bits().to_string());
    assert_eq!(f["mode"], n.mode.bits().to_string());
    assert_eq!(f["sub_mode"], n.sub_mode.to_string());
    assert_eq!(f["vendor"], n.vendor_specific_status_code.to_string());
}

/// Values that are not exact in float16, so both sides round.
fn module_battery(i: u8) -> BatteryInfo {
    let x = f32::from(i);
    BatteryInfo {
        temperature_k: 290.3 + x,
        voltage_v: 13.37 + 0.21 * x,
        current_a: 25.1 - 3.3 * x,
        average_power_10sec_w: 333.3,
        remaining_capacity_wh: 12.34 * x,
        full_charge_capacity_wh: 99.9,
        hours_to_full_charge_h: if i == 2 { f32::NAN } else { 0.1 * x },
        status_flags: BatteryStatusFlags::from_bits_truncate(u16::from(i) * 97),
        state_of_health_pct: if i == 1 { 127 } else { 80 + i },
        state_of_charge_pct: 100 - 9 * i,
        state_of_charge_pct_stdev: 3,
        battery_id: i,
        model_instance_id: 0xFFFF_FFF0 + u32::from(i),
        model_name: b"ParcelGCS sim pack 4S2P LiPo v1!"[..usize::from(i) * 4 % 32].to_vec(),
    }
}

#[test]
fn pydronecan_decodes_our_battery_info_and_node_status_frames() {
    let mut input = String::new();
    let mut sent = Vec::new();
    for i in 0..8u8 {
        let node = 100 + i;
        let battery = module_battery(i);
        let status = NodeStatus {
            uptime_sec: u32::MAX - u32::from(i),
            health: Health::from_bits(i),
            mode: Mode::from_bits(i),
            sub_mode: i % 8,
            vendor_specific_status_code: 0xFF00 | u16::from(i),
        };
        for (m, tid) in [
            (Message::BatteryInfo(battery), i),
            (Message::NodeStatus(status), 31 - i),
        ] {
            for f in m.to_frames(i + 1, node, tid).unwrap() {
                input.push_str(&format!("{:08x} {}\n", f.id(), hex(f.data())));
            }
            sent.push((node, tid, i + 1, m));
        }
    }
    let out = run_python(PYDRONECAN_DECODE, input.as_bytes());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines.len(),
        sent.len(),
        "pydronecan completed every transfer:\n{text}"
    );
    for (line, (node, tid, prio, m)) in lines.iter().zip(&sent) {
        let f = fields(line);
        assert_eq!(f["src"], node.to_string());
        assert_eq!(f["tid"], tid.to_string());
        assert_eq!(f["prio"], prio.to_string());
        match m {
            Message::BatteryInfo(b) => {
                assert!(line.starts_with("battery "), "{line}");
                // Compare with what we would decode: the float16 rounding is the same.
                let ours = BatteryInfo::decode(&b.encode().unwrap()).unwrap();
                check_battery(&ours, &f);
            }
            Message::NodeStatus(n) => {
                assert!(line.starts_with("node "), "{line}");
                check_node(n, &f);
            }
        }
    }
}

#[test]
fn we_decode_pydronecans_interleaved_frames_from_sixteen_modules() {
    let out = run_python(PYDRONECAN_ENCODE, b"");
    let text = String::from_utf8(out.stdout).unwrap();
    let mut r = reassembler();
    let mut got: HashMap<(u8, &'static str), Message> = HashMap::new();
    let mut expected = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut parts = line.split_whitespace();
        match parts.next() {
            Some("F") => {
                let id = u32::from_str_radix(parts.next().unwrap(), 16).unwrap();
                let data_hex = parts.next().unwrap();
                let data: Vec<u8> = (0..data_hex.len())
                    .step_by(2)
                    .map(|k| u8::from_str_radix(&data_hex[k..k + 2], 16).unwrap())
                    .collect();
                let t = r.push(&frame(id, &data), ms(i as u64)).unwrap();
                if let Some(t) = t {
                    let m = Message::decode(&t).unwrap().unwrap();
                    let kind = match m {
                        Message::BatteryInfo(_) => "battery",
                        Message::NodeStatus(_) => "node",
                    };
                    assert!(got.insert((t.id.source_node_id, kind), m).is_none());
                }
            }
            Some("E") => expected.push(line.to_owned()),
            _ => panic!("unexpected line {line}"),
        }
    }
    assert_eq!(expected.len(), 32);
    assert_eq!(got.len(), 32, "every transfer completed");
    assert_eq!(r.stats().errors(), 0);
    for e in &expected {
        let f = fields(e);
        let src: u8 = f["src"].parse().unwrap();
        if e.starts_with("E battery") {
            let Message::BatteryInfo(b) = &got[&(src, "battery")] else {
                unreachable!()
            };
            check_battery(b, &f);
        } else {
            let Message::NodeStatus(n) = &got[&(src, "node")] else {
                unreachable!()
            };
            check_node(n, &f);
        }
    }
}

#[test]
fn pydronecan_encodes_the_golden_battery_info_to_the_same_frames() {
    let script = r#"
import dronecan
from dronecan import transport
m = dronecan.uavcan.equipment.power.BatteryInfo(temperature=298.0, voltage=16.5, current=12.25,
    average_power_10sec=200.0, remaining_capacity_wh=40.0, full_charge_capacity_wh=80.0,
    hours_to_full_charge=0.0, status_flags=0x101, state_of_health_pct=95, state_of_charge_pct=50,
    state_of_charge_pct_stdev=2, battery_id=3, model_instance_id=0x12345678)
m.model_name = "PG-4S"
for f in transport.Transfer(transfer_id=5, source_node_id=42, payload=m, transfer_priority=16).to_frames():
    print("%08x %s" % (f.message_id, bytes(f.bytes).hex()))
n = dronecan.uavcan.protocol.NodeStatus(uptime_sec=3600, health=1, mode=0, sub_mode=0, vendor_specific_status_code=0xBEEF)
for f in transport.Transfer(transfer_id=7, source_node_id=42, payload=n, transfer_priority=16).to_frames():
    print("%08x %s" % (f.message_id, bytes(f.bytes).hex()))
"#;
    let out = run_python(script, b"");
    let mut expected = String::new();
    for d in GOLDEN_BATTERY_FRAMES {
        expected.push_str(&format!("{GOLDEN_BATTERY_ID:08x} {}\n", hex(d)));
    }
    expected.push_str(&format!(
        "{GOLDEN_NODE_STATUS_ID:08x} {}\n",
        hex(&GOLDEN_NODE_STATUS_FRAME)
    ));
    assert_eq!(String::from_utf8(out.stdout).unwrap(), expected);
}

/// Opens python-can's slcan bus on the slave side of a pty pair, reports the set-up commands it
/// wrote, hands it our SLCAN bytes (stdin) on the master side, prints every frame it reads, then
/// sends two frames of its own and prints the bytes it wrote for them.
const PYTHON_CAN_SLCAN: &str = r#"
import os, sys, select, can
ours = sys.stdin.buffer.read()
count = ours.count(b"\r")
master, slave = os.openpty()
bus = can.Bus(interface="slcan", channel=os.ttyname(slave), bitrate=500000, sleep_after_open=0)

def read_until(n_cr):
    buf = b""
    while buf.count(b"\r") < n_cr:
        r, _, _ = select.select([master], [], [], 10)
        if not r:
            raise SystemExit("timeout waiting for python-can output: %r" % buf)
        buf += os.read(master, 4096)
    return buf

# can.Bus() has written and flushed its set-up lines before it returns: drain them all.
setup = read_until(1)
while select.select([master], [], [], 0)[0]:
    setup += os.read(master, 4096)
print("SETUP", setup.hex())
os.write(master, ours)
for _ in range(count):
    m = bus.recv(timeout=10)
    if m is None:
        raise SystemExit("python-can read nothing")
    print("RX %x %d %d %d %s" % (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data).hex() or "-"))
bus.send(can.Message(arbitration_id=0x1004442A, is_extended_id=True, data=bytes([1, 2, 3, 0x85])))
bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=4))
print("TX", read_until(2).hex())
bus.shutdown()
"#;

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|k| u8::from_str_radix(&s[k..k + 2], 16).unwrap())
        .collect()
}

#[test]
fn python_can_reads_our_slcan_output_over_a_pty_and_we_read_its() {
    let mut ours = battery_frames(42, 5, 50);
    ours.push(CanFrame::new(0x123, false, &[0xAB]).unwrap());
    ours.push(CanFrame::new(0x000, false, &[]).unwrap());
    ours.push(CanFrame::remote(0x7FF, false, 8).unwrap());
    ours.push(CanFrame::remote(0x1ABC_DEF0, true, 2).unwrap());
    let mut bytes = Vec::new();
    for f in &ours {
        slcan::encode_frame(f, &mut bytes);
    }
    let out = run_python(PYTHON_CAN_SLCAN, &bytes);
    let text = String::from_utf8(out.stdout).unwrap();
    let mut rx = Vec::new();
    let mut dec = SlcanDecoder::new();
    for line in text.lines() {
        let mut p = line.split_whitespace();
        match p.next() {
            Some("SETUP") => {
                let cmds: Vec<_> = dec.feed(&unhex(p.next().unwrap())).collect();
                // python-can 4.6 closes, sets the bitrate, writes an empty line for "no CAN FD
                // data bitrate" (a bare CR, which reads as the OK reply), and opens twice (once in
                // set_bitrate, once in the constructor).
                assert_eq!(
                    cmds,
                    vec![
                        Ok(SlcanMessage::Close),
                        Ok(SlcanMessage::SetBitrate(Bitrate::Kbit500)),
                        Ok(SlcanMessage::Ok),
                        Ok(SlcanMessage::Open),
                        Ok(SlcanMessage::Open),
                    ],
                );
            }
            Some("RX") => {
                let id = u32::from_str_radix(p.next().unwrap(), 16).unwrap();
                let ext = p.next().unwrap() == "1";
                let rtr = p.next().unwrap() == "1";
                let dlc: u8 = p.next().unwrap().parse().unwrap();
                let data = p.next().unwrap();
                let f = if rtr {
                    CanFrame::remote(id, ext, dlc).unwrap()
                } else {
                    let d = if data == "-" { Vec::new() } else { unhex(data) };
                    assert_eq!(usize::from(dlc), d.len());
                    CanFrame::new(id, ext, &d).unwrap()
                };
                rx.push(f);
            }
            Some("TX") => {
                let got: Vec<_> = dec.feed(&unhex(p.next().unwrap())).collect();
                assert_eq!(
                    got,
                    vec![
                        Ok(slcan_frame(frame(0x1004_442A, &[1, 2, 3, 0x85]))),
                        Ok(slcan_frame(CanFrame::remote(0x7FF, false, 4).unwrap())),
                    ]
                );
            }
            _ => panic!("unexpected line {line}"),
        }
    }
    assert_eq!(rx, ours, "python-can read every frame as we wrote it");
    assert_eq!(dec.stats().errors, 0);
}

/// Runs pydronecan's own SLCAN driver on the slave side of a pty pair while this script plays
/// the adapter's command side on the master (an OK for each set-up command). Reports the set-up
/// lines the driver wrote, hands it our SLCAN bytes (stdin) and prints every transfer it
/// decodes, then has the driver send a BatteryInfo and a NodeStatus encoded by pydronecan and
/// prints the SLCAN bytes it wrote for them ("TX"), with pydronecan's reading of each ("E").
const PYDRONECAN_SLCAN: &str = concat!(
    py_describe!(),
    r#"
import os, sys, threading
from dronecan.driver.slcan import SLCAN
from dronecan.driver.common import CANFrame
ours = sys.stdin.buffer.read()
master, slave = os.openpty()
written = bytearray()
cond = threading.Condition()
opened = [False]

def adapter():
    pending = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            return
        with cond:
            written.extend(chunk)
            cond.notify_all()
        if not opened[0]:
            pending += chunk
            while b"\r" in pending:
                line, pending = pending.split(b"\r", 1)
                os.write(master, b"\r")
                if line == b"F":
                    opened[0] = True

threading.Thread(target=adapter, daemon=True).start()
drv = SLCAN(os.ttyname(slave), bitrate=1000000)
with cond:
    print("SETUP", bytes(written).hex(), flush=True)
    del written[:]
os.write(master, ours)
mgr = transport.TransferManager()
for _ in range(ours.count(b"\r")):
    f = drv.receive(timeout=10)
    if f is None:
        raise SystemExit("pydronecan's slcan driver read nothing")
    frames = mgr.receive_frame(transport.Frame(f.id, f.data))
    if frames:
        t = transport.Transfer()
        t.from_frames(frames)
        describe(t)
m = dronecan.uavcan.equipment.power.BatteryInfo(temperature=310.5, voltage=14.1, current=33.3,
    average_power_10sec=470.0, remaining_capacity_wh=12.5, full_charge_capacity_wh=80.0,
    hours_to_full_charge=0.0, status_flags=1 | 32, state_of_health_pct=88, state_of_charge_pct=17,
    state_of_charge_pct_stdev=4, battery_id=6, model_instance_id=606)
m.model_name = "Tattu 4S 5200"
n = dronecan.uavcan.protocol.NodeStatus(uptime_sec=99, health=2, mode=0, sub_mode=0, vendor_specific_status_code=7)
sent = 0
for payload, tid in ((m, 11), (n, 12)):
    t = transport.Transfer(transfer_id=tid, source_node_id=66, payload=payload, transfer_priority=16)
    frames = t.to_frames()
    for f in frames:
        drv.send_frame(CANFrame(f.message_id, f.bytes, True))
        sent += 1
    back = transport.Transfer()
    back.from_frames(frames)
    sys.stdout.write("E ")
    describe(back)
with cond:
    if not cond.wait_for(lambda: written.count(b"\r") >= sent, timeout=10):
        raise SystemExit("pydronecan's slcan driver wrote too little: %r" % bytes(written))
    print("TX", bytes(written).hex(), flush=True)
drv.close()
"#
);

#[test]
fn pydronecans_slcan_driver_and_ours_read_each_other() {
    let mut bytes = Vec::new();
    let sent = [
        Message::BatteryInfo(module_battery(5)),
        Message::NodeStatus(golden_node_status()),
    ];
    for (i, m) in sent.iter().enumerate() {
        for f in m.to_frames(16, 21, i as u8).unwrap() {
            slcan::encode_frame(&f, &mut bytes);
        }
    }
    let out = run_python(PYDRONECAN_SLCAN, &bytes);
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();

    // pydronecan opens an adapter with: an empty command, C, S8, O, F.
    let setup = lines.next().unwrap().strip_prefix("SETUP ").unwrap();
    let mut dec = SlcanDecoder::new();
    let cmds: Vec<_> = dec.feed(&unhex(setup)).collect();
    assert_eq!(
        cmds,
        vec![
            Ok(SlcanMessage::Ok),
            Ok(SlcanMessage::Close),
            Ok(SlcanMessage::SetBitrate(Bitrate::Mbit1)),
            Ok(SlcanMessage::Open),
            Ok(SlcanMessage::StatusFlagsRequest),
        ]
    );

    // It read our frames into both transfers.
    let battery = fields(lines.next().unwrap());
    assert_eq!(battery["src"], "21");
    let ours = BatteryInfo::decode(&module_battery(5).encode().unwrap()).unwrap();
    check_battery(&ours, &battery);
    check_node(&golden_node_status(), &fields(lines.next().unwrap()));

    // And we read what its driver wrote.
    let expected_battery = fields(lines.next().unwrap());
    let expected_node = fields(lines.next().unwrap());
    let tx = lines.next().unwrap().strip_prefix("TX ").unwrap();
    let mut r = reassembler();
    let mut got = Vec::new();
    for m in dec.feed(&unhex(tx)) {
        let SlcanMessage::Frame { frame, .. } = m.unwrap() else {
            panic!("only frames expected");
        };
        if let Some(t) = r.push(&frame, ms(0)).unwrap() {
            assert_eq!(t.id.source_node_id, 66);
            got.push(Message::decode(&t).unwrap().unwrap());
        }
    }
    let [Message::BatteryInfo(b), Message::NodeStatus(n)] = &got[..] else {
        panic!("a battery info and a node status expected, got {got:?}");
    };
    check_battery(b, &expected_battery);
    assert_eq!(b.model_name_lossy(), "Tattu 4S 5200");
    check_node(n, &expected_node);
    assert_eq!(dec.stats().errors, 0);
    assert!(lines.next().is_none());
}

// ---------------------------------------------------------------------------------------------
// Properties

fn arb_frame() -> impl Strategy<Value = CanFrame> {
    (
        any::<bool>(),
        any::<bool>(),
        any::<u32>(),
        proptest::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(ext, rtr, id, data)| {
            let id = if ext { id & 0x1FFF_FFFF } else { id & 0x7FF };
            if rtr {
                CanFrame::remote(id, ext, data.len() as u8).unwrap()
            } else {
                CanFrame::new(id, ext, &data).unwrap()
            }
        })
}

fn arb_battery() -> impl Strategy<Value = BatteryInfo> {
    (
        proptest::array::uniform7(any::<u16>()),
        (0u16..0x800, 0u8..128, 0u8..128, 0u8..128),
        (any::<u8>(), any::<u32>()),
        proptest::collection::vec(any::<u8>(), 0..=31),
    )
        .prop_map(|(f, (flags, soh, soc, sd), (id, inst), name)| {
            // Only values exactly representable in float16 (NaN aside, which never compares
            // equal) round-trip bit for bit.
            let v = |h: u16| {
                let x = float16::f32_from_f16_bits(h);
                if x.is_nan() { 0.0 } else { x }
            };
            BatteryInfo {
                temperature_k: v(f[0]),
                voltage_v: v(f[1]),
                current_a: v(f[2]),
                average_power_10sec_w: v(f[3]),
                remaining_capacity_wh: v(f[4]),
                full_charge_capacity_wh: v(f[5]),
                hours_to_full_charge_h: v(f[6]),
                status_flags: BatteryStatusFlags::from_bits_truncate(flags),
                state_of_health_pct: soh,
                state_of_charge_pct: soc,
                state_of_charge_pct_stdev: sd,
                battery_id: id,
                model_instance_id: inst,
                model_name: name,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic_the_message_decoders(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
        let _ = BatteryInfo::decode(&bytes);
        let _ = NodeStatus::decode(&bytes);
    }

    #[test]
    fn random_frames_never_panic_the_reassembler(
        frames in proptest::collection::vec((arb_frame(), 0u64..3000), 0..200)
    ) {
        let mut r = Reassembler::new(
            ReassemblerConfig { max_sessions: 8, max_payload: 64, ..ReassemblerConfig::default() },
            |_, _| Some(0),
        );
        let mut now = Duration::ZERO;
        for (f, dt) in &frames {
            now += Duration::from_millis(*dt);
            if let Ok(Some(t)) = r.push(f, now) {
                let _ = Message::decode(&t);
            }
            prop_assert!(r.sessions() <= 8);
        }
        prop_assert_eq!(r.stats().frames, frames.len() as u64);
    }

    #[test]
    fn random_identifiers_never_panic_and_valid_ones_rebuild(raw in any::<u32>()) {
        if let Ok(id) = DroneCanId::from_raw(raw) {
            prop_assert_eq!(id.to_raw(), Ok(raw));
        }
    }

    #[test]
    fn random_bytes_never_panic_the_slcan_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut dec = SlcanDecoder::new();
        let n = dec.feed(&bytes).count();
        prop_assert!(n as u64 <= dec.stats().messages + dec.stats().errors);
        prop_assert_eq!(dec.stats().bytes, bytes.len() as u64);
    }

    #[test]
    fn random_slcan_looking_text_never_panics_the_decoder(s in "[tTrRSOCVzZL0-9A-Fa-f\r\x07]{0,200}") {
        let mut dec = SlcanDecoder::new();
        let _ = dec.feed(s.as_bytes()).count();
    }

    #[test]
    fn random_text_never_panics_the_candump_parser(s in "\\PC{0,80}", t in "[(0-9.) a-z#A-FR]{0,60}") {
        let _ = candump::parse_line(&s);
        let _ = candump::parse_line(&t);
        let _ = candump::parse_log(&format!("{s}\n{t}")).count();
    }

    #[test]
    fn any_frame_survives_slcan_and_candump(f in arb_frame(), secs in 0u64..4_000_000_000, us in 0u32..1_000_000) {
        let mut out = Vec::new();
        slcan::encode_frame(&f, &mut out);
        let mut dec = SlcanDecoder::new();
        let back: Vec<_> = dec.feed(&out).collect();
        prop_assert_eq!(back, vec![Ok(slcan_frame(f))]);
        let rec = CandumpRecord { timestamp: Duration::new(secs, us * 1000), interface: "can0".into(), frame: f };
        prop_assert_eq!(candump::parse_line(&rec.to_line()), Ok(rec));
    }

    #[test]
    fn any_battery_info_survives_frames_and_reassembly(
        b in arb_battery(), node in 1u8..=127, tid in 0u8..32, prio in 0u8..32
    ) {
        let frames = Message::BatteryInfo(b.clone()).to_frames(prio, node, tid).unwrap();
        let mut r = reassembler();
        let t = reassemble(&mut r, &frames);
        prop_assert_eq!(t.len(), 1);
        prop_assert_eq!(Message::decode(&t[0]).unwrap(), Some(Message::BatteryInfo(b)));
    }

    #[test]
    fn any_payload_survives_frames_and_reassembly(
        payload in proptest::collection::vec(any::<u8>(), 0..300), tid in 0u8..32
    ) {
        let id = DroneCanId::message(3, BATTERY_INFO_DTID, 9);
        let frames = encode_transfer(&id, tid, BATTERY_INFO_SIGNATURE, &payload).unwrap();
        let mut r = reassembler();
        let t = reassemble(&mut r, &frames);
        prop_assert_eq!(t.len(), 1);
        prop_assert_eq!(&t[0].payload, &payload);
    }
}
