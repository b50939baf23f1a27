//! Writes the seed corpora of every fuzz target into `corpus/<target>/` (or the folder given as
//! the first argument): valid inputs made by our encoders — the same encoders whose output the
//! golden-vector tests pin byte for byte and the Python peers parse — plus the NTRIP replies of
//! the golden tests and the shipped config examples. Run it before fuzzing:
//! `cargo run --bin seeds` (from `fuzz/`).

use std::error::Error;
use std::fs;
use std::path::{Path, PathBuf};

use parcelgcs_protocols::dronecan::{
    BATTERY_INFO_DTID, BATTERY_INFO_SIGNATURE, BatteryInfo, BatteryStatusFlags, CanFrame,
    DroneCanId, Health, Mode, NODE_STATUS_DTID, NODE_STATUS_SIGNATURE, NodeStatus, encode_transfer,
};
use parcelgcs_protocols::mav::Encoder;
use parcelgcs_protocols::mav::common::*;
use parcelgcs_protocols::natnet::{self, FrameOfData, RigidBody, Version};
use parcelgcs_protocols::rtcm::encode_frame;
use parcelgcs_protocols::rtcm::gps_rtcm::Fragmenter;
use parcelgcs_protocols::{candump, slcan};

type Result<T> = std::result::Result<T, Box<dyn Error>>;

fn write(dir: &Path, target: &str, name: &str, bytes: &[u8]) -> Result<()> {
    let d = dir.join(target);
    fs::create_dir_all(&d)?;
    fs::write(d.join(name), bytes)?;
    Ok(())
}

/// An RTCM3 payload that starts with `number` in its 12 message-number bits, `len` bytes long.
fn rtcm_payload(number: u16, len: usize) -> Vec<u8> {
    let mut p: Vec<u8> = (0..len).map(|i| (i * 37 % 251) as u8).collect();
    if let Some(b) = p.get_mut(0) {
        *b = (number >> 4) as u8;
    }
    if let Some(b) = p.get_mut(1) {
        *b = ((number & 0x0F) << 4) as u8 | (*b & 0x0F);
    }
    p
}

fn battery_frames(node: u8) -> Result<Vec<CanFrame>> {
    let info = BatteryInfo {
        temperature_k: 298.0,
        voltage_v: 15.6,
        current_a: 12.5,
        average_power_10sec_w: 190.0,
        remaining_capacity_wh: 40.0,
        full_charge_capacity_wh: 55.0,
        hours_to_full_charge_h: 0.0,
        status_flags: BatteryStatusFlags::IN_USE,
        state_of_health_pct: 98,
        state_of_charge_pct: 72,
        state_of_charge_pct_stdev: 2,
        battery_id: node,
        model_instance_id: 7,
        model_name: b"parcel-module-4s".to_vec(),
    };
    let id = DroneCanId::message(16, BATTERY_INFO_DTID, node);
    let mut frames = encode_transfer(&id, node % 32, BATTERY_INFO_SIGNATURE, &info.encode()?)?;
    let status = NodeStatus {
        uptime_sec: 120,
        health: Health::Ok,
        mode: Mode::Operational,
        sub_mode: 0,
        vendor_specific_status_code: 0,
    };
    let id = DroneCanId::message(16, NODE_STATUS_DTID, node);
    frames.extend(encode_transfer(
        &id,
        3,
        NODE_STATUS_SIGNATURE,
        &status.encode(),
    )?);
    Ok(frames)
}

fn main() -> Result<()> {
    let dir = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/corpus")));

    // NatNet: a 4.1 and a 3.1 frame of two tracked bodies; the first byte picks the version
    // (index 4 = 4.1, 2 = 3.1 in the target's table).
    let frame = FrameOfData {
        frame_number: 4242,
        rigid_bodies: (1..=2)
            .map(|id| RigidBody {
                id,
                position: [0.1 * id as f32, 1.2, -0.4],
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.0004,
                params: 1,
            })
            .collect(),
        timestamp_s: 12.5,
        camera_mid_exposure_ticks: 1_000_000,
        camera_data_received_ticks: 1_040_000,
        transmit_ticks: 1_050_000,
        ..FrameOfData::default()
    };
    for (name, index, version) in [
        ("frame-4.1", 4u8, Version::V4_1),
        ("frame-3.1", 2, Version::V3_1),
    ] {
        let mut out = vec![index];
        natnet::encode_frame(&frame, version, &mut out)?;
        write(&dir, "natnet", name, &out)?;
    }

    // RTCM3: a 1005, an MSM7 bigger than one GPS_RTCM_DATA fragment, a 1230, behind garbage.
    let mut stream = vec![0x40, 0xD3, 0x00, 0x13];
    for (number, len) in [(1005u16, 19usize), (1077, 430), (1230, 6)] {
        stream.extend(encode_frame(&rtcm_payload(number, len))?);
    }
    let mut seeded = vec![63u8];
    seeded.extend_from_slice(&stream);
    write(&dir, "rtcm_framer", "rtk-set", &seeded)?;

    // NTRIP: the replies of the golden tests (v1 ICY, v2 chunked, source table, 401).
    let replies: [(&str, &[u8]); 4] = [
        ("icy", b"ICY 200 OK\r\nServer: x\r\n\r\n\xD3\x00\x00\x47\xEA\x4B"),
        (
            "v2-chunked",
            b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n6\r\n\xD3\x00\x00\x47\xEA\x4B\r\n0\r\n\r\n",
        ),
        (
            "sourcetable",
            b"SOURCETABLE 200 OK\r\nContent-Type: text/plain\r\n\r\nSTR;MOUNT;x;RTCM 3.3;;2;GPS;SNIP;CHE;47.4;8.5;0;0;sNTRIP;none;B;N;0;\r\nENDSOURCETABLE\r\n",
        ),
        ("unauthorized", b"HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"x\"\r\n\r\n"),
    ];
    for (name, reply) in replies {
        let mut seeded = vec![15u8];
        seeded.extend_from_slice(reply);
        write(&dir, "ntrip_response", name, &seeded)?;
    }

    // DroneCAN: a multi-frame BatteryInfo and a NodeStatus from two modules, as the
    // reassembly target's records, as SLCAN lines and as a candump log.
    let mut records = Vec::new();
    let mut slcan_bytes = Vec::new();
    let mut log = String::new();
    for node in [10u8, 11] {
        for (i, f) in battery_frames(node)?.iter().enumerate() {
            records.extend_from_slice(&f.id().to_le_bytes());
            records.push(f.data().len() as u8);
            records.push(1);
            records.extend_from_slice(f.data());
            slcan::encode_frame(f, &mut slcan_bytes);
            log.push_str(&format!(
                "(1700000000.{:06}) can0 {}\n",
                i * 1000,
                candump::format_frame(f)
            ));
        }
    }
    write(&dir, "dronecan_reassembly", "two-modules", &records)?;
    let mut seeded = vec![7u8];
    seeded.extend_from_slice(&slcan_bytes);
    write(&dir, "slcan", "two-modules", &seeded)?;
    write(&dir, "candump", "two-modules.log", log.as_bytes())?;
    let low = BatteryInfo {
        temperature_k: 300.0,
        voltage_v: 14.8,
        current_a: 3.0,
        average_power_10sec_w: 44.0,
        remaining_capacity_wh: 20.0,
        full_charge_capacity_wh: 55.0,
        hours_to_full_charge_h: 0.0,
        status_flags: BatteryStatusFlags::IN_USE,
        state_of_health_pct: 90,
        state_of_charge_pct: 35,
        state_of_charge_pct_stdev: 1,
        battery_id: 3,
        model_instance_id: 1,
        model_name: b"m".to_vec(),
    };
    write(&dir, "dronecan_messages", "battery-info", &low.encode()?)?;

    // MAVLink: heartbeat, ODOMETRY, GPS_RTCM_DATA; unsigned (odd chunk byte) and signed.
    let mut unsigned = Encoder::new(1, 1, None);
    let mut stream = vec![31u8];
    for msg in [
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: 1_000_000,
            x: 1.0,
            q: [1.0, 0.0, 0.0, 0.0],
            ..ODOMETRY_DATA::default()
        }),
        MavMessage::GPS_RTCM_DATA(GPS_RTCM_DATA_DATA {
            flags: 0,
            len: 6,
            data: {
                let mut d = [0u8; 180];
                d[..6].copy_from_slice(&[0xD3, 0x00, 0x00, 0x47, 0xEA, 0x4B]);
                d
            },
        }),
    ] {
        stream.extend(unsigned.encode(&msg, 0));
    }
    write(&dir, "mav_stream", "telemetry", &stream)?;

    // GPS_RTCM_DATA: a 430-byte frame cut into PX4's fragments, as the target's records.
    let data = encode_frame(&rtcm_payload(1077, 424))?;
    let mut records = Vec::new();
    for m in Fragmenter::new().fragment(&data) {
        records.extend_from_slice(&[m.flags, m.len, 5]);
        records.extend_from_slice(&m.data[..usize::from(m.len)]);
    }
    write(&dir, "gps_rtcm_reassembly", "msm7-430", &records)?;

    // Config: the shipped examples.
    let examples = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/examples"));
    for entry in fs::read_dir(examples)? {
        let path = entry?.path();
        if let Some(name) = path.file_name().and_then(|n| n.to_str()) {
            write(&dir, "config_loader", name, &fs::read(&path)?)?;
        }
    }
    println!("seed corpora written to {}", dir.display());
    Ok(())
}
