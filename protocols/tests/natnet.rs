//! NatNet: golden byte vectors for every packet kind, robustness against truncated and random
//! input, and interop with OptiTrack's Python client (`natnetsdk`) and the PyPI `natnet`
//! package, both fed our datagrams directly and, for `natnet`, over UDP on 127.0.0.1.

use parcelgcs_protocols::natnet::{
    self, AnalogData, Asset, AssetMarker, AssetRigidBody, ConnectOptions, ConnectRequest,
    ConnectionInfo, FrameOfData, FrameParams, Header, LabeledMarker, MarkerSet,
    MarkerSetDescription, Message, ModelDef, NatNetError, PrecisionTimestamp, Response, RigidBody,
    RigidBodyDescription, RigidBodyMarkerDescription, ServerInfo, Skeleton, SkeletonDescription,
    Version,
};
use std::net::Ipv4Addr;

// Little-endian encodings of the float values the golden vectors use, so each byte row reads.
const F_0: [u8; 4] = [0x00, 0x00, 0x00, 0x00]; // 0.0f32
const F_1: [u8; 4] = [0x00, 0x00, 0x80, 0x3f]; // 1.0f32
const F_2: [u8; 4] = [0x00, 0x00, 0x00, 0x40]; // 2.0f32
const F_M1: [u8; 4] = [0x00, 0x00, 0x80, 0xbf]; // -1.0f32
const F_HALF: [u8; 4] = [0x00, 0x00, 0x00, 0x3f]; // 0.5f32
const F_QUARTER: [u8; 4] = [0x00, 0x00, 0x80, 0x3e]; // 0.25f32
const D_1_5: [u8; 8] = [0, 0, 0, 0, 0, 0, 0xf8, 0x3f]; // 1.5f64

/// Concatenates byte rows, so a golden vector can be written one commented field per line.
fn cat(rows: &[&[u8]]) -> Vec<u8> {
    rows.concat()
}

fn encode_with(f: impl FnOnce(&mut Vec<u8>) -> Result<(), natnet::EncodeError>) -> Vec<u8> {
    let mut out = Vec::new();
    f(&mut out).expect("encodable");
    out
}

// ---------------------------------------------------------------------------------------------
// Header and command channel

#[test]
fn header_reads_id_and_size_and_rejects_a_payload_shorter_than_announced() {
    let (h, payload) = Header::parse(&[0x07, 0x00, 0x02, 0x00, 0xaa, 0xbb, 0xcc]).unwrap();
    assert_eq!(
        h.message_id, 7,
        "bytes 0-1 are the message id, little-endian"
    );
    assert_eq!(
        h.payload_len, 2,
        "bytes 2-3 are the payload size, little-endian"
    );
    assert_eq!(
        payload,
        &[0xaa, 0xbb],
        "the payload is cut at its announced size"
    );
    assert_eq!(
        Header::parse(&[0x07, 0x00, 0x03]),
        Err(NatNetError::ShortHeader { len: 3 })
    );
    assert_eq!(
        Header::parse(&[0x07, 0x00, 0x05, 0x00, 0xaa]),
        Err(NatNetError::PayloadTruncated {
            declared: 5,
            available: 1
        })
    );
    assert_eq!(
        natnet::decode(&[0x2a, 0x00, 0x00, 0x00], Version::V4_1),
        Err(NatNetError::UnknownMessage { id: 42 })
    );
}

#[test]
fn keep_alive_and_requests_are_what_natnetclient_py_sends() {
    let keep_alive = [
        0x0a, 0x00, // NAT_KEEPALIVE = 10
        0x00, 0x00, // size 0
        0x00, // the NUL NatNetClient.py appends to every request
    ];
    assert_eq!(encode_with(natnet::encode_keep_alive), keep_alive);
    assert_eq!(
        natnet::decode(&keep_alive, Version::V4_1),
        Ok(Message::KeepAlive)
    );

    let model_def = [0x04, 0x00, 0x00, 0x00, 0x00]; // NAT_REQUEST_MODELDEF = 4, size 0, NUL
    assert_eq!(encode_with(natnet::encode_request_model_def), model_def);
    assert_eq!(
        natnet::decode(&model_def, Version::V4_1),
        Ok(Message::RequestModelDef)
    );

    let frame = [0x06, 0x00, 0x00, 0x00, 0x00]; // NAT_REQUEST_FRAMEOFDATA = 6, size 0, NUL
    assert_eq!(encode_with(natnet::encode_request_frame), frame);

    let request = cat(&[
        &[0x02, 0x00],    // NAT_REQUEST = 2
        &[0x0e, 0x00],    // size 14: the text and its NUL
        b"Bitstream,4.1", // command
        &[0x00],          // NUL
    ]);
    assert_eq!(
        encode_with(|o| natnet::encode_request("Bitstream,4.1", o)),
        request
    );
    assert_eq!(
        natnet::decode(&request, Version::V4_1),
        Ok(Message::Request("Bitstream,4.1".into()))
    );
}

#[test]
fn unrecognized_request_disconnect_and_message_string_golden_bytes() {
    let unrecognized = [
        0x64, 0x00, // NAT_UNRECOGNIZED_REQUEST = 100
        0x00, 0x00, // size 0
    ];
    assert_eq!(
        encode_with(natnet::encode_unrecognized_request),
        unrecognized
    );
    assert_eq!(
        natnet::decode(&unrecognized, Version::V4_1),
        Ok(Message::UnrecognizedRequest)
    );
    let disconnect = [0x09, 0x00, 0x00, 0x00]; // NAT_DISCONNECT = 9, size 0
    assert_eq!(
        natnet::decode(&disconnect, Version::V4_1),
        Ok(Message::Disconnect)
    );
    let text = cat(&[
        &[0x08, 0x00], // NAT_MESSAGESTRING = 8
        &[0x06, 0x00], // size 6
        b"hello",      // text
        &[0x00],       // NUL
    ]);
    assert_eq!(
        encode_with(|o| natnet::encode_message_string("hello", o)),
        text
    );
    assert_eq!(
        natnet::decode(&text, Version::V4_1),
        Ok(Message::MessageString("hello".into()))
    );
}

#[test]
fn latencies_come_from_the_tick_stamps_and_the_server_clock() {
    let frame = FrameOfData {
        camera_mid_exposure_ticks: 10_000_000,
        camera_data_received_ticks: 10_050_000,
        transmit_ticks: 10_060_000,
        ..Default::default()
    };
    // At 10 MHz: 60 000 ticks from exposure to transmit are 6 ms, 10 000 from receipt 1 ms.
    assert_eq!(frame.exposure_to_transmit_s(10_000_000), Some(0.006));
    assert_eq!(frame.received_to_transmit_s(10_000_000), Some(0.001));
    assert_eq!(
        frame.exposure_to_transmit_s(0),
        None,
        "no clock, no latency"
    );
    let unstamped = FrameOfData {
        camera_mid_exposure_ticks: 0,
        ..frame.clone()
    };
    assert_eq!(
        unstamped.exposure_to_transmit_s(10_000_000),
        None,
        "playback has no stamp"
    );
    let backwards = FrameOfData {
        transmit_ticks: 1,
        ..frame
    };
    assert_eq!(backwards.exposure_to_transmit_s(10_000_000), None);
}

#[test]
fn responses_are_a_code_when_four_bytes_long_and_a_text_otherwise() {
    let code = [
        0x03, 0x00, // NAT_RESPONSE = 3
        0x04, 0x00, // size 4
        0x00, 0x00, 0x00, 0x00, // result code 0: success
    ];
    assert_eq!(
        encode_with(|o| natnet::encode_response(&Response::Code(0), o)),
        code
    );
    assert_eq!(
        natnet::decode(&code, Version::V4_1),
        Ok(Message::Response(Response::Code(0)))
    );
    let text = cat(&[&[0x03, 0x00, 0x0e, 0x00], b"Bitstream,4.1", &[0x00]]);
    let Ok(Message::Response(r)) = natnet::decode(&text, Version::V4_1) else {
        panic!("a text response decodes")
    };
    assert_eq!(r, Response::Text("Bitstream,4.1".into()));
    assert_eq!(r.bitstream_version(), Some(Version::new(4, 1, 0, 0)));
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
fn connect_golden() -> Vec<u8> {
    cat(&[
        &[0x00, 0x00],             // NAT_CONNECT = 0
        &[0x0f, 0x01],             // size 271
        b"Ping",                   // client name …
        &[0u8; 252],               // … NUL-padded to 256 bytes
        &[0, 0, 0, 0],             // client application version 0.0.0.0
        &[0, 0, 0, 0],             // client NatNet version 0.0.0.0
        &[0x00],                   // subscribed-data-only: false
        &[4, 1, 0, 0],             // requested bitstream version 4.1.0.0
        &[0x00],                   // pad to NatNetClient.py's 270-byte buffer
        &[0x00],                   // the NUL it appends
    ])
}

#[test]
fn connect_request_golden_bytes_round_trip() {
    let golden = connect_golden();
    assert_eq!(golden.len(), 4 + 271);
    let req = ConnectRequest::ping(Version::V4_1);
    assert_eq!(encode_with(|o| natnet::encode_connect(&req, o)), golden);
    assert_eq!(
        natnet::decode(&golden, Version::default()),
        Ok(Message::Connect(req))
    );

    // The short form the PyPI `natnet` package sends: "Ping\0".
    let short = [0x00, 0x00, 0x05, 0x00, b'P', b'i', b'n', b'g', 0x00];
    assert_eq!(
        natnet::decode(&short, Version::default()),
        Ok(Message::Connect(ConnectRequest {
            client_name: "Ping".into(),
            client_versions: None,
            options: None,
        }))
    );
}

fn server_info() -> ServerInfo {
    ServerInfo {
        app_name: "Motive".into(),
        app_version: Version::new(3, 1, 0, 0),
        natnet_version: Version::V4_1,
        connection: Some(ConnectionInfo {
            clock_frequency_hz: 10_000_000,
            data_port: 1511,
            multicast: true,
            multicast_group: Ipv4Addr::new(239, 255, 42, 99),
        }),
    }
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
fn server_info_golden() -> Vec<u8> {
    cat(&[
        &[0x01, 0x00],             // NAT_SERVERINFO = 1
        &[0x17, 0x01],             // size 279: packed sSender_Server
        b"Motive",                 // application name …
        &[0u8; 250],               // … NUL-padded to 256 bytes
        &[3, 1, 0, 0],             // application version 3.1.0.0
        &[4, 1, 0, 0],             // NatNet version 4.1.0.0
        &[0x80, 0x96, 0x98, 0, 0, 0, 0, 0], // clock frequency 10 000 000 Hz (uint64)
        &[0xe7, 0x05],             // data port 1511 (uint16)
        &[0x01],                   // multicast: true
        &[239, 255, 42, 99],       // multicast group 239.255.42.99
    ])
}

#[test]
fn server_info_golden_bytes_round_trip_with_the_connection_trailer() {
    let golden = server_info_golden();
    assert_eq!(
        encode_with(|o| natnet::encode_server_info(&server_info(), o)),
        golden
    );
    assert_eq!(
        natnet::decode(&golden, Version::default()),
        Ok(Message::ServerInfo(server_info()))
    );
}

#[test]
fn server_info_without_the_trailer_is_a_pre_3_0_server_and_shorter_is_an_error() {
    let mut legacy = server_info_golden();
    legacy.truncate(4 + 264);
    legacy[2..4].copy_from_slice(&264u16.to_le_bytes());
    let Ok(Message::ServerInfo(info)) = natnet::decode(&legacy, Version::default()) else {
        panic!("a 264-byte SERVERINFO decodes")
    };
    assert_eq!(info.app_name, "Motive");
    assert_eq!(info.connection, None, "no trailer, no connection info");

    let mut short = legacy.clone();
    short.truncate(4 + 263);
    short[2..4].copy_from_slice(&263u16.to_le_bytes());
    assert!(matches!(
        natnet::decode(&short, Version::default()),
        Err(NatNetError::Truncated {
            what: "server natnet version",
            ..
        })
    ));
}

#[test]
fn encoder_refuses_names_that_do_not_fit_and_leaves_the_buffer_untouched() {
    let mut info = server_info();
    info.app_name = "x".repeat(256);
    let mut out = vec![0xee];
    assert_eq!(
        natnet::encode_server_info(&info, &mut out),
        Err(natnet::EncodeError::NameTooLong {
            what: "server name",
            len: 256,
            max: 255
        })
    );
    assert_eq!(out, [0xee], "a failed encode leaves what was there");
    assert_eq!(
        natnet::encode_request("a\0b", &mut out),
        Err(natnet::EncodeError::InteriorNul { what: "command" })
    );
}

// ---------------------------------------------------------------------------------------------
// MODELDEF

fn model_def_4_1() -> ModelDef {
    ModelDef {
        marker_sets: vec![MarkerSetDescription {
            name: "ms".into(),
            marker_names: vec!["m1".into()],
        }],
        rigid_bodies: vec![RigidBodyDescription {
            name: "rb".into(),
            id: 1,
            parent_id: -1,
            offset: [0.0, 0.0, 0.0],
            orientation: None,
            markers: vec![RigidBodyMarkerDescription {
                position: [0.5, 0.0, 0.0],
                active_label: 0,
                name: Some("m1".into()),
            }],
        }],
        skeletons: vec![],
        skipped: vec![],
    }
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
fn model_def_4_1_golden() -> Vec<u8> {
    cat(&[
        &[0x05, 0x00],             // NAT_MODELDEF = 5
        &[0x4c, 0x00],             // size 76
        &[2, 0, 0, 0],             // 2 data descriptions
        &[0, 0, 0, 0],             // type 0: marker set
        &[10, 0, 0, 0],            // its size: 10 bytes (NatNet 4.1+)
        b"ms\0",                   // marker set name
        &[1, 0, 0, 0],             // 1 marker
        b"m1\0",                   // its name
        &[1, 0, 0, 0],             // type 1: rigid body
        &[46, 0, 0, 0],            // its size: 46 bytes
        b"rb\0",                   // rigid body name
        &[1, 0, 0, 0],             // streaming id 1
        &[0xff, 0xff, 0xff, 0xff], // parent id -1: none
        &F_0, &F_0, &F_0,          // offset (0, 0, 0)
        &[1, 0, 0, 0],             // 1 marker
        &F_HALF, &F_0, &F_0,       // marker position (0.5, 0, 0)
        &[0, 0, 0, 0],             // active label 0: passive marker
        b"m1\0",                   // marker name (NatNet 4.0+)
    ])
}

#[test]
fn model_def_4_1_golden_bytes_round_trip() {
    let golden = model_def_4_1_golden();
    assert_eq!(
        encode_with(|o| natnet::encode_model_def(&model_def_4_1(), Version::V4_1, o)),
        golden
    );
    assert_eq!(
        natnet::decode(&golden, Version::V4_1),
        Ok(Message::ModelDef(model_def_4_1()))
    );
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
#[test]
fn model_def_4_2_carries_a_rigid_body_orientation() {
    let mut model = model_def_4_1();
    model.marker_sets.clear();
    model.rigid_bodies[0].orientation = Some([0.0, 0.0, 0.0, 1.0]);
    let bytes = encode_with(|o| natnet::encode_model_def(&model, Version::new(4, 2, 0, 0), o));
    let golden = cat(&[
        &[0x05, 0x00, 0x4a, 0x00], // NAT_MODELDEF, size 74
        &[1, 0, 0, 0],             // 1 description
        &[1, 0, 0, 0],             // type 1: rigid body
        &[62, 0, 0, 0],            // its size: 62 bytes
        b"rb\0",                   // name
        &[1, 0, 0, 0],             // id 1
        &[0xff, 0xff, 0xff, 0xff], // parent -1
        &F_0, &F_0, &F_0,          // offset
        &F_0, &F_0, &F_0, &F_1,    // orientation (0, 0, 0, 1), NatNet 4.2+
        &[1, 0, 0, 0],             // 1 marker
        &F_HALF, &F_0, &F_0,       // its position
        &[0, 0, 0, 0],             // its active label
        b"m1\0",                   // its name
    ]);
    assert_eq!(bytes, golden);
    assert_eq!(
        natnet::decode(&golden, Version::new(4, 2, 0, 0)),
        Ok(Message::ModelDef(model.clone()))
    );
    assert_eq!(
        natnet::encode_model_def(&model, Version::V4_1, &mut Vec::new()),
        Err(natnet::EncodeError::NotRepresentable {
            what: "a rigid body description orientation",
            major: 4,
            minor: 1
        })
    );
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
#[test]
fn model_def_3_1_skips_force_plates_devices_and_cameras_to_reach_the_rigid_body() {
    let golden = cat(&[
        &[0x05, 0x00, 0x1a, 0x03], // NAT_MODELDEF, size 794
        &[4, 0, 0, 0],             // 4 descriptions, no sizes before 4.1
        &[3, 0, 0, 0],             // type 3: force plate
        &[1, 0, 0, 0],             // plate id 1
        b"FP-1\0",                 // serial number
        &[0u8; 4 * 161],           // width, length, origin, 12×12 calibration, 4×3 corners
        &[1, 0, 0, 0],             // plate type 1
        &[0, 0, 0, 0],             // channel data type 0: calibrated
        &[2, 0, 0, 0],             // 2 channels
        b"Fx\0Fy\0",               // channel names
        &[4, 0, 0, 0],             // type 4: device
        &[2, 0, 0, 0],             // device id 2
        b"daq\0",                  // name
        b"D-2\0",                  // serial number
        &[1, 0, 0, 0],             // device type
        &[0, 0, 0, 0],             // channel data type
        &[1, 0, 0, 0],             // 1 channel
        b"ai0\0",                  // channel name
        &[5, 0, 0, 0],             // type 5: camera
        b"cam\0",                  // name
        &F_0, &F_0, &F_0,          // position
        &F_0, &F_0, &F_0, &F_1,    // orientation
        &[1, 0, 0, 0],             // type 1: rigid body
        b"rb\0",                   // name
        &[7, 0, 0, 0],             // id 7
        &[0xff, 0xff, 0xff, 0xff], // parent -1
        &F_0, &F_0, &F_0,          // offset
        &[1, 0, 0, 0],             // 1 marker
        &F_HALF, &F_0, &F_0,       // its position
        &[0, 0, 0, 0],             // its active label; no marker names before 4.0
    ]);
    assert_eq!(golden.len(), 4 + 794);
    let Ok(Message::ModelDef(model)) = natnet::decode(&golden, Version::V3_1) else {
        panic!("a 3.1 MODELDEF decodes")
    };
    let kinds: Vec<i32> = model.skipped.iter().map(|s| s.kind).collect();
    assert_eq!(kinds, [3, 4, 5], "force plate, device and camera are skipped");
    assert_eq!(model.skipped[0].len, 4 + 5 + 644 + 12 + 6, "the force plate's extent");
    let rb = model.rigid_body_by_name("rb").expect("the rigid body after them is found");
    assert_eq!((rb.id, rb.parent_id), (7, -1));
    assert_eq!(rb.markers[0].name, None, "3.x has no marker names");
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
#[test]
fn model_def_4_1_skips_an_unknown_kind_by_its_size_and_3_x_cannot() {
    let unknown = cat(&[
        &[0x05, 0x00, 0x13, 0x00], // NAT_MODELDEF, size 19
        &[1, 0, 0, 0],             // 1 description
        &[42, 0, 0, 0],            // type 42: not known here
        &[7, 0, 0, 0],             // its size: 7 bytes
        b"future\0",               // its body
    ]);
    let Ok(Message::ModelDef(model)) = natnet::decode(&unknown, Version::V4_1) else {
        panic!("an unknown kind is skipped in 4.1")
    };
    assert_eq!(model.skipped.len(), 1);
    assert_eq!((model.skipped[0].kind, model.skipped[0].len), (42, 7));

    let mut old = unknown.clone();
    old.drain(12..16); // no size field before 4.1
    old[2] = 15;
    assert_eq!(
        natnet::decode(&old, Version::V3_1),
        Err(NatNetError::UnknownDescription { kind: 42, offset: 4 })
    );
}

// ---------------------------------------------------------------------------------------------
// FRAMEOFDATA

fn one_body_frame_4_1() -> FrameOfData {
    FrameOfData {
        frame_number: 42,
        rigid_bodies: vec![RigidBody {
            id: 1,
            position: [1.0, 2.0, -1.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            mean_error: 0.25,
            params: 0x0001,
        }],
        timestamp_s: 1.5,
        camera_mid_exposure_ticks: 1000,
        camera_data_received_ticks: 1100,
        transmit_ticks: 1200,
        precision_timestamp: Some(PrecisionTimestamp {
            seconds: 7,
            fraction: 8,
        }),
        ..Default::default()
    }
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
fn one_body_frame_4_1_golden() -> Vec<u8> {
    cat(&[
        &[0x07, 0x00],             // NAT_FRAMEOFDATA = 7
        &[0xa0, 0x00],             // size 160
        &[42, 0, 0, 0],            // frame number 42
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 marker sets, section size 0 (4.1+)
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 legacy markers, size 0
        &[1, 0, 0, 0],             // 1 rigid body
        &[38, 0, 0, 0],            // section size 38
        &[1, 0, 0, 0],             //   id 1
        &F_1, &F_2, &F_M1,         //   position (1, 2, -1)
        &F_0, &F_0, &F_0, &F_1,    //   orientation (qx, qy, qz, qw) = (0, 0, 0, 1)
        &F_QUARTER,                //   mean error 0.25
        &[0x01, 0x00],             //   params: tracking valid
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 skeletons, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 assets, size 0 (4.1+)
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 labeled markers, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 force plates, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 devices, size 0
        &[0, 0, 0, 0],             // timecode 0
        &[0, 0, 0, 0],             // timecode subframe 0
        &D_1_5,                    // timestamp 1.5 s (double)
        &[0xe8, 0x03, 0, 0, 0, 0, 0, 0], // camera mid-exposure 1000 ticks
        &[0x4c, 0x04, 0, 0, 0, 0, 0, 0], // camera data received 1100 ticks
        &[0xb0, 0x04, 0, 0, 0, 0, 0, 0], // transmit 1200 ticks
        &[7, 0, 0, 0],             // precision timestamp seconds 7 (4.1+)
        &[8, 0, 0, 0],             // precision timestamp fraction 8
        &[0x00, 0x00],             // frame params: not recording, models unchanged
        &[0, 0, 0, 0],             // end-of-data tag
    ])
}

#[test]
fn frame_4_1_golden_bytes_round_trip() {
    let golden = one_body_frame_4_1_golden();
    assert_eq!(golden.len(), 4 + 160);
    assert_eq!(
        encode_with(|o| natnet::encode_frame(&one_body_frame_4_1(), Version::V4_1, o)),
        golden
    );
    let Ok(Message::FrameOfData(frame)) = natnet::decode(&golden, Version::V4_1) else {
        panic!("the golden frame decodes")
    };
    assert_eq!(frame, one_body_frame_4_1());
    assert!(frame.rigid_bodies[0].tracking_valid());
}

fn asset_frame_4_1() -> FrameOfData {
    FrameOfData {
        frame_number: 43,
        assets: vec![Asset {
            id: 9,
            rigid_bodies: vec![AssetRigidBody {
                id: 11,
                position: [1.0, 2.0, -1.0],
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.25,
                params: 1,
            }],
            markers: vec![AssetMarker {
                id: 12,
                position: [0.5, 0.5, 0.5],
                size: 0.25,
                params: 2,
                residual: 0.5,
            }],
        }],
        labeled_markers: vec![LabeledMarker {
            id: 0x0001_0003,
            position: [1.0, 1.0, 1.0],
            size: 0.25,
            params: 0x0014,
            residual: 0.5,
        }],
        timestamp_s: 1.5,
        camera_mid_exposure_ticks: 1000,
        camera_data_received_ticks: 1100,
        transmit_ticks: 1200,
        precision_timestamp: Some(PrecisionTimestamp::default()),
        params: FrameParams(0x0002),
        ..Default::default()
    }
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
fn asset_frame_4_1_golden() -> Vec<u8> {
    cat(&[
        &[0x07, 0x00],             // NAT_FRAMEOFDATA
        &[0xe0, 0x00],             // size 224
        &[43, 0, 0, 0],            // frame number 43
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 marker sets, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 legacy markers, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 rigid bodies, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 skeletons, size 0
        &[1, 0, 0, 0],             // 1 asset: after skeletons, before labeled markers (4.1+)
        &[76, 0, 0, 0],            // section size 76
        &[9, 0, 0, 0],             //   asset id 9
        &[1, 0, 0, 0],             //   1 rigid body
        &[11, 0, 0, 0],            //     id 11
        &F_1, &F_2, &F_M1,         //     position
        &F_0, &F_0, &F_0, &F_1,    //     orientation
        &F_QUARTER,                //     mean error 0.25
        &[0x01, 0x00],             //     params
        &[1, 0, 0, 0],             //   1 marker
        &[12, 0, 0, 0],            //     id 12
        &F_HALF, &F_HALF, &F_HALF, //     position
        &F_QUARTER,                //     size 0.25
        &[0x02, 0x00],             //     params
        &F_HALF,                   //     residual 0.5
        &[1, 0, 0, 0],             // 1 labeled marker
        &[26, 0, 0, 0],            // section size 26
        &[0x03, 0x00, 0x01, 0x00], //   id: model 1, marker 3
        &F_1, &F_1, &F_1,          //   position
        &F_QUARTER,                //   size 0.25
        &[0x14, 0x00],             //   params: model solved, unlabeled
        &F_HALF,                   //   residual 0.5
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 force plates, size 0
        &[0, 0, 0, 0], &[0, 0, 0, 0], // 0 devices, size 0
        &[0, 0, 0, 0],             // timecode
        &[0, 0, 0, 0],             // timecode subframe
        &D_1_5,                    // timestamp 1.5 s
        &[0xe8, 0x03, 0, 0, 0, 0, 0, 0], // camera mid-exposure 1000
        &[0x4c, 0x04, 0, 0, 0, 0, 0, 0], // camera data received 1100
        &[0xb0, 0x04, 0, 0, 0, 0, 0, 0], // transmit 1200
        &[0, 0, 0, 0], &[0, 0, 0, 0], // precision timestamp 0 s, 0 fraction: no PTP source
        &[0x02, 0x00],             // frame params: tracked models changed
        &[0, 0, 0, 0],             // end-of-data tag
    ])
}

#[test]
fn frame_4_1_golden_bytes_put_assets_between_skeletons_and_labeled_markers() {
    let golden = asset_frame_4_1_golden();
    assert_eq!(golden.len(), 4 + 224);
    assert_eq!(
        encode_with(|o| natnet::encode_frame(&asset_frame_4_1(), Version::V4_1, o)),
        golden
    );
    assert_eq!(
        natnet::decode(&golden, Version::V4_1),
        Ok(Message::FrameOfData(asset_frame_4_1()))
    );
}

fn full_frame_3_1() -> FrameOfData {
    FrameOfData {
        frame_number: 7,
        marker_sets: vec![MarkerSet {
            name: "ms".into(),
            markers: vec![[1.0, 2.0, -1.0]],
        }],
        legacy_markers: vec![[0.5, 0.5, 0.5]],
        rigid_bodies: vec![RigidBody {
            id: 3,
            position: [1.0, 2.0, -1.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            mean_error: 0.25,
            params: 1,
        }],
        skeletons: vec![Skeleton {
            id: 5,
            rigid_bodies: vec![RigidBody {
                id: 0x0005_0001,
                position: [0.0, 0.0, 0.0],
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.0,
                params: 1,
            }],
        }],
        assets: vec![],
        labeled_markers: vec![LabeledMarker {
            id: 0x0003_0002,
            position: [1.0, 1.0, 1.0],
            size: 0.25,
            params: 0x0004,
            residual: 0.5,
        }],
        force_plates: vec![AnalogData {
            id: 1,
            channels: vec![vec![1.0, 2.0]],
        }],
        devices: vec![AnalogData {
            id: 2,
            channels: vec![vec![0.5]],
        }],
        timecode: 0x0102_0304,
        timecode_subframe: 0,
        timestamp_s: 1.5,
        camera_mid_exposure_ticks: 1000,
        camera_data_received_ticks: 1100,
        transmit_ticks: 1200,
        precision_timestamp: None,
        params: FrameParams(0x0003),
    }
}

// Golden bytes keep one commented field per row.
#[rustfmt::skip]
fn full_frame_3_1_golden() -> Vec<u8> {
    cat(&[
        &[0x07, 0x00],             // NAT_FRAMEOFDATA
        &[0xff, 0x00],             // size 255
        &[7, 0, 0, 0],             // frame number 7
        &[1, 0, 0, 0],             // 1 marker set (no section sizes before 4.1)
        b"ms\0",                   //   its model name
        &[1, 0, 0, 0],             //   1 marker
        &F_1, &F_2, &F_M1,         //   at (1, 2, -1)
        &[1, 0, 0, 0],             // 1 legacy marker
        &F_HALF, &F_HALF, &F_HALF, //   at (0.5, 0.5, 0.5)
        &[1, 0, 0, 0],             // 1 rigid body
        &[3, 0, 0, 0],             //   id 3
        &F_1, &F_2, &F_M1,         //   position
        &F_0, &F_0, &F_0, &F_1,    //   orientation
        &F_QUARTER,                //   mean error 0.25
        &[0x01, 0x00],             //   params: tracking valid
        &[1, 0, 0, 0],             // 1 skeleton
        &[5, 0, 0, 0],             //   skeleton id 5
        &[1, 0, 0, 0],             //   1 bone
        &[0x01, 0x00, 0x05, 0x00], //     id: skeleton 5 (high 16 bits), bone 1 (low)
        &F_0, &F_0, &F_0,          //     position
        &F_0, &F_0, &F_0, &F_1,    //     orientation
        &F_0,                      //     mean error
        &[0x01, 0x00],             //     params: tracking valid
        &[1, 0, 0, 0],             // 1 labeled marker (no assets before 4.1)
        &[0x02, 0x00, 0x03, 0x00], //   id: model 3, marker 2
        &F_1, &F_1, &F_1,          //   position
        &F_QUARTER,                //   size 0.25
        &[0x04, 0x00],             //   params: model solved
        &F_HALF,                   //   residual 0.5 (3.0+)
        &[1, 0, 0, 0],             // 1 force plate
        &[1, 0, 0, 0],             //   id 1
        &[1, 0, 0, 0],             //   1 channel
        &[2, 0, 0, 0],             //     2 sub-frames
        &F_1, &F_2,                //     samples 1.0, 2.0
        &[1, 0, 0, 0],             // 1 device
        &[2, 0, 0, 0],             //   id 2
        &[1, 0, 0, 0],             //   1 channel
        &[1, 0, 0, 0],             //     1 sub-frame
        &F_HALF,                   //     sample 0.5
        &[0x04, 0x03, 0x02, 0x01], // timecode 0x01020304
        &[0, 0, 0, 0],             // timecode subframe 0
        &D_1_5,                    // timestamp 1.5 s
        &[0xe8, 0x03, 0, 0, 0, 0, 0, 0], // camera mid-exposure 1000
        &[0x4c, 0x04, 0, 0, 0, 0, 0, 0], // camera data received 1100
        &[0xb0, 0x04, 0, 0, 0, 0, 0, 0], // transmit 1200; no precision timestamp before 4.1
        &[0x03, 0x00],             // frame params: recording, tracked models changed
        &[0, 0, 0, 0],             // end-of-data tag
    ])
}

#[test]
fn frame_3_1_golden_bytes_with_every_section_round_trip() {
    let golden = full_frame_3_1_golden();
    assert_eq!(golden.len(), 4 + 255);
    assert_eq!(
        encode_with(|o| natnet::encode_frame(&full_frame_3_1(), Version::V3_1, o)),
        golden
    );
    let Ok(Message::FrameOfData(frame)) = natnet::decode(&golden, Version::V3_1) else {
        panic!("the golden 3.1 frame decodes")
    };
    assert_eq!(frame, full_frame_3_1());
    let lm = frame.labeled_markers[0];
    assert_eq!((lm.model_id(), lm.marker_id()), (3, 2));
    assert!(frame.params.is_recording() && frame.params.tracked_models_changed());
}

#[test]
fn frame_sections_read_per_version_differ_where_optitrack_says_they_do() {
    // The same 3.1 bytes read as 4.1 must not silently parse: 4.1 expects a size after the
    // marker-set count, so everything after shifts and the walk fails or differs.
    let golden = full_frame_3_1_golden();
    let as_4_1 = natnet::decode(&golden, Version::V4_1);
    assert_ne!(as_4_1, Ok(Message::FrameOfData(full_frame_3_1())));
    // 4.0 has no section sizes, no assets and no precision timestamp: it reads as 3.x does.
    assert_eq!(
        natnet::decode(&golden, Version::new(4, 0, 0, 0)),
        Ok(Message::FrameOfData(full_frame_3_1()))
    );
    assert_eq!(
        natnet::decode(&golden, Version::new(2, 9, 0, 0)),
        Err(NatNetError::UnsupportedVersion { major: 2, minor: 9 })
    );
    let mut with_asset = full_frame_3_1();
    with_asset.assets.push(Asset::default());
    assert!(matches!(
        natnet::encode_frame(&with_asset, Version::V3_1, &mut Vec::new()),
        Err(natnet::EncodeError::NotRepresentable { what: "assets", .. })
    ));
}

#[test]
fn every_truncation_of_every_golden_packet_is_an_error_not_a_panic() {
    let goldens: [(Vec<u8>, Version); 6] = [
        (one_body_frame_4_1_golden(), Version::V4_1),
        (asset_frame_4_1_golden(), Version::V4_1),
        (full_frame_3_1_golden(), Version::V3_1),
        (model_def_4_1_golden(), Version::V4_1),
        (server_info_golden(), Version::V4_1),
        (connect_golden(), Version::V4_1),
    ];
    for (golden, version) in goldens {
        // Payload lengths short of the whole that are still legal: a frame does not need its
        // end-of-data tag, SERVERINFO may stop after sSender (pre-3.0 servers), NAT_CONNECT
        // may be any length (the short "Ping\0" form is legal).
        let legal = |payload_len: usize| match golden[0] {
            7 => payload_len >= golden.len() - 4 - 4,
            1 => payload_len == 264,
            0 => true,
            _ => false,
        };
        for cut in 0..golden.len() {
            let mut short = golden[..cut].to_vec();
            if short.len() >= 4 {
                let len = (cut - 4) as u16;
                short[2..4].copy_from_slice(&len.to_le_bytes());
            }
            let result = natnet::decode(&short, version);
            if cut >= 4 && legal(cut - 4) {
                assert!(result.is_ok(), "a legal cut at {cut} fails: {result:?}");
            } else {
                assert!(
                    result.is_err(),
                    "a cut at {cut} of {} decodes: {result:?}",
                    golden.len()
                );
            }
        }
    }
}

#[test]
fn hostile_counts_fail_fast_without_allocating_what_they_claim() {
    let mut frame = one_body_frame_4_1_golden();
    // Rigid body count at payload offset 20 (after frame number and two sized sections).
    frame[4 + 20..4 + 24].copy_from_slice(&i32::MAX.to_le_bytes());
    assert!(matches!(
        natnet::decode(&frame, Version::V4_1),
        Err(NatNetError::Truncated {
            what: "rigid body count",
            ..
        })
    ));
    frame[4 + 20..4 + 24].copy_from_slice(&(-1i32).to_le_bytes());
    assert_eq!(
        natnet::decode(&frame, Version::V4_1),
        Err(NatNetError::NegativeCount {
            what: "rigid body count",
            offset: 20,
            count: -1
        })
    );
}

#[test]
fn an_unterminated_marker_set_name_is_an_error() {
    let payload = cat(&[&[1, 0, 0, 0], &[1, 0, 0, 0], b"no-nul-here"]);
    let datagram = cat(&[&[7, 0], &(payload.len() as u16).to_le_bytes(), &payload]);
    assert_eq!(
        natnet::decode(&datagram, Version::V3_1),
        Err(NatNetError::UnterminatedString {
            what: "marker set name",
            offset: 8
        })
    );
}

// ---------------------------------------------------------------------------------------------
// Interop with OptiTrack's NatNetClient.py (`natnetsdk` 4.1.1) and the PyPI `natnet` 0.3.0

use crate::common::run_python;
use serde_json::Value;

/// Runs a Python peer on `stdin` and returns the JSON it printed on its `RESULT ` line (the
/// peers print chatter of their own to stdout).
fn python_json(script: &str, stdin: &[u8]) -> Value {
    let out = run_python(script, stdin);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("peer printed no RESULT line: {stdout}"));
    serde_json::from_str(line).expect("peer printed JSON")
}

fn f32_of(v: &Value) -> f32 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}")) as f32
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(f32_of).collect()
}

fn i64_of(v: &Value) -> i64 {
    v.as_i64().unwrap_or_else(|| panic!("not an integer: {v}"))
}

fn items(v: &Value) -> &Vec<Value> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}"))
}

/// A 4.1 frame with something in every section, including an asset, a force plate and a
/// device, so the peers must walk every section exactly as we wrote it.
fn rich_frame_4_1() -> FrameOfData {
    let rb = |id: i32, x: f32| RigidBody {
        id,
        position: [x, 1.25, -0.75],
        orientation: [0.1, -0.2, 0.3, 0.927_361_8],
        mean_error: 0.000_35,
        params: if id % 2 == 0 { 0 } else { 1 },
    };
    FrameOfData {
        frame_number: 123_456,
        marker_sets: vec![
            MarkerSet {
                name: "drone1".into(),
                markers: vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
            },
            MarkerSet {
                name: "all".into(),
                markers: vec![[1.5, -2.5, 3.5]],
            },
        ],
        legacy_markers: vec![[9.0, 8.0, 7.0]],
        rigid_bodies: vec![rb(1, 0.5), rb(2, -1.5), rb(7, 3.25)],
        skeletons: vec![Skeleton {
            id: 4,
            rigid_bodies: vec![rb(0x0004_0001, 0.0), rb(0x0004_0002, 0.1)],
        }],
        assets: vec![Asset {
            id: 9,
            rigid_bodies: vec![AssetRigidBody {
                id: 11,
                position: [1.0, 2.0, 3.0],
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.001,
                params: 1,
            }],
            markers: vec![AssetMarker {
                id: 12,
                position: [4.0, 5.0, 6.0],
                size: 0.014,
                params: 2,
                residual: 0.000_2,
            }],
        }],
        labeled_markers: vec![LabeledMarker {
            id: 0x0001_0003,
            position: [0.25, 0.5, 0.75],
            size: 0.0095,
            params: 0x0014,
            residual: 0.000_4,
        }],
        force_plates: vec![AnalogData {
            id: 1,
            channels: vec![vec![1.0, 2.0, 3.0], vec![-4.0]],
        }],
        devices: vec![AnalogData {
            id: 2,
            channels: vec![vec![0.125]],
        }],
        timecode: 0x1122_3344,
        timecode_subframe: 5,
        timestamp_s: 1_234.567_890_123,
        camera_mid_exposure_ticks: 98_765_432_100,
        camera_data_received_ticks: 98_765_500_000,
        transmit_ticks: 98_765_600_000,
        // 0x0002_0001: `natnet` 0.3.0 misreads the frame params from the first two bytes.
        precision_timestamp: Some(PrecisionTimestamp {
            seconds: 0x0002_0001,
            fraction: 0x8000_0000,
        }),
        params: FrameParams(0x0003),
    }
}

/// The 3.1 version of the rich frame: no assets and no precision timestamp in 3.x.
fn rich_frame_3_1() -> FrameOfData {
    FrameOfData {
        assets: vec![],
        precision_timestamp: None,
        ..rich_frame_4_1()
    }
}

const NATNETSDK_FRAME: &str = r#"
import sys, json, io, contextlib
from natnetsdk.NatNetClient import NatNetClient
major, minor = MAJOR, MINOR
data = sys.stdin.buffer.read()
client = NatNetClient()
size = int.from_bytes(data[2:4], 'little')
with contextlib.redirect_stdout(io.StringIO()):
    consumed, m = client._NatNetClient__unpack_mocap_data(data[4:], size, major, minor)
def rb(r):
    return {"id": r.id_num, "pos": list(r.pos), "rot": list(r.rot), "error": r.error,
            "valid": r.tracking_valid}
def analog(items):
    return [{"id": d.id_num, "channels": [[v[0] for v in ch.frame_list] for ch in d.channel_data_list]}
            for d in items]
s = m.suffix_data
out = {
    "message_id": int.from_bytes(data[0:2], 'little'), "consumed": consumed,
    "frame_number": m.prefix_data.frame_number,
    "marker_sets": [{"name": d.model_name.decode(), "markers": [list(p) for p in d.marker_pos_list]}
                    for d in m.marker_set_data.marker_data_list],
    "legacy": [list(p) for p in m.legacy_other_markers.marker_pos_list],
    "rigid_bodies": [rb(r) for r in m.rigid_body_data.rigid_body_list],
    "skeletons": [{"id": k.id_num, "bones": [rb(r) for r in k.rigid_body_list]}
                  for k in m.skeleton_data.skeleton_list],
    "assets": [{"id": a.asset_id,
                "rigid_bodies": [{"id": r.id_num, "pos": list(r.pos), "rot": list(r.rot),
                                  "error": r.mean_error, "param": r.param} for r in a.rigid_body_list],
                "markers": [{"id": k.marker_id, "pos": list(k.pos), "size": k.marker_size,
                             "param": k.marker_params, "residual": k.residual} for k in a.marker_list]}
               for a in (m.asset_data.asset_list if m.asset_data is not None else [])],
    "labeled": [{"id": l.id_num, "pos": list(l.pos), "size": l.size, "param": l.param,
                 "residual": l.residual} for l in m.labeled_marker_data.labeled_marker_list],
    "force_plates": analog(m.force_plate_data.force_plate_list),
    "devices": analog(m.device_data.device_list),
    "timecode": s.timecode, "timecode_sub": s.timecode_sub, "timestamp": s.timestamp,
    "mid_exposure": s.stamp_camera_mid_exposure, "data_received": s.stamp_data_received,
    "transmit": s.stamp_transmit, "prec_secs": s.prec_timestamp_secs,
    "prec_frac": s.prec_timestamp_frac_secs, "param": s.param,
    "is_recording": s.is_recording, "tracked_models_changed": s.tracked_models_changed,
}
print("RESULT " + json.dumps(out))
"#;

fn check_rigid_body(peer: &Value, ours: &RigidBody, error_key: &str, valid_key: &str) {
    assert_eq!(i64_of(&peer["id"]), i64::from(ours.id), "rigid body id");
    assert_eq!(
        f32s(&peer["pos"]),
        ours.position,
        "rigid body {} position",
        ours.id
    );
    assert_eq!(
        f32s(&peer["rot"]),
        ours.orientation,
        "rigid body {} orientation",
        ours.id
    );
    assert_eq!(
        f32_of(&peer[error_key]),
        ours.mean_error,
        "rigid body {} mean error",
        ours.id
    );
    assert_eq!(
        peer[valid_key].as_bool(),
        Some(ours.tracking_valid()),
        "rigid body {} tracking-valid flag",
        ours.id
    );
}

fn check_analog(peer: &Value, ours: &[AnalogData], channels_key: &str) {
    let peer = items(peer);
    assert_eq!(peer.len(), ours.len(), "analog device count");
    for (p, o) in peer.iter().zip(ours) {
        assert_eq!(i64_of(&p["id"]), i64::from(o.id));
        let channels: Vec<Vec<f32>> = items(&p[channels_key]).iter().map(f32s).collect();
        assert_eq!(channels, o.channels, "analog samples of device {}", o.id);
    }
}

fn check_frame_in_natnetsdk(frame: &FrameOfData, version: Version) {
    let datagram = encode_with(|o| natnet::encode_frame(frame, version, o));
    let script = NATNETSDK_FRAME
        .replace("MAJOR", &version.major.to_string())
        .replace("MINOR", &version.minor.to_string());
    let p = python_json(&script, &datagram);
    assert_eq!(i64_of(&p["message_id"]), 7);
    assert_eq!(
        i64_of(&p["consumed"]) as usize,
        datagram.len() - 4 - 4,
        "natnetsdk walks the whole payload up to the end-of-data tag"
    );
    assert_eq!(i64_of(&p["frame_number"]), i64::from(frame.frame_number));
    let sets = items(&p["marker_sets"]);
    assert_eq!(sets.len(), frame.marker_sets.len());
    for (ps, os) in sets.iter().zip(&frame.marker_sets) {
        assert_eq!(ps["name"].as_str(), Some(os.name.as_str()));
        let markers: Vec<Vec<f32>> = items(&ps["markers"]).iter().map(f32s).collect();
        let ours: Vec<Vec<f32>> = os.markers.iter().map(|m| m.to_vec()).collect();
        assert_eq!(markers, ours, "marker set {} positions", os.name);
    }
    let legacy: Vec<Vec<f32>> = items(&p["legacy"]).iter().map(f32s).collect();
    let ours: Vec<Vec<f32>> = frame.legacy_markers.iter().map(|m| m.to_vec()).collect();
    assert_eq!(legacy, ours, "legacy markers");
    let rbs = items(&p["rigid_bodies"]);
    assert_eq!(rbs.len(), frame.rigid_bodies.len());
    for (pr, or) in rbs.iter().zip(&frame.rigid_bodies) {
        check_rigid_body(pr, or, "error", "valid");
    }
    let sks = items(&p["skeletons"]);
    assert_eq!(sks.len(), frame.skeletons.len());
    for (ps, os) in sks.iter().zip(&frame.skeletons) {
        assert_eq!(i64_of(&ps["id"]), i64::from(os.id));
        let bones = items(&ps["bones"]);
        assert_eq!(bones.len(), os.rigid_bodies.len());
        for (pb, ob) in bones.iter().zip(&os.rigid_bodies) {
            check_rigid_body(pb, ob, "error", "valid");
        }
    }
    let assets = items(&p["assets"]);
    assert_eq!(assets.len(), frame.assets.len(), "asset count");
    for (pa, oa) in assets.iter().zip(&frame.assets) {
        assert_eq!(i64_of(&pa["id"]), i64::from(oa.id));
        for (pr, or) in items(&pa["rigid_bodies"]).iter().zip(&oa.rigid_bodies) {
            assert_eq!(i64_of(&pr["id"]), i64::from(or.id));
            assert_eq!(f32s(&pr["pos"]), or.position);
            assert_eq!(f32s(&pr["rot"]), or.orientation);
            assert_eq!(f32_of(&pr["error"]), or.mean_error);
            assert_eq!(i64_of(&pr["param"]), i64::from(or.params));
        }
        for (pm, om) in items(&pa["markers"]).iter().zip(&oa.markers) {
            assert_eq!(i64_of(&pm["id"]), i64::from(om.id));
            assert_eq!(f32s(&pm["pos"]), om.position);
            assert_eq!(f32_of(&pm["size"]), om.size);
            assert_eq!(i64_of(&pm["param"]), i64::from(om.params));
            assert_eq!(f32_of(&pm["residual"]), om.residual);
        }
    }
    let lms = items(&p["labeled"]);
    assert_eq!(lms.len(), frame.labeled_markers.len());
    for (pl, ol) in lms.iter().zip(&frame.labeled_markers) {
        assert_eq!(i64_of(&pl["id"]), i64::from(ol.id));
        assert_eq!(f32s(&pl["pos"]), ol.position);
        assert_eq!(f32_of(&pl["size"]), ol.size);
        assert_eq!(i64_of(&pl["param"]), i64::from(ol.params));
        // NatNetClient.py scales the residual by 1000 as it reads it.
        assert_eq!(
            pl["residual"].as_f64(),
            Some(f64::from(ol.residual) * 1000.0)
        );
    }
    check_analog(&p["force_plates"], &frame.force_plates, "channels");
    check_analog(&p["devices"], &frame.devices, "channels");
    assert_eq!(i64_of(&p["timecode"]), i64::from(frame.timecode));
    assert_eq!(
        i64_of(&p["timecode_sub"]),
        i64::from(frame.timecode_subframe)
    );
    assert_eq!(p["timestamp"].as_f64(), Some(frame.timestamp_s));
    assert_eq!(
        i64_of(&p["mid_exposure"]) as u64,
        frame.camera_mid_exposure_ticks
    );
    assert_eq!(
        i64_of(&p["data_received"]) as u64,
        frame.camera_data_received_ticks
    );
    assert_eq!(i64_of(&p["transmit"]) as u64, frame.transmit_ticks);
    match frame.precision_timestamp {
        Some(t) => {
            assert_eq!(i64_of(&p["prec_secs"]), i64::from(t.seconds as i32));
            assert_eq!(i64_of(&p["prec_frac"]), i64::from(t.fraction as i32));
        }
        None => assert_eq!(i64_of(&p["prec_secs"]), -1, "no precision timestamp read"),
    }
    assert_eq!(i64_of(&p["param"]), i64::from(frame.params.0));
    assert_eq!(
        p["is_recording"].as_bool(),
        Some(frame.params.is_recording())
    );
    assert_eq!(
        p["tracked_models_changed"].as_bool(),
        Some(frame.params.tracked_models_changed())
    );
}

#[test]
fn our_4_1_frames_parse_field_by_field_in_natnetsdk() {
    check_frame_in_natnetsdk(&rich_frame_4_1(), Version::V4_1);
}

#[test]
fn our_3_1_frames_parse_field_by_field_in_natnetsdk() {
    check_frame_in_natnetsdk(&rich_frame_3_1(), Version::V3_1);
}

const NATNET_FRAME: &str = r#"
import sys, json
from natnet.data_frame import DataFrame
from natnet.packet_buffer import PacketBuffer
from natnet.version import Version
data = sys.stdin.buffer.read()
buf = PacketBuffer(data)
buf.pointer = 4
f = DataFrame.read_from_buffer(buf, Version(MAJOR, MINOR))
def rb(r):
    return {"id": r.id_num, "pos": list(r.pos), "rot": list(r.rot), "error": r.marker_error,
            "valid": r.tracking_valid}
def analog(items):
    return [{"id": d.id_num, "channels": [list(c) for c in d.channel_arrays]} for d in items]
s = f.suffix
out = {
    "consumed": buf.pointer - 4,
    "frame_number": f.prefix.frame_number,
    "marker_sets": [{"name": k.model_name, "markers": [list(p) for p in k.marker_pos_list]}
                    for k in f.marker_sets],
    "legacy": [list(p) for p in f.unlabeled_marker_pos],
    "rigid_bodies": [rb(r) for r in f.rigid_bodies],
    "skeletons": [{"id": k.id_num, "bones": [rb(r) for r in k.rigid_bodies]} for k in f.skeletons],
    "assets": [{"id": a.asset_id, "rigid_bodies": len(a.rigid_bodies), "markers": len(a.markers)}
               for a in (f.assets or [])],
    "labeled": [{"id": l.id_num, "pos": list(l.pos), "size": l.size, "param": l.param,
                 "residual": l.residual} for l in f.labeled_markers],
    "force_plates": analog(f.force_plates), "devices": analog(f.devices),
    "timecode": s.timecode, "timecode_sub": s.timecode_sub, "timestamp": s.timestamp,
    "mid_exposure": s.stamp_camera_mid_exposure, "data_received": s.stamp_data_received,
    "transmit": s.stamp_transmit, "param": s.param,
}
print("RESULT " + json.dumps(out))
"#;

/// Compares what the PyPI `natnet` package read with `frame`; returns its JSON for the checks
/// that differ by version.
fn check_frame_in_natnet_package(frame: &FrameOfData, version: Version) -> Value {
    let datagram = encode_with(|o| natnet::encode_frame(frame, version, o));
    let script = NATNET_FRAME
        .replace("MAJOR", &version.major.to_string())
        .replace("MINOR", &version.minor.to_string());
    let p = python_json(&script, &datagram);
    assert_eq!(i64_of(&p["frame_number"]), i64::from(frame.frame_number));
    let sets = items(&p["marker_sets"]);
    assert_eq!(sets.len(), frame.marker_sets.len());
    for (ps, os) in sets.iter().zip(&frame.marker_sets) {
        assert_eq!(ps["name"].as_str(), Some(os.name.as_str()));
        let markers: Vec<Vec<f32>> = items(&ps["markers"]).iter().map(f32s).collect();
        let ours: Vec<Vec<f32>> = os.markers.iter().map(|m| m.to_vec()).collect();
        assert_eq!(markers, ours);
    }
    let legacy: Vec<Vec<f32>> = items(&p["legacy"]).iter().map(f32s).collect();
    let ours: Vec<Vec<f32>> = frame.legacy_markers.iter().map(|m| m.to_vec()).collect();
    assert_eq!(legacy, ours);
    let rbs = items(&p["rigid_bodies"]);
    assert_eq!(rbs.len(), frame.rigid_bodies.len());
    for (pr, or) in rbs.iter().zip(&frame.rigid_bodies) {
        check_rigid_body(pr, or, "error", "valid");
    }
    for (ps, os) in items(&p["skeletons"]).iter().zip(&frame.skeletons) {
        assert_eq!(i64_of(&ps["id"]), i64::from(os.id));
        for (pb, ob) in items(&ps["bones"]).iter().zip(&os.rigid_bodies) {
            check_rigid_body(pb, ob, "error", "valid");
        }
    }
    let assets = items(&p["assets"]);
    assert_eq!(assets.len(), frame.assets.len());
    for (pa, oa) in assets.iter().zip(&frame.assets) {
        assert_eq!(i64_of(&pa["id"]), i64::from(oa.id));
        assert_eq!(i64_of(&pa["rigid_bodies"]) as usize, oa.rigid_bodies.len());
        assert_eq!(i64_of(&pa["markers"]) as usize, oa.markers.len());
    }
    for (pl, ol) in items(&p["labeled"]).iter().zip(&frame.labeled_markers) {
        assert_eq!(i64_of(&pl["id"]), i64::from(ol.id));
        assert_eq!(f32s(&pl["pos"]), ol.position);
        assert_eq!(f32_of(&pl["size"]), ol.size);
        assert_eq!(i64_of(&pl["param"]), i64::from(ol.params));
        assert_eq!(f32_of(&pl["residual"]), ol.residual);
    }
    check_analog(&p["force_plates"], &frame.force_plates, "channels");
    check_analog(&p["devices"], &frame.devices, "channels");
    assert_eq!(i64_of(&p["timecode"]), i64::from(frame.timecode));
    assert_eq!(
        i64_of(&p["timecode_sub"]),
        i64::from(frame.timecode_subframe)
    );
    assert_eq!(p["timestamp"].as_f64(), Some(frame.timestamp_s));
    assert_eq!(
        i64_of(&p["mid_exposure"]) as u64,
        frame.camera_mid_exposure_ticks
    );
    assert_eq!(
        i64_of(&p["data_received"]) as u64,
        frame.camera_data_received_ticks
    );
    assert_eq!(i64_of(&p["transmit"]) as u64, frame.transmit_ticks);
    p
}

#[test]
fn our_3_1_frames_parse_field_by_field_in_the_natnet_package() {
    let frame = rich_frame_3_1();
    let p = check_frame_in_natnet_package(&frame, Version::V3_1);
    assert_eq!(
        i64_of(&p["param"]),
        i64::from(frame.params.0),
        "frame params"
    );
    assert_eq!(
        i64_of(&p["consumed"]) as usize,
        encode_with(|o| natnet::encode_frame(&frame, Version::V3_1, o)).len() - 4 - 4,
        "natnet walks the whole payload up to the end-of-data tag"
    );
}

#[test]
fn our_4_1_frames_parse_in_the_natnet_package_which_does_not_know_the_precision_timestamp() {
    let frame = rich_frame_4_1();
    let p = check_frame_in_natnet_package(&frame, Version::V4_1);
    // natnet 0.3.0 reads no precision timestamp (NatNet 4.1, which NatNetClient.py and the C++
    // SDK read), so it takes the frame params from the precision seconds' low bytes and stops
    // eight bytes early. Every field before the suffix's end agrees, as checked above.
    let seconds = frame
        .precision_timestamp
        .map(|t| t.seconds)
        .unwrap_or_default();
    assert_eq!(i64_of(&p["param"]), i64::from(seconds & 0xffff));
    let len = encode_with(|o| natnet::encode_frame(&frame, Version::V4_1, o)).len();
    assert_eq!(i64_of(&p["consumed"]) as usize, len - 4 - 4 - 8);
}

fn rich_model_def(version: Version) -> ModelDef {
    let named = version.at_least(4, 0);
    let rb = |name: &str, id: i32, parent_id: i32| RigidBodyDescription {
        name: name.into(),
        id,
        parent_id,
        offset: [0.5, -0.25, 0.125],
        orientation: version.at_least(4, 2).then_some([0.0, 0.6, 0.0, 0.8]),
        markers: vec![
            RigidBodyMarkerDescription {
                position: [0.1, 0.0, 0.0],
                active_label: 0,
                name: named.then(|| format!("{name}_1")),
            },
            RigidBodyMarkerDescription {
                position: [0.0, 0.1, 0.02],
                active_label: 17,
                name: named.then(|| format!("{name}_2")),
            },
        ],
    };
    ModelDef {
        marker_sets: vec![MarkerSetDescription {
            name: "drone1".into(),
            marker_names: vec!["a".into(), "b".into()],
        }],
        rigid_bodies: vec![rb("drone1", 1, -1), rb("drone2", 2, -1)],
        skeletons: vec![SkeletonDescription {
            name: "pilot".into(),
            id: 3,
            rigid_bodies: vec![rb("hip", 1, -1), rb("spine", 2, 1)],
        }],
        skipped: vec![],
    }
}

const NATNETSDK_MODELDEF: &str = r#"
import sys, json, io, contextlib
from natnetsdk.NatNetClient import NatNetClient
data = sys.stdin.buffer.read()
client = NatNetClient()
size = int.from_bytes(data[2:4], 'little')
with contextlib.redirect_stdout(io.StringIO()):
    consumed, d = client._NatNetClient__unpack_data_descriptions(data[4:], size, MAJOR, MINOR)
def rb(r):
    return {"name": r.sz_name.decode(), "id": r.id_num, "parent": r.parent_id, "offset": list(r.pos),
            "markers": [{"name": m.marker_name, "label": m.active_label, "pos": list(m.pos)}
                        for m in r.rb_marker_list]}
out = {
    "consumed": consumed,
    "marker_sets": [{"name": m.marker_set_name.decode(),
                     "markers": [n.decode() for n in m.marker_names_list]} for m in d.marker_set_list],
    "rigid_bodies": [rb(r) for r in d.rigid_body_list],
    "skeletons": [{"name": k.name.decode(), "id": k.id_num,
                   "bones": [rb(r) for r in k.rigid_body_description_list]} for k in d.skeleton_list],
}
print("RESULT " + json.dumps(out))
"#;

const NATNET_MODELDEF: &str = r#"
import sys, json
from natnet.data_descriptions import DataDescriptions
from natnet.packet_buffer import PacketBuffer
from natnet.version import Version
data = sys.stdin.buffer.read()
buf = PacketBuffer(data)
buf.pointer = 4
d = DataDescriptions.read_from_buffer(buf, Version(MAJOR, MINOR))
def rb(r):
    return {"name": r.name, "id": r.id_num, "parent": r.parent_id, "offset": list(r.pos),
            "quat": list(r.quat) if r.quat is not None else None,
            "markers": [{"name": m.name if m.name is not None else "", "label": m.active_label,
                         "pos": list(m.pos)} for m in r.markers]}
out = {
    "consumed": buf.pointer - 4,
    "marker_sets": [{"name": m.name, "markers": list(m.marker_names)} for m in d.marker_sets],
    "rigid_bodies": [rb(r) for r in d.rigid_bodies],
    "skeletons": [{"name": k.name, "id": k.id_num, "bones": [rb(r) for r in k.rigid_body_descriptions]}
                  for k in d.skeletons],
}
print("RESULT " + json.dumps(out))
"#;

/// `ids_unsigned`: the `natnet` package reads the `int32` ids as `uint32` (-1 becomes 2³²−1).
fn check_rigid_body_description(p: &Value, o: &RigidBodyDescription, ids_unsigned: bool) {
    let id = |v: i32| {
        if ids_unsigned {
            i64::from(v as u32)
        } else {
            i64::from(v)
        }
    };
    assert_eq!(p["name"].as_str(), Some(o.name.as_str()), "rigid body name");
    assert_eq!(i64_of(&p["id"]), id(o.id), "rigid body {} id", o.name);
    assert_eq!(
        i64_of(&p["parent"]),
        id(o.parent_id),
        "rigid body {} parent",
        o.name
    );
    assert_eq!(f32s(&p["offset"]), o.offset, "rigid body {} offset", o.name);
    if let Some(q) = p.get("quat").filter(|q| !q.is_null()) {
        assert_eq!(
            Some(f32s(q)),
            o.orientation.map(|q| q.to_vec()),
            "orientation"
        );
    }
    let markers = items(&p["markers"]);
    assert_eq!(markers.len(), o.markers.len());
    for (pm, om) in markers.iter().zip(&o.markers) {
        assert_eq!(f32s(&pm["pos"]), om.position);
        assert_eq!(i64_of(&pm["label"]), i64::from(om.active_label));
        assert_eq!(pm["name"].as_str(), Some(om.name.as_deref().unwrap_or("")));
    }
}

fn check_model_def_in(script: &str, version: Version, ids_unsigned: bool) -> Value {
    let model = rich_model_def(version);
    let datagram = encode_with(|o| natnet::encode_model_def(&model, version, o));
    let script = script
        .replace("MAJOR", &version.major.to_string())
        .replace("MINOR", &version.minor.to_string());
    let p = python_json(&script, &datagram);
    assert_eq!(
        i64_of(&p["consumed"]) as usize,
        datagram.len() - 4,
        "whole payload walked"
    );
    let sets = items(&p["marker_sets"]);
    assert_eq!(sets.len(), 1);
    assert_eq!(sets[0]["name"].as_str(), Some("drone1"));
    assert_eq!(sets[0]["markers"], serde_json::json!(["a", "b"]));
    let rbs = items(&p["rigid_bodies"]);
    assert_eq!(rbs.len(), model.rigid_bodies.len());
    for (pr, or) in rbs.iter().zip(&model.rigid_bodies) {
        check_rigid_body_description(pr, or, ids_unsigned);
    }
    let sks = items(&p["skeletons"]);
    assert_eq!(sks.len(), 1);
    assert_eq!(sks[0]["name"].as_str(), Some("pilot"));
    assert_eq!(i64_of(&sks[0]["id"]), 3);
    for (pb, ob) in items(&sks[0]["bones"])
        .iter()
        .zip(&model.skeletons[0].rigid_bodies)
    {
        check_rigid_body_description(pb, ob, ids_unsigned);
    }
    p
}

#[test]
fn our_model_defs_parse_field_by_field_in_natnetsdk() {
    check_model_def_in(NATNETSDK_MODELDEF, Version::V4_1, false);
    check_model_def_in(NATNETSDK_MODELDEF, Version::V3_1, false);
}

#[test]
fn our_model_defs_parse_field_by_field_in_the_natnet_package_including_the_4_2_orientation() {
    check_model_def_in(NATNET_MODELDEF, Version::V4_1, true);
    check_model_def_in(NATNET_MODELDEF, Version::V3_1, true);
    let p = check_model_def_in(NATNET_MODELDEF, Version::new(4, 2, 0, 0), true);
    assert_eq!(
        p["rigid_bodies"][0]["quat"],
        serde_json::json!([0.0, 0.6000000238418579, 0.0, 0.800000011920929]),
        "the 4.2 orientation is where natnet looks for it"
    );
}

const SERVER_INFO_PEERS: &str = r#"
import sys, json, io, contextlib
from natnetsdk.NatNetClient import NatNetClient
from natnet.server_info import ServerInfo
from natnet.packet_buffer import PacketBuffer
data = sys.stdin.buffer.read()
size = int.from_bytes(data[2:4], 'little')
client = NatNetClient()
with contextlib.redirect_stdout(io.StringIO()):
    consumed = client._NatNetClient__unpack_server_info(data[4:], size, 0, 0)
buf = PacketBuffer(data)
buf.pointer = 4
info = ServerInfo.read_from_buffer(buf, None)
out = {
    "message_id": int.from_bytes(data[0:2], 'little'),
    "sdk": {"consumed": consumed, "name": client.get_application_name(),
            "version": list(client.get_server_version()),
            "natnet": list(client.get_nat_net_version_server())},
    "natnet": {"consumed": buf.pointer - 4, "name": info.application_name,
               "version": list(info.server_version.components),
               "natnet": list(info.nat_net_protocol_version.components)},
}
print("RESULT " + json.dumps(out))
"#;

#[test]
fn our_server_info_parses_in_both_python_clients() {
    let datagram = encode_with(|o| natnet::encode_server_info(&server_info(), o));
    let p = python_json(SERVER_INFO_PEERS, &datagram);
    assert_eq!(i64_of(&p["message_id"]), 1);
    for peer in ["sdk", "natnet"] {
        let q = &p[peer];
        // Neither Python client reads the connection-info trailer; both stop after sSender.
        assert_eq!(i64_of(&q["consumed"]), 264, "{peer} reads sSender");
        assert_eq!(
            q["name"].as_str(),
            Some("Motive"),
            "{peer} application name"
        );
        assert_eq!(
            q["version"],
            serde_json::json!([3, 1, 0, 0]),
            "{peer} app version"
        );
        assert_eq!(
            q["natnet"],
            serde_json::json!([4, 1, 0, 0]),
            "{peer} natnet version"
        );
    }
}

const CAPTURE_REQUESTS: &str = r#"
import json, io, contextlib
from natnetsdk.NatNetClient import NatNetClient as Sdk
from natnet import NatNetClient as Pkg
class Capture:
    def __init__(self):
        self.sent = []
    def sendto(self, data, addr):
        self.sent.append(bytes(data).hex())
        return len(data)
addr = ("127.0.0.1", 1510)
sdk_cap, pkg_cap = Capture(), Capture()
sdk = Sdk()
with contextlib.redirect_stdout(io.StringIO()):
    sdk.send_request(sdk_cap, Sdk.NAT_CONNECT, "", addr)
    sdk.send_request(sdk_cap, Sdk.NAT_KEEPALIVE, "", addr)
    sdk.send_request(sdk_cap, Sdk.NAT_REQUEST_MODELDEF, "", addr)
    sdk.send_request(sdk_cap, Sdk.NAT_REQUEST_FRAMEOFDATA, "", addr)
    sdk.send_request(sdk_cap, Sdk.NAT_REQUEST, "Bitstream,4.1", addr)
pkg = Pkg()
pkg._NatNetClient__command_socket = pkg_cap
pkg.send_request(Pkg.NAT_CONNECT)
pkg.send_request(Pkg.NAT_KEEPALIVE)
pkg.send_request(Pkg.NAT_REQUEST_MODELDEF)
pkg.send_request(Pkg.NAT_REQUEST, "Bitstream,4.1")
print("RESULT " + json.dumps({"sdk": sdk_cap.sent, "natnet": pkg_cap.sent}))
"#;

fn unhex(s: &Value) -> Vec<u8> {
    let s = s.as_str().expect("hex string");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

#[test]
fn requests_the_python_clients_send_decode_in_ours_and_ours_match_natnetsdk_byte_for_byte() {
    let p = python_json(CAPTURE_REQUESTS, &[]);
    let sdk: Vec<Vec<u8>> = items(&p["sdk"]).iter().map(unhex).collect();
    let pkg: Vec<Vec<u8>> = items(&p["natnet"]).iter().map(unhex).collect();
    let v = Version::V4_1;

    // natnetsdk's NAT_CONNECT asks for bitstream 4.1 and is what our encoder writes.
    assert_eq!(
        natnet::decode(&sdk[0], v),
        Ok(Message::Connect(ConnectRequest {
            client_name: "Ping".into(),
            client_versions: Some((Version::default(), Version::default())),
            options: Some(ConnectOptions {
                subscribed_data_only: false,
                bitstream_version: Version::V4_1,
            }),
        }))
    );
    assert_eq!(
        sdk[0],
        connect_golden(),
        "our NAT_CONNECT is natnetsdk's, byte for byte"
    );
    assert_eq!(natnet::decode(&sdk[1], v), Ok(Message::KeepAlive));
    assert_eq!(sdk[1], encode_with(natnet::encode_keep_alive));
    assert_eq!(natnet::decode(&sdk[2], v), Ok(Message::RequestModelDef));
    assert_eq!(sdk[2], encode_with(natnet::encode_request_model_def));
    assert_eq!(natnet::decode(&sdk[3], v), Ok(Message::RequestFrameOfData));
    assert_eq!(sdk[3], encode_with(natnet::encode_request_frame));
    assert_eq!(
        natnet::decode(&sdk[4], v),
        Ok(Message::Request("Bitstream,4.1".into()))
    );
    assert_eq!(
        sdk[4],
        encode_with(|o| natnet::encode_request("Bitstream,4.1", o))
    );

    // The `natnet` package's short forms.
    let Ok(Message::Connect(c)) = natnet::decode(&pkg[0], v) else {
        panic!("natnet's connect decodes")
    };
    assert_eq!((c.client_name.as_str(), c.options), ("Ping", None));
    assert_eq!(natnet::decode(&pkg[1], v), Ok(Message::KeepAlive));
    assert_eq!(natnet::decode(&pkg[2], v), Ok(Message::RequestModelDef));
    assert_eq!(
        natnet::decode(&pkg[3], v),
        Ok(Message::Request("Bitstream,4.1".into()))
    );
}

const NATNET_CLIENT_OVER_UDP: &str = r#"
import json, time
from natnet import NatNetClient
frames, descs = [], []
client = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                      command_port=PORT, use_multicast=False)
client.on_data_frame_received_event.handlers.append(frames.append)
client.on_data_description_received_event.handlers.append(descs.append)
client.connect(timeout=10.0)
info = client.server_info
client.request_modeldef()
deadline = time.time() + 10.0
while (not frames or not descs) and time.time() < deadline:
    client.update_sync()
    time.sleep(0.002)
client.shutdown()
f = frames[0] if frames else None
out = {
    "server": {"name": info.application_name, "natnet": list(info.nat_net_protocol_version.components)},
    "rigid_bodies": [{"name": r.name, "id": r.id_num} for r in descs[0].rigid_bodies] if descs else [],
    "frame_number": f.prefix.frame_number if f else None,
    "poses": [{"id": r.id_num, "pos": list(r.pos), "rot": list(r.rot), "valid": r.tracking_valid}
              for r in f.rigid_bodies] if f else [],
    "mid_exposure": f.suffix.stamp_camera_mid_exposure if f else None,
    "transmit": f.suffix.stamp_transmit if f else None,
}
print("RESULT " + json.dumps(out))
"#;

/// Plays Motive on a UDP port the test chose on 127.0.0.1 until the peer has what it asked
/// for; returns every message it received, decoded.
fn serve_like_motive(socket: std::net::UdpSocket) -> Vec<Message> {
    let mut seen = Vec::new();
    let mut buf = [0u8; 2048];
    let version = Version::V4_1;
    loop {
        let (n, from) = socket
            .recv_from(&mut buf)
            .expect("the peer talks within the timeout");
        let msg = natnet::decode(&buf[..n], version).expect("the peer's datagrams decode");
        let mut reply = Vec::new();
        match &msg {
            Message::Connect(_) => {
                let mut info = server_info();
                info.connection = Some(ConnectionInfo {
                    multicast: false,
                    ..info.connection.expect("golden info has connection info")
                });
                natnet::encode_server_info(&info, &mut reply).unwrap();
                socket.send_to(&reply, from).unwrap();
            }
            Message::RequestModelDef => {
                natnet::encode_model_def(&rich_model_def(version), version, &mut reply).unwrap();
                socket.send_to(&reply, from).unwrap();
                reply.clear();
                natnet::encode_frame(&rich_frame_4_1(), version, &mut reply).unwrap();
                socket.send_to(&reply, from).unwrap();
            }
            // The test's own datagram saying the peer has exited.
            Message::Disconnect => return seen,
            _ => {}
        }
        seen.push(msg);
    }
}

#[test]
fn the_natnet_package_client_connects_and_streams_from_our_encoder_over_udp_on_loopback() {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(std::time::Duration::from_secs(30)))
        .unwrap();
    let port = socket.local_addr().unwrap().port();
    let server = {
        let socket = socket.try_clone().unwrap();
        std::thread::spawn(move || serve_like_motive(socket))
    };
    let p = python_json(
        &NATNET_CLIENT_OVER_UDP.replace("PORT", &port.to_string()),
        &[],
    );
    let mut bye = Vec::new();
    // NAT_DISCONNECT tells the server thread that the peer is done.
    bye.extend_from_slice(&[0x09, 0x00, 0x00, 0x00]);
    socket.send_to(&bye, ("127.0.0.1", port)).unwrap();
    let seen = server.join().expect("server thread");

    assert!(
        matches!(seen.first(), Some(Message::Connect(c)) if c.client_name == "Ping"),
        "the peer opened with NAT_CONNECT: {seen:?}"
    );
    assert!(
        seen.contains(&Message::RequestModelDef),
        "the peer asked for MODELDEF"
    );
    assert!(
        seen.contains(&Message::KeepAlive),
        "a unicast peer sends keep-alives"
    );
    assert_eq!(p["server"]["name"].as_str(), Some("Motive"));
    assert_eq!(p["server"]["natnet"], serde_json::json!([4, 1, 0, 0]));
    assert_eq!(
        p["rigid_bodies"],
        serde_json::json!([{"name": "drone1", "id": 1}, {"name": "drone2", "id": 2}])
    );
    let frame = rich_frame_4_1();
    assert_eq!(i64_of(&p["frame_number"]), i64::from(frame.frame_number));
    let poses = items(&p["poses"]);
    assert_eq!(poses.len(), frame.rigid_bodies.len());
    for (pp, or) in poses.iter().zip(&frame.rigid_bodies) {
        assert_eq!(i64_of(&pp["id"]), i64::from(or.id));
        assert_eq!(f32s(&pp["pos"]), or.position);
        assert_eq!(f32s(&pp["rot"]), or.orientation);
        assert_eq!(pp["valid"].as_bool(), Some(or.tracking_valid()));
    }
    assert_eq!(
        i64_of(&p["mid_exposure"]) as u64,
        frame.camera_mid_exposure_ticks
    );
    assert_eq!(i64_of(&p["transmit"]) as u64, frame.transmit_ticks);
}

// ---------------------------------------------------------------------------------------------
// Properties: nothing from outside panics; what we encode we decode

mod properties {
    use super::*;
    use proptest::collection::vec;
    use proptest::prelude::*;

    const VERSIONS: [Version; 6] = [
        Version::new(2, 9, 0, 0),
        Version::new(3, 0, 0, 0),
        Version::V3_1,
        Version::new(4, 0, 0, 0),
        Version::V4_1,
        Version::new(4, 2, 0, 0),
    ];

    fn finite() -> impl Strategy<Value = f32> {
        -1.0e6f32..1.0e6f32
    }

    fn v3() -> impl Strategy<Value = [f32; 3]> {
        [finite(), finite(), finite()]
    }

    fn v4() -> impl Strategy<Value = [f32; 4]> {
        [finite(), finite(), finite(), finite()]
    }

    fn rigid_body() -> impl Strategy<Value = RigidBody> {
        (any::<i32>(), v3(), v4(), finite(), any::<u16>()).prop_map(
            |(id, position, orientation, mean_error, params)| RigidBody {
                id,
                position,
                orientation,
                mean_error,
                params,
            },
        )
    }

    fn analog() -> impl Strategy<Value = AnalogData> {
        (any::<i32>(), vec(vec(finite(), 0..4), 0..3))
            .prop_map(|(id, channels)| AnalogData { id, channels })
    }

    fn asset() -> impl Strategy<Value = Asset> {
        let rb = (any::<i32>(), v3(), v4(), finite(), any::<u16>()).prop_map(
            |(id, position, orientation, mean_error, params)| AssetRigidBody {
                id,
                position,
                orientation,
                mean_error,
                params,
            },
        );
        let marker = (any::<i32>(), v3(), finite(), any::<u16>(), finite()).prop_map(
            |(id, position, size, params, residual)| AssetMarker {
                id,
                position,
                size,
                params,
                residual,
            },
        );
        (any::<i32>(), vec(rb, 0..3), vec(marker, 0..3)).prop_map(|(id, rigid_bodies, markers)| {
            Asset {
                id,
                rigid_bodies,
                markers,
            }
        })
    }

    prop_compose! {
        fn frame(sized: bool)(
            frame_number in any::<i32>(),
            marker_sets in vec(("[a-zA-Z0-9_ ]{0,12}", vec(v3(), 0..4))
                .prop_map(|(name, markers)| MarkerSet { name, markers }), 0..3),
            legacy_markers in vec(v3(), 0..4),
            rigid_bodies in vec(rigid_body(), 0..8),
            skeletons in vec((any::<i32>(), vec(rigid_body(), 0..3))
                .prop_map(|(id, rigid_bodies)| Skeleton { id, rigid_bodies }), 0..2),
            assets in vec(asset(), 0..2),
            labeled_markers in vec((any::<i32>(), v3(), finite(), any::<u16>(), finite())
                .prop_map(|(id, position, size, params, residual)| LabeledMarker {
                    id, position, size, params, residual }), 0..4),
            force_plates in vec(analog(), 0..2),
            devices in vec(analog(), 0..2),
            stamps in (any::<u32>(), any::<u32>(), -1.0e9f64..1.0e9, any::<u64>(), any::<u64>(),
                       any::<u64>()),
            precision in (any::<u32>(), any::<u32>()),
            params in any::<u16>(),
        ) -> FrameOfData {
            FrameOfData {
                frame_number,
                marker_sets,
                legacy_markers,
                rigid_bodies,
                skeletons,
                assets: if sized { assets } else { vec![] },
                labeled_markers,
                force_plates,
                devices,
                timecode: stamps.0,
                timecode_subframe: stamps.1,
                timestamp_s: stamps.2,
                camera_mid_exposure_ticks: stamps.3,
                camera_data_received_ticks: stamps.4,
                transmit_ticks: stamps.5,
                precision_timestamp: sized.then_some(PrecisionTimestamp {
                    seconds: precision.0,
                    fraction: precision.1,
                }),
                params: FrameParams(params),
            }
        }
    }

    fn rb_description(version: Version) -> impl Strategy<Value = RigidBodyDescription> {
        let named = version.at_least(4, 0);
        let marker = (v3(), any::<i32>(), "[a-z0-9]{0,6}").prop_map(
            move |(position, active_label, name)| RigidBodyMarkerDescription {
                position,
                active_label,
                name: named.then_some(name),
            },
        );
        (
            "[a-zA-Z0-9_]{0,16}",
            any::<i32>(),
            any::<i32>(),
            v3(),
            v4(),
            vec(marker, 0..4),
        )
            .prop_map(move |(name, id, parent_id, offset, q, markers)| {
                RigidBodyDescription {
                    name,
                    id,
                    parent_id,
                    offset,
                    orientation: version.at_least(4, 2).then_some(q),
                    markers,
                }
            })
    }

    fn model_def(version: Version) -> impl Strategy<Value = ModelDef> {
        (
            vec(
                ("[a-z]{0,8}", vec("[a-z0-9]{0,6}", 0..4))
                    .prop_map(|(name, marker_names)| MarkerSetDescription { name, marker_names }),
                0..3,
            ),
            vec(rb_description(version), 0..5),
            vec(
                (
                    "[a-z]{0,8}",
                    any::<i32>(),
                    vec(rb_description(version), 0..3),
                )
                    .prop_map(|(name, id, rigid_bodies)| SkeletonDescription {
                        name,
                        id,
                        rigid_bodies,
                    }),
                0..2,
            ),
        )
            .prop_map(|(marker_sets, rigid_bodies, skeletons)| ModelDef {
                marker_sets,
                rigid_bodies,
                skeletons,
                skipped: vec![],
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn random_bytes_never_panic_the_decoder(
            bytes in vec(any::<u8>(), 0..600),
            id in prop::sample::select(vec![0u16, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 100, 7777]),
            forge_header in any::<bool>(),
        ) {
            let mut datagram = bytes;
            if forge_header && datagram.len() >= 4 {
                // A well-formed header over random payload reaches the payload parsers.
                datagram[0..2].copy_from_slice(&id.to_le_bytes());
                let len = (datagram.len() - 4) as u16;
                datagram[2..4].copy_from_slice(&len.to_le_bytes());
            }
            for version in VERSIONS {
                let _ = natnet::decode(&datagram, version);
            }
        }

        #[test]
        fn frames_round_trip_and_every_truncation_fails_cleanly_in_4_1(f in frame(true)) {
            let bytes = encode_with(|o| natnet::encode_frame(&f, Version::V4_1, o));
            prop_assert_eq!(natnet::decode(&bytes, Version::V4_1), Ok(Message::FrameOfData(f)));
            // Cutting into the fields (not just the end-of-data tag) must be an error.
            for cut in (0..bytes.len() - 4).step_by(3) {
                let mut short = bytes[..cut].to_vec();
                if short.len() >= 4 {
                    let len = (cut - 4) as u16;
                    short[2..4].copy_from_slice(&len.to_le_bytes());
                }
                prop_assert!(natnet::decode(&short, Version::V4_1).is_err());
            }
        }

        #[test]
        fn frames_round_trip_in_3_x(f in frame(false)) {
            for version in [Version::new(3, 0, 0, 0), Version::V3_1, Version::new(4, 0, 0, 0)] {
                let bytes = encode_with(|o| natnet::encode_frame(&f, version, o));
                prop_assert_eq!(
                    natnet::decode(&bytes, version),
                    Ok(Message::FrameOfData(f.clone()))
                );
            }
        }

        #[test]
        fn model_defs_round_trip_in_every_supported_version(
            (version, m) in prop::sample::select(VERSIONS[1..].to_vec())
                .prop_flat_map(|v| (Just(v), model_def(v)))
        ) {
            let bytes = encode_with(|o| natnet::encode_model_def(&m, version, o));
            prop_assert_eq!(natnet::decode(&bytes, version), Ok(Message::ModelDef(m)));
            for cut in (0..bytes.len()).step_by(5) {
                let mut short = bytes[..cut].to_vec();
                if short.len() >= 4 {
                    let len = (cut - 4) as u16;
                    short[2..4].copy_from_slice(&len.to_le_bytes());
                }
                let r = natnet::decode(&short, version);
                // A cut exactly between descriptions still has the count ahead of it, so
                // every cut short of the whole is an error.
                prop_assert!(r.is_err(), "cut at {} of {} decoded", cut, bytes.len());
            }
        }

        #[test]
        fn flipped_bytes_in_a_valid_frame_never_panic(
            f in frame(true),
            flips in vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        ) {
            let mut bytes = encode_with(|o| natnet::encode_frame(&f, Version::V4_1, o));
            for (at, value) in flips {
                let i = at.index(bytes.len());
                bytes[i] = value;
            }
            let _ = natnet::decode(&bytes, Version::V4_1);
        }
    }
}
