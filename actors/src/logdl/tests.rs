//! The log-download state machines on their own, then the client over a real vehicle link with
//! paused tokio time against a stand-in vehicle on 127.0.0.1 that loses chunks on purpose.

use std::collections::HashSet;
use std::time::Duration;

use parcelgcs_config::{MavAddress, VehicleConfig};
use parcelgcs_protocols::mav::common::{LOG_DATA_DATA, LOG_ENTRY_DATA};
use parcelgcs_protocols::mav::{Encoder, Framer};
use tokio::net::UdpSocket;

use super::logic::*;
use super::*;
use crate::bus::LogDownloadEvent;
use crate::clock::Clock;
use crate::supervisor::{Backoff, Restart, Stage, Supervisor};
use crate::vehicle::VehicleLink;
use crate::{Bus, BusCapacity};

const T: Target = Target {
    system: 1,
    component: 1,
};
const MS: u64 = 1_000_000;

fn entry(id: u16, num_logs: u16, size: u32) -> MavMessage {
    MavMessage::LOG_ENTRY(LOG_ENTRY_DATA {
        time_utc: 0,
        size,
        id,
        num_logs,
        last_log_num: num_logs.saturating_sub(1),
    })
}

/// A deterministic file: bytes that differ from block to block.
fn file(size: usize) -> Vec<u8> {
    (0..size).map(|i| (i * 7 + i / 90) as u8).collect()
}

fn chunk(bytes: &[u8], id: u16, ofs: u32) -> MavMessage {
    let from = ofs as usize;
    let n = bytes.len().saturating_sub(from).min(90);
    let mut data = [0u8; 90];
    data[..n].copy_from_slice(&bytes[from..from + n]);
    MavMessage::LOG_DATA(LOG_DATA_DATA {
        ofs,
        id,
        count: n as u8,
        data,
    })
}

fn request(m: &Option<MavMessage>) -> (u32, u32) {
    match m {
        Some(MavMessage::LOG_REQUEST_DATA(r)) => (r.ofs, r.count),
        other => panic!("expected LOG_REQUEST_DATA, got {other:?}"),
    }
}

#[test]
fn a_list_collects_every_entry_once_and_asks_again_after_a_timeout() {
    let (mut l, first) = List::new(T, 100 * MS, 2, 0);
    assert!(matches!(first, MavMessage::LOG_REQUEST_LIST(r) if r.start == 0 && r.end == 0xffff));
    assert!(l.tick(50 * MS).is_none());
    // Nothing came: asked again at the deadline.
    assert!(matches!(
        l.tick(100 * MS),
        Some(MavMessage::LOG_REQUEST_LIST(_))
    ));
    assert!(l.on_message(&entry(1, 2, 500), 120 * MS).is_none());
    assert!(l.on_message(&entry(1, 2, 500), 121 * MS).is_none());
    assert!(l.result().is_none(), "a duplicate does not count twice");
    l.on_message(&entry(0, 2, 300), 122 * MS);
    let got = l.result().unwrap().as_ref().unwrap();
    assert_eq!(
        got.iter().map(|e| (e.id, e.size)).collect::<Vec<_>>(),
        vec![(0, 300), (1, 500)]
    );
    assert_eq!(newest(got).map(|e| e.id), Some(1));
}

#[test]
fn a_vehicle_without_logs_gives_an_empty_list_and_silence_gives_a_timeout() {
    let (mut l, _) = List::new(T, 100 * MS, 2, 0);
    l.on_message(&entry(0, 0, 0), 1);
    assert_eq!(l.result(), Some(&Ok(Vec::new())));
    let (mut l, _) = List::new(T, 100 * MS, 1, 0);
    assert!(l.tick(100 * MS).is_some());
    assert!(l.tick(200 * MS).is_none());
    assert!(matches!(
        l.result(),
        Some(Err(LogError::Timeout {
            what: "LOG_ENTRY",
            attempts: 2
        }))
    ));
}

#[test]
fn a_download_without_loss_is_one_request_and_ends_with_log_request_end() {
    let bytes = file(1000);
    let e = LogEntry {
        id: 3,
        num_logs: 4,
        last_log_num: 3,
        time_utc: 0,
        size: 1000,
    };
    let (mut d, first) = Download::new(T, &e, 100 * MS, 3, 0).unwrap();
    assert_eq!(request(&first), (0, 1000));
    let mut last = None;
    for ofs in (0..1000).step_by(90) {
        // Another log's chunk is ignored.
        assert!(d.on_message(&chunk(&bytes, 2, ofs), 1).is_none());
        last = d.on_message(&chunk(&bytes, 3, ofs), 1);
    }
    assert!(matches!(last, Some(MavMessage::LOG_REQUEST_END(_))));
    assert_eq!(d.progress().rerequests, 0);
    assert_eq!(d.into_data().unwrap(), bytes);
}

#[test]
fn lost_chunks_are_re_requested_gap_by_gap_after_the_stream_passes_them() {
    let bytes = file(1000);
    let e = LogEntry {
        id: 0,
        num_logs: 1,
        last_log_num: 0,
        time_utc: 0,
        size: 1000,
    };
    let (mut d, _) = Download::new(T, &e, 100 * MS, 3, 0).unwrap();
    // Blocks 2 and 3 (ofs 180..360) and 7 (630..720) are lost.
    let lost: HashSet<u32> = [180, 270, 630].into();
    let mut out = None;
    for ofs in (0..1000).step_by(90) {
        if !lost.contains(&ofs) {
            out = d.on_message(&chunk(&bytes, 0, ofs), 1);
        }
    }
    // The last chunk ends the stream: the first gap, both blocks, is asked for at once.
    assert_eq!(request(&out), (180, 180));
    assert!(d.on_message(&chunk(&bytes, 0, 180), 2).is_none());
    let out = d.on_message(&chunk(&bytes, 0, 270), 2);
    assert_eq!(request(&out), (630, 90));
    // A late duplicate changes nothing.
    assert!(d.on_message(&chunk(&bytes, 0, 90), 2).is_none());
    let out = d.on_message(&chunk(&bytes, 0, 630), 3);
    assert!(matches!(out, Some(MavMessage::LOG_REQUEST_END(_))));
    let p = d.progress();
    assert_eq!(
        (p.received, p.size, p.rerequests, p.ignored),
        (1000, 1000, 2, 1)
    );
    assert_eq!(d.into_data().unwrap(), bytes);
}

#[test]
fn a_lost_last_chunk_is_re_requested_on_timeout_and_silence_ends_the_download() {
    let bytes = file(200);
    let e = LogEntry {
        id: 0,
        num_logs: 1,
        last_log_num: 0,
        time_utc: 0,
        size: 200,
    };
    let (mut d, _) = Download::new(T, &e, 100 * MS, 2, 0).unwrap();
    d.on_message(&chunk(&bytes, 0, 0), 10 * MS);
    d.on_message(&chunk(&bytes, 0, 90), 10 * MS);
    assert_eq!(d.deadline(), Some(110 * MS));
    assert!(d.tick(109 * MS).is_none());
    assert_eq!(request(&d.tick(110 * MS)), (180, 20));
    assert_eq!(request(&d.tick(210 * MS)), (180, 20));
    // Third silent timeout with retries = 2: failed, and the vehicle is told to stop.
    assert!(matches!(
        d.tick(310 * MS),
        Some(MavMessage::LOG_REQUEST_END(_))
    ));
    assert!(matches!(
        d.result(),
        Some(Err(LogError::Timeout {
            what: "LOG_DATA",
            ..
        }))
    ));
}

#[test]
fn bad_chunks_and_sizes_are_refused_without_panicking() {
    let e = LogEntry {
        id: 0,
        num_logs: 1,
        last_log_num: 0,
        time_utc: 0,
        size: 200,
    };
    let (mut d, _) = Download::new(T, &e, 100 * MS, 2, 0).unwrap();
    let bytes = file(400);
    // Misaligned, past the end, a short chunk where a full one belongs: ignored.
    d.on_message(&chunk(&bytes, 0, 45), 1);
    d.on_message(&chunk(&bytes, 0, 270), 1);
    let mut short = chunk(&bytes, 0, 0);
    if let MavMessage::LOG_DATA(c) = &mut short {
        c.count = 10;
    }
    d.on_message(&short, 1);
    assert_eq!(d.progress().received, 0);
    assert_eq!(d.progress().ignored, 3);
    // End of file before the entry's size: truncated.
    let eof = MavMessage::LOG_DATA(LOG_DATA_DATA {
        ofs: 90,
        id: 0,
        count: 0,
        data: [0; 90],
    });
    assert!(matches!(
        d.on_message(&eof, 2),
        Some(MavMessage::LOG_REQUEST_END(_))
    ));
    assert_eq!(
        d.result(),
        Some(&Err(LogError::Truncated {
            id: 0,
            at: 90,
            size: 200
        }))
    );
    let huge = LogEntry {
        size: u32::MAX,
        ..e
    };
    assert!(matches!(
        Download::new(T, &huge, 1, 1, 0),
        Err(LogError::TooLarge { .. })
    ));
    let empty = LogEntry { size: 0, ..e };
    let (d, first) = Download::new(T, &empty, 1, 1, 0).unwrap();
    assert!(first.is_none());
    assert_eq!(d.into_data(), Some(Vec::new()));
}

/// A stand-in vehicle serving one log over the log protocol on loopback. It ignores the first
/// LOG_REQUEST_LIST and drops every `drop_every`-th chunk the first time it is sent.
struct Vehicle {
    socket: UdpSocket,
    framer: Framer,
    encoder: Encoder,
    logs: Vec<Vec<u8>>,
    drop_every: usize,
    lists: u32,
    sent_once: HashSet<u32>,
    chunks: usize,
    ends: u32,
}

impl Vehicle {
    async fn serve(mut self) -> (u32, u32) {
        let mut buf = vec![0u8; 2048];
        loop {
            let Ok((n, from)) = self.socket.recv_from(&mut buf).await else {
                continue;
            };
            let frames: Vec<_> = self
                .framer
                .decode_datagram(&buf[..n])
                .into_iter()
                .flatten()
                .collect();
            for f in frames {
                let mut replies = Vec::new();
                match f.message {
                    Some(MavMessage::LOG_REQUEST_LIST(_)) => {
                        self.lists += 1;
                        if self.lists > 1 {
                            for (id, l) in self.logs.iter().enumerate() {
                                replies.push(entry(
                                    id as u16,
                                    self.logs.len() as u16,
                                    l.len() as u32,
                                ));
                            }
                        }
                    }
                    Some(MavMessage::LOG_REQUEST_DATA(r)) => {
                        let Some(log) = self.logs.get(usize::from(r.id)) else {
                            continue;
                        };
                        let end = r.ofs.saturating_add(r.count).min(log.len() as u32);
                        let mut ofs = r.ofs;
                        while ofs < end {
                            self.chunks += 1;
                            let first_time = self.sent_once.insert(ofs);
                            if !(first_time && self.chunks.is_multiple_of(self.drop_every)) {
                                replies.push(chunk(log, r.id, ofs));
                            }
                            ofs += 90;
                        }
                    }
                    Some(MavMessage::LOG_REQUEST_END(_)) => {
                        self.ends += 1;
                        return (self.lists, self.ends);
                    }
                    _ => {}
                }
                for m in replies {
                    let bytes = self.encoder.encode(&m, 0);
                    let _ = self.socket.send_to(&bytes, from).await;
                }
            }
        }
    }
}

#[tokio::test(start_paused = true)]
async fn the_newest_log_is_archived_intact_through_lost_entries_and_chunks() {
    let socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = socket.local_addr().unwrap();
    let old = file(500);
    let newest_bytes: Vec<u8> = file(20_000).into_iter().rev().collect();
    let vehicle = Vehicle {
        socket,
        framer: Framer::new(None),
        encoder: Encoder::new(1, 1, None),
        logs: vec![old, newest_bytes.clone()],
        drop_every: 9,
        lists: 0,
        sent_once: HashSet::new(),
        chunks: 0,
        ends: 0,
    };
    let served = tokio::spawn(vehicle.serve());

    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut events = bus.subscribe::<LogDownloadEvent>();
    let (link, handle) = VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(addr)), Vec::new());
    let link = std::sync::Arc::new(link);
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    handle.local_addr().await;

    let dir = tempfile::tempdir().unwrap();
    let client = LogClient::new(handle, bus.clone(), T);
    let (e, path) = client
        .archive_newest(&dir.path().join("logs"), "flight_1")
        .await
        .unwrap();
    assert_eq!((e.id, e.size), (1, 20_000));
    assert_eq!(path, dir.path().join("logs/flight_1.ulg"));
    assert_eq!(std::fs::read(&path).unwrap(), newest_bytes);
    let (lists, ends) = tokio::time::timeout(Duration::from_secs(5), served)
        .await
        .unwrap()
        .unwrap();
    assert!(lists >= 2, "the first list request went unanswered");
    assert_eq!(ends, 1, "LOG_REQUEST_END once, at the end");

    let mut kinds = Vec::new();
    let mut done = None;
    while let Some(ev) = events.try_recv() {
        kinds.push(ev.msg.kind.clone());
        if ev.msg.kind == "done" {
            done = Some(ev.msg);
        }
    }
    assert_eq!(kinds.first().map(String::as_str), Some("listed"));
    assert!(
        kinds.iter().filter(|k| *k == "progress").count() >= 5,
        "{kinds:?}"
    );
    let done = done.expect("a done event");
    assert_eq!(done.received, 20_000);
    // 223 chunks, every 9th lost the first time: 24 gaps, each re-requested at least once.
    assert!(done.rerequests >= 24, "{done:?}");
    assert!(done.detail.ends_with("flight_1.ulg"));
    let _ = sup.shutdown(Duration::from_secs(1)).await;
}
