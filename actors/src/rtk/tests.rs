use std::sync::Arc;
use std::time::Duration;

use parcelgcs_config::{RtkConfig, RtkSource};
use parcelgcs_protocols::mav::common::{GPS_RTCM_DATA_DATA, MavMessage};
use parcelgcs_protocols::rtcm::encode_frame;
use parcelgcs_protocols::rtcm::gps_rtcm::Reassembler;
use tokio::io::AsyncWriteExt;
use tokio::sync::mpsc;

use super::logic::{ReconnectBackoff, RelayLogic, RelayParams, fix_name};
use super::{RtcmSink, RtkRelay, gga_of};
use crate::bus::{GpsRaw, RtkEvent, RtkStatus};
use crate::supervisor::{Backoff, Restart, Stage, Supervisor};
use crate::{Bus, BusCapacity, Clock};

const MS: u64 = 1_000_000;

/// A frame of message `number` whose payload is `len` bytes (the number in the first 12 bits,
/// then a counting pattern).
fn frame(number: u16, len: usize) -> Vec<u8> {
    let mut payload: Vec<u8> = (0..len).map(|i| (i * 7 + 3) as u8).collect();
    if len >= 2 {
        payload[0] = (number >> 4) as u8;
        payload[1] = ((number & 0x0F) << 4) as u8 | (payload[1] & 0x0F);
    }
    encode_frame(&payload).unwrap()
}

fn logic(allow: Vec<u16>) -> RelayLogic {
    RelayLogic::new(RelayParams {
        allow,
        stale_after_ns: 5000 * MS,
    })
}

fn reassemble(msgs: &[GPS_RTCM_DATA_DATA]) -> Vec<u8> {
    let mut r = Reassembler::new();
    let mut out = Vec::new();
    for m in msgs {
        if let Some(data) = r.push(m, Duration::ZERO).unwrap() {
            out.extend_from_slice(data);
        }
    }
    out
}

#[test]
fn frames_of_every_size_class_go_out_as_px4_reassembles_them() {
    let mut l = logic(Vec::new());
    // 19 bytes (a 1005), 174 + 6 = 180 (one message), 354 + 6 = 360 (two fragments and the
    // terminator), 714 + 6 = 720 (four fragments), 1023 + 6 (six unfragmented chunks).
    for (len, messages) in [(13, 1), (174, 1), (354, 3), (714, 4), (1023, 6)] {
        let f = frame(1077, len);
        let mut out = Vec::new();
        assert!(l.on_bytes(&f, 0, &mut out).is_none());
        assert_eq!(
            out.len(),
            messages,
            "{} bytes become {messages} messages",
            f.len()
        );
        assert_eq!(
            reassemble(&out),
            f,
            "PX4's rules give back the {}-byte frame",
            f.len()
        );
    }
    let s = l.status(0);
    assert_eq!(s.relayed_frames, 5);
    assert_eq!(s.mavlink_messages, 15);
    let gps = s.per_type.iter().find(|t| t.number == 1077).unwrap();
    assert_eq!(gps.name, "GPS MSM7");
    assert_eq!(gps.messages, 5);
}

#[test]
fn a_frame_split_across_reads_goes_out_once_complete() {
    let mut l = logic(Vec::new());
    let f = frame(1005, 13);
    let mut out = Vec::new();
    l.on_bytes(&f[..7], 0, &mut out);
    assert!(out.is_empty(), "half a frame sends nothing");
    l.on_bytes(&f[7..], 0, &mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(&out[0].data[..f.len()], &f[..]);
}

#[test]
fn the_allow_list_drops_other_numbers_and_counts_them() {
    let mut l = logic(vec![1005, 1077]);
    let mut stream = Vec::new();
    for n in [1005, 1077, 1087, 1230, 1077] {
        stream.extend(frame(n, 40));
    }
    let mut out = Vec::new();
    l.on_bytes(&stream, 0, &mut out);
    assert_eq!(out.len(), 3, "only 1005 and 1077 are relayed");
    let s = l.status(0);
    let of = |n: u16| s.per_type.iter().find(|t| t.number == n).unwrap().clone();
    assert_eq!((of(1077).messages, of(1077).filtered), (2, 0));
    assert_eq!((of(1087).messages, of(1087).filtered), (0, 1));
    assert_eq!(of(1230).filtered, 1);
}

#[test]
fn garbage_and_a_corrupted_frame_are_counted_and_the_next_frame_still_goes_out() {
    let mut l = logic(Vec::new());
    let mut bad = frame(1077, 100);
    bad[50] ^= 0x01;
    let mut stream = b"garbage\r\n".to_vec();
    stream.extend(&bad);
    stream.extend(frame(1087, 100));
    let mut out = Vec::new();
    l.on_bytes(&stream, 0, &mut out);
    assert_eq!(out.len(), 1, "only the intact frame goes out");
    let s = l.status(0);
    assert_eq!(s.crc_failures, 1);
    assert_eq!(s.frames, 1);
    assert!(s.discarded_bytes >= 9 + bad.len() as u64);
}

#[test]
fn silence_past_the_limit_is_one_stopped_event_and_the_next_frame_one_resumed_event() {
    let mut l = logic(Vec::new());
    assert_eq!(
        l.next_deadline(),
        None,
        "nothing to watch before the first frame"
    );
    let mut out = Vec::new();
    l.on_bytes(&frame(1005, 13), 1000 * MS, &mut out);
    assert_eq!(l.next_deadline(), Some(6000 * MS));
    assert!(l.tick(5999 * MS).is_none());
    let stopped = l.tick(6000 * MS).unwrap();
    assert_eq!(stopped.kind, "corrections_stopped");
    assert_eq!(stopped.last_correction_age_ms, Some(5000));
    assert!(l.tick(9000 * MS).is_none(), "the stop is reported once");
    assert_eq!(l.status(9000 * MS).last_correction_age_ms, Some(8000));
    let resumed = l.on_bytes(&frame(1005, 13), 9500 * MS, &mut out).unwrap();
    assert_eq!(resumed.kind, "corrections_resumed");
    assert_eq!(resumed.last_correction_age_ms, Some(8500));
    assert!(!l.stopped());
}

#[test]
fn the_vehicle_fix_type_is_followed_and_each_change_reported() {
    let mut l = logic(Vec::new());
    assert_eq!(l.status(0).vehicle_fix, "unknown");
    assert_eq!(
        l.on_fix_type(3).unwrap().detail,
        "vehicle fix unknown -> 3d"
    );
    assert!(l.on_fix_type(3).is_none(), "no change, no event");
    assert_eq!(
        l.on_fix_type(5).unwrap().detail,
        "vehicle fix 3d -> rtk_float"
    );
    assert_eq!(
        l.on_fix_type(6).unwrap().detail,
        "vehicle fix rtk_float -> rtk_fixed"
    );
    assert_eq!(l.status(0).vehicle_fix_type, Some(6));
    assert_eq!(fix_name(Some(5)), "rtk_float");
}

#[test]
fn reconnect_waits_double_up_to_the_cap_and_restart_after_a_success() {
    let mut b = ReconnectBackoff::new(500, 3000);
    let waits: Vec<u64> = (0..5).map(|_| b.next_wait_ms()).collect();
    assert_eq!(waits, vec![500, 1000, 2000, 3000, 3000]);
    b.reset();
    assert_eq!(b.next_wait_ms(), 500);
    assert_eq!(b.max_wait_ms(), 3000);
}

#[test]
fn the_gga_sentence_carries_the_vehicle_position_and_rtk_quality() {
    let gps = GpsRaw {
        time_usec: 1_765_670_400_000_000 + 3_723_450_000, // 01:02:03.45 UTC
        fix_type: 6,
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_msl_m: 488.0,
        eph_m: Some(0.8),
        epv_m: None,
        satellites_visible: Some(14),
    };
    let line = gga_of(&gps).unwrap();
    assert!(
        line.starts_with("$GPGGA,010203.45,4723.86452,N,00832.73564,E,4,14,0.8,488.000,M,"),
        "{line}"
    );
    let no_fix = GpsRaw { fix_type: 1, ..gps };
    assert!(gga_of(&no_fix).is_none(), "no GGA without a position");
}

/// A sink that hands messages to the test through a bounded channel.
struct ChannelSink(mpsc::Sender<MavMessage>);

impl RtcmSink for ChannelSink {
    fn send(&self, msg: MavMessage) -> bool {
        self.0.try_send(msg).is_ok()
    }
}

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(10), f)
        .await
        .expect("event in time")
}

async fn next_event(rx: &mut crate::bus::Subscriber<RtkEvent>, kind: &str) -> RtkEvent {
    loop {
        let e = within(rx.recv()).await.unwrap();
        if e.msg.kind == kind {
            return e.msg;
        }
    }
}

#[tokio::test]
async fn a_tcp_server_source_relays_each_client_and_survives_its_departure() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut cfg = RtkConfig::new(RtkSource::TcpServer("127.0.0.1:0".parse().unwrap()));
    cfg.reconnect_initial_ms = 10;
    let (tx, mut rx) = mpsc::channel(64);
    let relay = Arc::new(RtkRelay::new(cfg, Arc::new(ChannelSink(tx))));
    let mut events = bus.subscribe::<RtkEvent>();
    let mut status = bus.subscribe::<RtkStatus>();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let r = relay.clone();
    sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
        let r = r.clone();
        async move { r.run(ctx).await }
    });
    let addr = within(relay.local_addr()).await.unwrap();

    for round in 0..2 {
        let mut client = tokio::net::TcpStream::connect(addr).await.unwrap();
        next_event(&mut events, "connected").await;
        let big = frame(1077, 354);
        client.write_all(&big).await.unwrap();
        let mut got = Vec::new();
        for _ in 0..3 {
            match within(rx.recv()).await.unwrap() {
                MavMessage::GPS_RTCM_DATA(d) => got.push(d),
                other => panic!("only GPS_RTCM_DATA goes out, got {other:?}"),
            }
        }
        assert_eq!(
            reassemble(&got),
            big,
            "round {round}: the frame arrives whole"
        );
        drop(client);
        next_event(&mut events, "disconnected").await;
    }
    let s = loop {
        let s = within(status.recv()).await.unwrap().msg;
        if s.relayed_frames == 2 {
            break s;
        }
    };
    assert!(s.reconnects >= 2, "each departure counts: {}", s.reconnects);
    sup.shutdown(Duration::from_secs(2)).await;
}
