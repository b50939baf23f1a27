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
    assert_eq!(h.message_id, 7, "bytes 0-1 are the message id, little-endian");
    assert_eq!(h.payload_len, 2, "bytes 2-3 are the payload size, little-endian");
    assert_eq!(payload, &[0xaa, 0xbb], "the payload is cut at its announced size");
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
    assert_eq!(natnet::decode(&keep_alive, Version::V4_1), Ok(Message::KeepAlive));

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
    assert_eq!(natnet::decode(&golden, Version::default()), Ok(Message::Connect(req)));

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
    assert_eq!(encode_with(|o| natnet::encode_server_info(&server_info(), o)), golden);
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
        Err(NatNetError::Truncated { what: "server natnet version", .. })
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
    let goldens: [(Vec<u8>, Version); 5] = [
        (one_body_frame_4_1_golden(), Version::V4_1),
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
                assert!(result.is_err(), "a cut at {cut} of {} decodes: {result:?}", golden.len());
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
        Err(NatNetError::Truncated { what: "rigid body count", .. })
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
