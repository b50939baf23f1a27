//! The priority lane over real sockets on loopback: GPS_RTCM_DATA (handed over as the RTK relay
//! does, through its `RtcmSink`) and ODOMETRY overtake bulk traffic queued in the mailbox, on UDP
//! (written from the caller's task) and on TCP (served ahead of the mailbox), and the lane and the
//! loop share one encoder: sequence numbers run on without a gap and signed frames verify in
//! order.
//!
//! Each test runs on tokio's current-thread runtime, so nothing of the link runs between two
//! statements of the test that do not await: "queued" below means queued before the link's loop
//! had a chance to look at it.

use std::time::Duration;

use parcelgcs_config::{MavAddress, SigningConfig, VehicleConfig};
use parcelgcs_protocols::mav::common::{
    GPS_RTCM_DATA_DATA, MavMessage, ODOMETRY_DATA, PARAM_REQUEST_READ_DATA,
};
use parcelgcs_protocols::mav::{Frame, Framer, SigningKey};
use tokio::io::AsyncReadExt;
use tokio::net::{TcpListener, UdpSocket};
use tokio_util::sync::CancellationToken;

use super::*;
use crate::bus::BusCapacity;
use crate::clock::Clock;
use crate::rtk::RtcmSink;

const WAIT: Duration = Duration::from_secs(10);
/// Bulk messages queued in the mailbox ahead of the priority message (below its depth of 256).
const BULK: usize = 200;
const KEY_HEX: &str = "0102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f20";

const PARAM_REQUEST_READ_ID: u32 = 20;
const GPS_RTCM_DATA_ID: u32 = 233;
const ODOMETRY_ID: u32 = 331;

fn start(cfg: VehicleConfig) -> (VehicleHandle, CancellationToken) {
    let (link, handle) = VehicleLink::new(cfg, Vec::new());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "vehicle",
        bus: Bus::new(Clock::new(), BusCapacity::default()),
        cancel: cancel.clone(),
        restarts: 0,
    };
    tokio::spawn(async move { link.run(ctx).await.map_err(|e| e.to_string()) });
    (handle, cancel)
}

fn bulk(i: usize) -> MavMessage {
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: i as i16,
        ..PARAM_REQUEST_READ_DATA::default()
    })
}

fn rtcm() -> MavMessage {
    let mut data = [0u8; 180];
    data[..3].copy_from_slice(&[0xD3, 0x00, 0x13]);
    MavMessage::GPS_RTCM_DATA(GPS_RTCM_DATA_DATA {
        flags: 0,
        len: 3,
        data,
    })
}

/// Our frames in arrival order, the link's own (HEARTBEAT, TIMESYNC) left out, until `count`
/// bulk and priority frames have come.
async fn collect_udp(sock: &UdpSocket, framer: &mut Framer, count: usize) -> Vec<Frame> {
    let mut got = Vec::new();
    let mut buf = vec![0u8; 65_536];
    tokio::time::timeout(WAIT, async {
        while got
            .iter()
            .filter(|f: &&Frame| f.msg_id != 0 && f.msg_id != 111)
            .count()
            < count
        {
            let n = sock.recv(&mut buf).await.unwrap();
            for f in framer.decode_datagram(&buf[..n]) {
                got.push(f.expect("every frame decodes and its signature verifies in order"));
            }
        }
    })
    .await
    .expect("the frames came");
    got
}

fn ours(frames: &[Frame]) -> Vec<u32> {
    frames
        .iter()
        .map(|f| f.msg_id)
        .filter(|&id| id != 0 && id != 111)
        .collect()
}

/// The link has run at least once: its first HEARTBEAT is out, so the run has installed its
/// encoder and socket in the lane.
async fn first_udp_frame(sock: &UdpSocket, framer: &mut Framer) -> Vec<Frame> {
    let mut buf = vec![0u8; 65_536];
    let n = tokio::time::timeout(WAIT, sock.recv(&mut buf))
        .await
        .expect("the link sends its heartbeat")
        .unwrap();
    framer
        .decode_datagram(&buf[..n])
        .into_iter()
        .map(|f| f.unwrap())
        .collect()
}

#[tokio::test]
async fn on_udp_gps_rtcm_data_overtakes_bulk_queued_in_the_mailbox_and_sequence_numbers_run_on() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (handle, cancel) = start(VehicleConfig::new(MavAddress::UdpOut(
        vehicle.local_addr().unwrap(),
    )));
    let mut framer = Framer::new(None);
    let mut frames = first_udp_frame(&vehicle, &mut framer).await;
    for i in 0..BULK {
        handle.send(bulk(i)).unwrap();
    }
    // As the RTK relay hands a correction to the link.
    assert!(RtcmSink::send(&handle, rtcm()), "the lane takes it");
    frames.extend(collect_udp(&vehicle, &mut framer, BULK + 1).await);
    let ids = ours(&frames);
    assert_eq!(
        ids.first(),
        Some(&GPS_RTCM_DATA_ID),
        "GPS_RTCM_DATA is written before the link's loop sends any of the {BULK} queued"
    );
    assert_eq!(
        ids.iter().filter(|&&i| i == PARAM_REQUEST_READ_ID).count(),
        BULK,
        "and no bulk message is lost"
    );
    // One encoder for lane and loop: each frame's sequence is the previous one's plus one.
    for w in frames.windows(2) {
        assert_eq!(
            w[1].sequence,
            w[0].sequence.wrapping_add(1),
            "sequence numbers in wire order: {} then {}",
            w[0].sequence,
            w[1].sequence
        );
    }
    cancel.cancel();
}

#[tokio::test]
async fn signed_frames_of_the_lane_and_the_loop_verify_in_wire_order() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut cfg = VehicleConfig::new(MavAddress::UdpOut(vehicle.local_addr().unwrap()));
    cfg.signing = Some(SigningConfig {
        key_hex: KEY_HEX.into(),
        link_id: 7,
        accept_unsigned: false,
    });
    let key = cfg.signing.as_ref().unwrap().try_key().unwrap();
    let (handle, cancel) = start(cfg);
    // The receiver refuses unsigned frames and any timestamp not newer than the last one seen
    // (MAVLink signing's replay rule): one reordered pair would fail `collect_udp`.
    let mut framer = Framer::new(Some(SigningKey {
        key,
        link_id: 7,
        accept_unsigned: false,
    }));
    first_udp_frame(&vehicle, &mut framer).await;
    for round in 0..20 {
        for i in 0..5 {
            handle.send(bulk(round * 5 + i)).unwrap();
        }
        handle
            .send_priority(MavMessage::ODOMETRY(ODOMETRY_DATA {
                x: round as f32,
                ..ODOMETRY_DATA::default()
            }))
            .unwrap();
        // Let the loop send some of the bulk between priority messages.
        tokio::task::yield_now().await;
    }
    let frames = collect_udp(&vehicle, &mut framer, 20 * 6).await;
    assert!(frames.iter().all(|f| f.signed));
    let odometry = frames.iter().filter(|f| f.msg_id == ODOMETRY_ID).count();
    assert_eq!(odometry, 20);
    assert_eq!(framer.stats().bad_signature, 0);
    cancel.cancel();
}

#[tokio::test]
async fn on_tcp_gps_rtcm_data_is_served_ahead_of_the_bulk_queued_in_the_mailbox() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    let (handle, cancel) = start(VehicleConfig::new(MavAddress::TcpOut(
        "127.0.0.1".into(),
        port,
    )));
    let (mut stream, _) = tokio::time::timeout(WAIT, listener.accept())
        .await
        .unwrap()
        .unwrap();
    let mut framer = Framer::new(None);
    let mut buf = vec![0u8; 65_536];
    // The first heartbeat: the run is up and waiting in its select.
    let n = tokio::time::timeout(WAIT, stream.read(&mut buf))
        .await
        .unwrap()
        .unwrap();
    framer.push(&buf[..n]);
    let mut frames: Vec<Frame> = std::iter::from_fn(|| framer.next_frame())
        .map(|f| f.unwrap())
        .collect();
    for i in 0..BULK {
        handle.send(bulk(i)).unwrap();
    }
    assert!(RtcmSink::send(&handle, rtcm()));
    tokio::time::timeout(WAIT, async {
        while ours(&frames).len() < BULK + 1 {
            let n = stream.read(&mut buf).await.unwrap();
            assert!(n > 0, "the link closed the stream");
            framer.push(&buf[..n]);
            frames.extend(std::iter::from_fn(|| framer.next_frame()).map(|f| f.unwrap()));
        }
    })
    .await
    .expect("the frames came");
    let ids = ours(&frames);
    let at = ids.iter().position(|&i| i == GPS_RTCM_DATA_ID).unwrap();
    // The loop wakes with both queues ready and may take one mailbox message in that turn;
    // from the next turn on the priority queue is emptied first.
    assert!(
        at <= 1,
        "GPS_RTCM_DATA went out as frame {at} of {}, behind the queued bulk",
        ids.len()
    );
    cancel.cancel();
}

#[tokio::test]
async fn a_priority_message_sent_before_the_link_runs_goes_out_when_it_starts() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (link, handle) = VehicleLink::new(
        VehicleConfig::new(MavAddress::UdpOut(vehicle.local_addr().unwrap())),
        Vec::new(),
    );
    assert_eq!(handle.send_priority(rtcm()), Ok(()), "queued for the run");
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "vehicle",
        bus: Bus::new(Clock::new(), BusCapacity::default()),
        cancel: cancel.clone(),
        restarts: 0,
    };
    tokio::spawn(async move { link.run(ctx).await.map_err(|e| e.to_string()) });
    let mut framer = Framer::new(None);
    let frames = collect_udp(&vehicle, &mut framer, 1).await;
    assert_eq!(ours(&frames), vec![GPS_RTCM_DATA_ID]);
    cancel.cancel();
}
