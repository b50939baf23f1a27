//! Tests of the MCAP logger. Files are checked by the reference Python `mcap` reader (in the
//! project's venv, see tests/python/setup.sh) through `check_mcap.py`, with CRC validation.

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use parcelgcs_config::sections::{Compression, McapConfig};
use serde_json::Value;
use tokio_util::sync::CancellationToken;

use super::pipe::Sink;
use super::*;
use crate::bus::{
    AnyMessage, Attitude, Direction, LocalPosition, LogLine, LoggerStats, MavlinkFrame, Stamped,
    StatusText,
};
use crate::supervisor::ActorCtx;
use crate::{Bus, BusCapacity, Clock};

const CHECK_SCRIPT: &str = include_str!("check_mcap.py");

fn python() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python")
}

/// Runs check_mcap.py on a file and parses what it printed.
fn check(mode: &str, path: &Path) -> Value {
    let out = std::process::Command::new(python())
        .arg("-c")
        .arg(CHECK_SCRIPT)
        .arg(mode)
        .arg(path)
        .output()
        .expect("the venv's python runs (tests/python/setup.sh creates it)");
    assert!(
        out.status.success(),
        "check_mcap.py {mode} {} failed: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("check_mcap.py prints json")
}

fn position(i: u32) -> LocalPosition {
    LocalPosition {
        time_boot_ms: i,
        x_m: i as f32 * 0.5,
        y_m: -(i as f32),
        z_m: -2.0,
        vx_m_s: 0.1,
        vy_m_s: 0.2,
        vz_m_s: 0.0,
    }
}

fn attitude(i: u32) -> Attitude {
    Attitude {
        time_boot_ms: i,
        roll_rad: 0.01 * i as f32,
        pitch_rad: -0.02,
        yaw_rad: 1.5,
        rollspeed_rad_s: 0.0,
        pitchspeed_rad_s: 0.0,
        yawspeed_rad_s: 0.1,
    }
}

fn frame(direction: Direction, i: u32) -> MavlinkFrame {
    MavlinkFrame {
        link: "vehicle".into(),
        direction,
        system_id: 1,
        component_id: 1,
        msg_id: 30,
        // A MAVLink 2 header start (0xFD) and a few payload bytes; the logger does not parse it.
        bytes: vec![0xFD, 9, 0, 0, (i % 256) as u8, 1, 1, 30, 0, 0, 1, 2, 3],
    }
}

fn at(stamp_ns: u64, msg: LocalPosition) -> AnyMessage {
    AnyMessage::LocalPosition(Stamped { stamp_ns, msg })
}

fn config(dir: &Path) -> McapConfig {
    McapConfig {
        dir: dir.to_path_buf(),
        // The smallest chunk the config allows, so a few hundred messages make several chunks.
        chunk_size_kb: 16,
        ..McapConfig::default()
    }
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("log dir exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort_by_key(|p| file_index(p));
    files
}

/// The `<n>` of `<vehicle>-<date-time>-<n>.mcap`.
fn file_index(path: &Path) -> u32 {
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default();
    stem.rsplit('-')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or(u32::MAX)
}

fn settings(dir: &Path, chunk_bytes: u64) -> FileSettings {
    FileSettings {
        dir: dir.to_path_buf(),
        vehicle: "testcraft".into(),
        run_start_wall_ns: 1_700_000_000_000_000_000,
        max_file_bytes: u64::MAX,
        max_file_duration_ns: u64::MAX,
        chunk_bytes,
        compression: Some(mcap::Compression::Zstd),
        // The counting tests count bus messages; the pose channel has its own test.
        derive_pose: false,
    }
}

#[tokio::test]
async fn a_run_with_several_topics_passes_the_python_reader_with_crc_validation() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "mcap",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let mut stats = bus.subscribe::<LoggerStats>();
    // Subscribed at the call: everything published from here on is logged.
    let logger = tokio::spawn(run(ctx, config(dir.path()), "test craft/1".into()));

    let mut published_positions = Vec::new();
    for i in 0..100 {
        bus.publish(position(i));
        published_positions.push(vec![i as f64 * 0.5, -(i as f64), -2.0]);
        bus.publish(attitude(i));
        if i < 40 {
            bus.publish(frame(Direction::In, i));
            bus.publish(frame(Direction::Out, i));
        }
        if i % 10 == 0 {
            bus.publish(StatusText {
                severity: 6,
                text: format!("status {i}"),
            });
            bus.publish(LogLine {
                level: "INFO".into(),
                target: "test".into(),
                message: format!("line {i}"),
                file: None,
                line: Some(i),
            });
        }
    }
    cancel.cancel();
    logger
        .await
        .expect("logger task")
        .expect("logger ran without error");

    // The final counters: everything written, nothing dropped.
    let mut last = None;
    while let Some(s) = stats.try_recv() {
        last = Some(s.msg);
    }
    let last = last.expect("the logger published its counters");
    assert_eq!(last.logger, "mcap");
    assert_eq!(last.dropped, 0, "nothing dropped at this rate: {last:?}");
    assert_eq!(last.errors, 0);
    assert_eq!(last.files, 1);

    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 1, "one file per run: {files:?}");
    let name = files[0]
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_string();
    // test_craft_1-YYYYMMDDTHHMMSSZ-0.mcap
    assert!(
        name.starts_with("test_craft_1-") && name.ends_with("Z-0.mcap"),
        "name {name}"
    );
    assert_eq!(
        name.len(),
        "test_craft_1-".len() + 16 + "-0.mcap".len(),
        "name {name}"
    );

    let report = check("full", &files[0]);
    let by_topic = &report["by_topic"];
    assert_eq!(by_topic["/vehicle/local_position"], 100);
    assert_eq!(by_topic["/vehicle/attitude"], 100);
    assert_eq!(by_topic["/mavlink/in"], 40);
    assert_eq!(by_topic["/mavlink/out"], 40);
    assert_eq!(by_topic["/vehicle/status_text"], 10);
    assert_eq!(by_topic["/daemon/log"], 10);
    assert!(
        by_topic["/daemon/logger_stats"].as_u64() >= Some(1),
        "own counters logged too"
    );
    let total: u64 = by_topic
        .as_object()
        .expect("map")
        .values()
        .filter_map(Value::as_u64)
        .sum();
    assert_eq!(report["statistics"]["message_count"].as_u64(), Some(total));
    assert_eq!(
        by_topic["/vehicle/pose"], 100,
        "a foxglove pose per position"
    );
    assert_eq!(
        last.written + 100,
        total,
        "the counters match the file (poses are derived)"
    );
    assert_eq!(
        report["channels"]["/vehicle/pose"]["schema_name"],
        "foxglove.PoseInFrame"
    );
    // The first position precedes every attitude: identity. The last one follows attitude 98
    // (roll 0.98 rad, pitch -0.02, yaw 1.5).
    let poses = report["poses"].as_array().expect("poses");
    assert_eq!(
        poses[0],
        serde_json::json!(["ned", 0.0, 0.0, -2.0, 0.0, 0.0, 0.0, 1.0])
    );
    let q = crate::rerun_log::pose::quaternion_from_euler(0.01 * 98.0, -0.02, 1.5);
    let p99 = &poses[99];
    assert_eq!(p99[1].as_f64(), Some(49.5));
    for (k, want) in q.iter().enumerate() {
        let got = p99[4 + k].as_f64().unwrap_or(f64::NAN);
        assert!(
            (got - f64::from(*want)).abs() < 1e-6,
            "orientation {k}: {p99}"
        );
    }
    assert_eq!(
        report["non_seeking_messages"].as_u64(),
        Some(total),
        "data-section crc read"
    );
    let chunks = report["statistics"]["chunk_count"].as_u64().unwrap_or(0);
    assert!(
        chunks >= 2,
        "16 KiB chunks: several for ~40 KB of json, got {chunks}"
    );
    assert_eq!(
        report["chunk_indexes"].as_u64(),
        Some(chunks),
        "every chunk indexed"
    );
    assert_eq!(report["compressions"], serde_json::json!(["zstd"]));
    assert_eq!(report["log_time_is_publish_time"], true);
    assert_eq!(
        report["positions"],
        serde_json::json!(published_positions),
        "in order, exact"
    );

    for (topic, ch) in report["channels"].as_object().expect("channels") {
        assert_eq!(ch["message_encoding"], "json", "{topic}");
        assert_eq!(ch["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(ch["schema_is_json"], true, "{topic}");
    }
    assert_eq!(
        report["channels"]["/daemon/log"]["schema_name"],
        "foxglove.Log"
    );
    assert_eq!(
        report["channels"]["/mavlink/out"]["schema_name"],
        "parcelgcs.MavlinkFrame"
    );
    assert_eq!(
        report["channels"]["/vehicle/attitude"]["schema_name"],
        "parcelgcs.Attitude"
    );

    let metadata = report["metadata"].as_array().expect("metadata list");
    assert_eq!(metadata.len(), 1);
    assert_eq!(metadata[0]["name"], RUN_METADATA);
    assert_eq!(metadata[0]["metadata"]["vehicle"], "test_craft_1");
    assert_eq!(
        metadata[0]["metadata"]["daemon_version"],
        env!("CARGO_PKG_VERSION")
    );
    assert_eq!(metadata[0]["metadata"]["file_index"], "0");
    let start: u64 = metadata[0]["metadata"]["run_start_wall_ns"]
        .as_str()
        .and_then(|s| s.parse().ok())
        .expect("start wall time in ns");
    let first = report["statistics"]["message_start_time"]
        .as_u64()
        .unwrap_or(0);
    assert!(
        first >= start,
        "log times are wall times after the run start"
    );
}

/// Copies a file as it is now: what a killed daemon would leave on disk.
fn snapshot(path: &Path) -> Vec<u8> {
    std::fs::read(path).expect("readable")
}

/// Message count of each chunk of a finished file that ends within `len` bytes.
fn messages_in_chunks_within(file: &[u8], len: usize) -> usize {
    let summary = mcap::Summary::read(file)
        .expect("summary")
        .expect("a summary");
    summary
        .chunk_indexes
        .iter()
        .filter(|c| (c.chunk_start_offset + c.chunk_length) as usize <= len)
        .map(|c| summary.stream_chunk(file, c).expect("chunk").count())
        .sum()
}

#[test]
fn a_killed_writer_leaves_every_completed_chunk_readable() {
    let dir = tempfile::tempdir().expect("tempdir");
    let counters = Arc::new(WriterCounters::default());
    let mut sink = McapSink::new(
        settings(dir.path(), 4096),
        create_new_file(),
        Clock::new(),
        counters,
        0,
    );
    let path = sink.current_path().expect("file open").to_path_buf();

    // 150 messages, then a tick: all of them are in complete chunks on disk.
    for i in 0..150u32 {
        sink.handle(at(u64::from(i) * 1_000_000, position(i)));
    }
    sink.tick();
    let after_tick = snapshot(&path);
    // 250 more without a tick: the chunks that filled are on disk, the open one is not.
    for i in 150..400u32 {
        sink.handle(at(u64::from(i) * 1_000_000, position(i)));
    }
    let killed = snapshot(&path);
    sink.finish();
    let finished = snapshot(&path);
    assert!(
        killed.len() > after_tick.len(),
        "chunks completed by size reached the disk"
    );
    assert!(finished.starts_with(&killed), "the writer only appends");

    let cut = dir.path().join("after_tick.mcap");
    std::fs::write(&cut, &after_tick).expect("write copy");
    let report = check("stream", &cut);
    assert_eq!(
        report["messages"], 150,
        "everything before the tick: {report}"
    );
    assert_eq!(report["crc_error"], false, "{report}");

    // Killed mid-run: exactly the messages of the chunks that had completed.
    let expected = messages_in_chunks_within(&finished, killed.len());
    assert!(
        expected > 150 && expected < 400,
        "some but not all of the rest: {expected}"
    );
    let cut = dir.path().join("killed.mcap");
    std::fs::write(&cut, &killed).expect("write copy");
    let report = check("stream", &cut);
    assert_eq!(
        report["messages"].as_u64(),
        Some(expected as u64),
        "{report}"
    );
    assert_eq!(report["crc_error"], false, "{report}");
    assert!(
        report["error"].is_string(),
        "an unfinished file ends without a footer: {report}"
    );

    // Cut in the middle of the chunk after the tick: the tick's messages still read.
    let mid = after_tick.len() + (killed.len() - after_tick.len()) / 2;
    let cut = dir.path().join("mid_chunk.mcap");
    std::fs::write(&cut, &finished[..mid]).expect("write copy");
    let report = check("stream", &cut);
    assert_eq!(
        report["messages"].as_u64(),
        Some(messages_in_chunks_within(&finished, mid) as u64),
        "{report}"
    );
    assert!(report["messages"].as_u64() >= Some(150));
    assert_eq!(
        report["crc_error"], false,
        "a cut record is a truncation, not corruption"
    );

    let report = check("full", &path);
    assert_eq!(report["statistics"]["message_count"], 400);
}

#[test]
fn a_tick_closes_the_open_chunk_so_a_slow_trickle_reaches_the_disk() {
    let dir = tempfile::tempdir().expect("tempdir");
    let counters = Arc::new(WriterCounters::default());
    // Default-sized (1 MiB) chunks would hold hours of this trickle.
    let mut sink = McapSink::new(
        settings(dir.path(), 1024 * 1024),
        create_new_file(),
        Clock::new(),
        counters.clone(),
        0,
    );
    let path = sink.current_path().expect("file open").to_path_buf();
    let copy = dir.path().join("copy.mcap");

    sink.handle(at(1_000_000, position(1)));
    std::fs::write(&copy, snapshot(&path)).expect("copy");
    assert_eq!(
        check("stream", &copy)["messages"],
        0,
        "before the tick the chunk is open"
    );

    sink.tick();
    std::fs::write(&copy, snapshot(&path)).expect("copy");
    assert_eq!(
        check("stream", &copy)["messages"],
        1,
        "the tick wrote the chunk"
    );

    let bytes = snapshot(&path).len();
    sink.tick();
    assert_eq!(
        snapshot(&path).len(),
        bytes,
        "an idle tick writes no empty chunk"
    );
    sink.finish();
    assert_eq!(counters.written.load(Ordering::Relaxed), 1);
}

#[test]
fn files_rotate_on_size_and_each_is_complete() {
    let dir = tempfile::tempdir().expect("tempdir");
    let counters = Arc::new(WriterCounters::default());
    let mut s = settings(dir.path(), 2048);
    s.max_file_bytes = 8 * 1024;
    let mut sink = McapSink::new(s, create_new_file(), Clock::new(), counters.clone(), 0);
    for i in 0..600u32 {
        sink.handle(at(u64::from(i) * 1_000_000, position(i)));
    }
    sink.finish();
    let files = mcap_files(dir.path());
    assert!(files.len() >= 3, "8 KiB files of ~60 KB of json: {files:?}");
    let indexes: Vec<u32> = files.iter().map(|p| file_index(p)).collect();
    assert_eq!(
        indexes,
        (0..files.len() as u32).collect::<Vec<_>>(),
        "numbered in order"
    );
    let mut total = 0;
    let mut next_x = 0.0;
    for f in &files {
        let report = check("full", f);
        total += report["statistics"]["message_count"].as_u64().unwrap_or(0);
        // No message lost or repeated at a boundary: positions continue across files.
        for p in report["positions"].as_array().expect("positions") {
            assert_eq!(p[0].as_f64(), Some(next_x), "{}", f.display());
            next_x += 0.5;
        }
        let size = std::fs::metadata(f).expect("metadata").len();
        // The limit is checked against what reached the disk: over by at most a chunk and the
        // summary.
        assert!(
            size < 8 * 1024 + 2048 + 4096,
            "{} is {size} bytes",
            f.display()
        );
    }
    assert_eq!(total, 600);
    assert_eq!(counters.files.load(Ordering::Relaxed) as usize, files.len());
}

#[test]
fn files_rotate_on_duration_measured_on_message_stamps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let counters = Arc::new(WriterCounters::default());
    let mut s = settings(dir.path(), 64 * 1024);
    s.max_file_duration_ns = 1_000_000_000;
    let mut sink = McapSink::new(s, create_new_file(), Clock::new(), counters, 0);
    // 3.5 s of 100 Hz: files start at 0 s, 1 s, 2 s and 3 s.
    for i in 0..350u32 {
        sink.handle(at(u64::from(i) * 10_000_000, position(i)));
    }
    sink.finish();
    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 4, "{files:?}");
    let counts: Vec<u64> = files
        .iter()
        .map(|f| {
            check("full", f)["statistics"]["message_count"]
                .as_u64()
                .unwrap_or(0)
        })
        .collect();
    assert_eq!(counts, vec![100, 100, 100, 50]);
}

/// Opens `/dev/full`: every write fails with ENOSPC, as on a full disk.
fn dev_full() -> Opener {
    Box::new(|_path: &Path| {
        let f = std::fs::OpenOptions::new().write(true).open("/dev/full")?;
        Ok(Box::new(f) as Box<dyn Write + Send>)
    })
}

#[test]
fn a_full_disk_is_counted_and_retried_with_backoff_never_a_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let counters = Arc::new(WriterCounters::default());
    let mut sink = McapSink::new(
        settings(dir.path(), 4096),
        dev_full(),
        Clock::new(),
        counters.clone(),
        0,
    );
    assert!(sink.current_path().is_none(), "the first open failed");
    // 10 s of 10 Hz. Opens are tried at 0 s (start), then after 1, 2 and 4 s of backoff:
    // at 1 s, 3 s and 7 s.
    for i in 0..100u32 {
        sink.handle(at(u64::from(i) * 100_000_000, position(i)));
        sink.tick();
    }
    sink.finish();
    assert_eq!(
        counters.errors.load(Ordering::Relaxed),
        4,
        "one error per attempt"
    );
    assert_eq!(counters.written.load(Ordering::Relaxed), 0);
    assert_eq!(
        counters.write_dropped.load(Ordering::Relaxed),
        100,
        "every message counted"
    );
    assert_eq!(counters.files.load(Ordering::Relaxed), 0);
}

/// A file that takes `limit` bytes and then fails like a disk that filled up.
struct FillingFile {
    file: std::fs::File,
    room: usize,
}

impl Write for FillingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.room == 0 {
            return Err(io::Error::new(
                io::ErrorKind::StorageFull,
                "no space left on device",
            ));
        }
        let n = self.file.write(&buf[..buf.len().min(self.room)])?;
        self.room -= n;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

#[test]
fn a_disk_filling_mid_file_keeps_the_completed_chunks_and_logging_resumes_in_a_new_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let counters = Arc::new(WriterCounters::default());
    let opened = Arc::new(Mutex::new(0u32));
    let opened_in = opened.clone();
    // The first file fills up after 20 KB; the disk has room again for the next one.
    let opener: Opener = Box::new(move |path: &Path| {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)?;
        let mut n = opened_in.lock().map_err(|_| io::Error::other("poisoned"))?;
        *n += 1;
        let room = if *n == 1 { 20_000 } else { usize::MAX };
        Ok(Box::new(FillingFile { file, room }) as Box<dyn Write + Send>)
    });
    let mut sink = McapSink::new(
        settings(dir.path(), 4096),
        opener,
        Clock::new(),
        counters.clone(),
        0,
    );
    // 5 s of 200 Hz.
    for i in 0..1000u32 {
        sink.handle(at(u64::from(i) * 5_000_000, position(i)));
    }
    sink.finish();

    let errors = counters.errors.load(Ordering::Relaxed);
    let written = counters.written.load(Ordering::Relaxed);
    let dropped = counters.write_dropped.load(Ordering::Relaxed);
    assert_eq!(errors, 1, "one failure, then the new file worked");
    assert_eq!(written + dropped, 1000, "every message written or counted");
    assert!(
        dropped >= 200,
        "a second of backoff at 200 Hz is dropped: {dropped}"
    );
    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 2, "{files:?}");
    assert_eq!(*opened.lock().expect("lock"), 2);

    let first = check("stream", &files[0]);
    assert!(
        first["messages"].as_u64() > Some(0),
        "completed chunks survive: {first}"
    );
    assert_eq!(first["crc_error"], false, "{first}");
    let second = check("full", &files[1]);
    let in_second = second["statistics"]["message_count"].as_u64().unwrap_or(0);
    assert!(in_second > 0);
    // Messages lost to the failed chunk are the ones neither file holds.
    let in_first = first["messages"].as_u64().unwrap_or(0);
    assert!(in_first + in_second <= written);
}

#[test]
fn uncompressed_chunks_are_written_when_configured() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = McapConfig {
        compression: Compression::None,
        ..config(dir.path())
    };
    let mut sink = McapSink::new(
        FileSettings::new(&cfg, "x", 0),
        create_new_file(),
        Clock::new(),
        Arc::new(WriterCounters::default()),
        0,
    );
    for i in 0..10u32 {
        sink.handle(at(u64::from(i), position(i)));
    }
    sink.finish();
    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 1);
    let report = check("full", &files[0]);
    assert_eq!(
        report["compressions"],
        serde_json::json!([""]),
        "mcap's name for none"
    );
    // Ten positions and their ten derived poses.
    assert_eq!(report["statistics"]["message_count"], 20);
}

#[tokio::test]
async fn a_writer_that_falls_behind_drops_and_counts_and_the_bus_never_waits() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "mcap",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    // The writer's first open blocks until the test opens the gate: a disk that stalls.
    let (gate_tx, gate_rx) = std::sync::mpsc::channel::<()>();
    let opener: Opener = Box::new(move |path: &Path| {
        let _ = gate_rx.recv();
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)?;
        Ok(Box::new(file) as Box<dyn Write + Send>)
    });
    let cfg = McapConfig {
        queue_depth: 16,
        ..config(dir.path())
    };
    let mut stats = bus.subscribe::<LoggerStats>();
    let logger = tokio::spawn(run_with_opener(ctx, cfg, "v".into(), opener));

    for i in 0..500 {
        bus.publish(position(i));
    }
    // Wait for the counters to show the async side took all 500 off the bus: 16 queued, the
    // rest dropped because the queue was full.
    let mut seen_before_final = 0u64;
    loop {
        let s = stats.recv().await.expect("bus open").msg;
        seen_before_final += 1;
        if s.dropped >= 484 {
            break;
        }
    }
    gate_tx.send(()).expect("writer waiting at the gate");
    cancel.cancel();
    logger.await.expect("logger task").expect("logger ran");
    let mut last = None;
    while let Some(s) = stats.try_recv() {
        seen_before_final += 1;
        last = Some(s.msg);
    }
    let last = last.expect("final counters");
    // The final stats message is published after the writer finished: it is not in the log.
    seen_before_final -= 1;
    assert!(last.dropped >= 484, "{last:?}");
    assert_eq!(
        last.written + last.dropped,
        500 + seen_before_final,
        "every message the logger saw is written or counted as dropped: {last:?}"
    );
    let files = mcap_files(dir.path());
    let report = check("full", &files[0]);
    let poses = report["by_topic"]["/vehicle/pose"].as_u64().unwrap_or(0);
    assert_eq!(
        report["statistics"]["message_count"].as_u64(),
        Some(last.written + poses)
    );
}

#[tokio::test]
async fn a_folder_that_cannot_be_created_fails_the_start_with_its_path() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").expect("write");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let ctx = ActorCtx {
        name: "mcap",
        bus,
        cancel: CancellationToken::new(),
        restarts: 0,
    };
    let cfg = McapConfig {
        dir: file.join("logs"),
        ..McapConfig::default()
    };
    let err = run(ctx, cfg, "v".into())
        .await
        .expect_err("a file is in the way");
    assert!(
        err.to_string().contains("cannot create mcap folder"),
        "{err}"
    );
    assert!(err.to_string().contains("a_file/logs"), "{err}");
}
