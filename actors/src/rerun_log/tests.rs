//! Tests of the Rerun logger: recordings checked by `rerun rrd verify` and read back with
//! rerun-sdk 0.36 from the project's venv (tests/python/setup.sh).

use std::path::{Path, PathBuf};
use std::process::Command;

use parcelgcs_config::sections::RerunConfig;
use serde_json::Value;
use tokio_util::sync::CancellationToken;

use super::*;
use crate::bus::{
    Attitude, LinkEvent, LocalPosition, LoggerStats, MavlinkFrame, StatusText, SysStatus,
};
use crate::supervisor::ActorCtx;
use crate::{Bus, BusCapacity, Clock};

const CHECK_SCRIPT: &str = include_str!("check_rrd.py");

fn venv_bin(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../.venv/bin")
        .join(name)
}

fn read_back(path: &Path) -> Value {
    let out = Command::new(venv_bin("python"))
        .arg("-c")
        .arg(CHECK_SCRIPT)
        .arg(path)
        .output()
        .expect("the venv's python runs (tests/python/setup.sh creates it)");
    assert!(
        out.status.success(),
        "check_rrd.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("check_rrd.py prints json")
}

/// `rerun rrd verify`'s combined output. It exits 0 on garbage too ("0 files verified"), so
/// the tests read its words.
fn verify(path: &Path) -> (bool, String) {
    let out = Command::new(venv_bin("rerun"))
        .args(["rrd", "verify"])
        .arg(path)
        .output()
        .expect("the venv's rerun runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

fn rrd_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "rrd"))
        .collect();
    files.sort();
    files
}

fn config(dir: &Path) -> RerunConfig {
    RerunConfig {
        dir: dir.to_path_buf(),
        ..RerunConfig::default()
    }
}

#[tokio::test]
async fn a_run_leaves_an_rrd_that_rerun_verifies_and_reads_back_in_rerun_sdk() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "rerun",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let mut stats = bus.subscribe::<LoggerStats>();
    let logger = tokio::spawn(run(ctx, config(dir.path()), "craft 7".into()));

    let mut stamps = Vec::new();
    for i in 0..50u32 {
        let stamp = bus.publish(LocalPosition {
            time_boot_ms: i,
            x_m: i as f32,
            y_m: 2.0 * i as f32,
            z_m: -1.5,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
            vz_m_s: 0.0,
        });
        stamps.push(bus.clock().wall_ns(stamp));
    }
    bus.publish(Attitude {
        time_boot_ms: 50,
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: std::f32::consts::FRAC_PI_2,
        rollspeed_rad_s: 0.0,
        pitchspeed_rad_s: 0.0,
        yawspeed_rad_s: 0.0,
    });
    bus.publish(StatusText {
        severity: 4,
        text: "low battery".into(),
    });
    bus.publish(LinkEvent {
        up: false,
        system_id: 1,
        reason: "no heartbeat for 3000 ms".into(),
    });
    bus.publish(SysStatus {
        voltage_battery_v: 15.2,
        current_battery_a: 3.5,
        battery_remaining_pct: 80,
        load_pct: 20.0,
        drop_rate_comm_pct: 0.0,
        errors_comm: 0,
        sensors_present: 1,
        sensors_enabled: 1,
        sensors_health: 1,
    });
    bus.publish(MavlinkFrame {
        link: "vehicle".into(),
        direction: crate::bus::Direction::In,
        system_id: 1,
        component_id: 1,
        msg_id: 0,
        bytes: vec![0xFD],
    });
    cancel.cancel();
    logger
        .await
        .expect("logger task")
        .expect("logger ran without error");

    let mut last = None;
    while let Some(s) = stats.try_recv() {
        if s.msg.logger == LOGGER {
            last = Some(s.msg);
        }
    }
    let last = last.expect("counters published");
    assert_eq!(last.dropped, 0);
    assert_eq!(last.errors, 0);
    assert_eq!(last.files, 1);

    let files = rrd_files(dir.path());
    assert_eq!(files.len(), 1, "{files:?}");
    let name = files[0]
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_string();
    assert!(
        name.starts_with("craft_7-") && name.ends_with("Z.rrd"),
        "{name}"
    );

    let (ok, text) = verify(&files[0]);
    assert!(ok, "rerun rrd verify failed: {text}");
    assert!(
        text.contains("1 file verified without error"),
        "verify output: {text}"
    );

    let report = read_back(&files[0]);
    assert_eq!(report["recordings"], 1);
    let e = &report["entities"];
    let vehicle = &e["/world/vehicle"];
    // 50 positions and one attitude, each a full transform.
    assert_eq!(vehicle["rows"], 51, "{vehicle}");
    let translations = vehicle["translation"].as_array().expect("translations");
    for (i, t) in translations.iter().take(50).enumerate() {
        assert_eq!(
            t,
            &serde_json::json!([i as f64, 2.0 * i as f64, -1.5]),
            "row {i}"
        );
    }
    assert_eq!(
        translations.last(),
        Some(&serde_json::json!([49.0, 98.0, -1.5]))
    );
    let q = vehicle["quaternion"]
        .as_array()
        .and_then(|q| q.last())
        .expect("rotations");
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let expect = [0.0, 0.0, half, half];
    for (got, want) in q.as_array().expect("xyzw").iter().zip(expect) {
        assert!(
            (got.as_f64().unwrap_or(f64::NAN) - want).abs() < 1e-6,
            "yaw 90°: {q}"
        );
    }
    let times: Vec<u64> = vehicle["capture_time"]
        .as_array()
        .expect("times")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert_eq!(
        &times[..50],
        &stamps[..],
        "capture_time is the wall time of the bus stamps"
    );

    assert_eq!(e["/world/position"]["rows"], 50);
    assert_eq!(
        e["/world"]["view_coordinates"].as_array().map(Vec::len),
        Some(1),
        "static NED"
    );
    assert_eq!(
        e["/vehicle/status_text"]["text"],
        serde_json::json!(["low battery"])
    );
    assert_eq!(
        e["/vehicle/status_text"]["level"],
        serde_json::json!(["WARN"])
    );
    let link = &e["/vehicle/link"]["text"][0];
    assert!(
        link.as_str().is_some_and(|t| t.starts_with("link down")),
        "{link}"
    );
    assert_eq!(
        e["/vehicle/sys_status/voltage_battery_v"]["scalars"][0].as_f64(),
        Some(15.199999809265137)
    );
    assert_eq!(
        e["/vehicle/local_position/x_m"]["rows"], 50,
        "telemetry fields as scalars"
    );
    assert!(
        e.get("/mavlink/in").is_none(),
        "raw frames stay in the mcap log"
    );
}

#[tokio::test]
async fn a_connect_url_that_is_not_a_rerun_proxy_fails_the_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let ctx = ActorCtx {
        name: "rerun",
        bus,
        cancel: CancellationToken::new(),
        restarts: 0,
    };
    let cfg = RerunConfig {
        connect_url: Some("rerun+http://127.0.0.1:9876/not-a-proxy".into()),
        ..config(dir.path())
    };
    let err = run(ctx, cfg, "v".into()).await.expect_err("refused");
    assert!(err.to_string().contains("not a proxy url"), "{err}");
}

#[test]
fn json_fields_flatten_to_scalar_paths() {
    let mut out = Vec::new();
    sink::flatten(
        "",
        &serde_json::json!({"a": 1.5, "b": {"c": true, "d": [3, 4]}, "s": "text", "n": null}),
        &mut out,
    );
    out.sort_by(|a, b| a.0.cmp(&b.0));
    let want: Vec<(String, f64)> = vec![
        ("a".into(), 1.5),
        ("b/c".into(), 1.0),
        ("b/d/0".into(), 3.0),
        ("b/d/1".into(), 4.0),
    ];
    assert_eq!(out, want);
}

#[tokio::test]
async fn a_viewer_that_is_not_there_neither_blocks_nor_fails_the_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A loopback port with nothing listening: bind port 0, note it, close it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "rerun",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let cfg = RerunConfig {
        connect_url: Some(format!("rerun+http://127.0.0.1:{port}/proxy")),
        ..config(dir.path())
    };
    let mut stats = bus.subscribe::<LoggerStats>();
    let logger = tokio::spawn(run(ctx, cfg, "v".into()));
    for i in 0..20u32 {
        bus.publish(StatusText {
            severity: 6,
            text: format!("line {i}"),
        });
    }
    cancel.cancel();
    // Returns once the final flush gives up on the viewer (FLUSH_TIMEOUT).
    logger
        .await
        .expect("logger task")
        .expect("an absent viewer is not a failure");
    let mut last = None;
    while let Some(s) = stats.try_recv() {
        last = Some(s.msg);
    }
    let last = last.expect("counters");
    assert_eq!(last.dropped, 0);
    assert!(
        last.errors >= 1,
        "the failed flush to the viewer is counted: {last:?}"
    );
    let files = rrd_files(dir.path());
    assert_eq!(files.len(), 1);
    let (ok, text) = verify(&files[0]);
    assert!(
        ok && text.contains("1 file verified without error"),
        "the file is complete: {text}"
    );
    let report = read_back(&files[0]);
    assert_eq!(report["entities"]["/vehicle/status_text"]["rows"], 20);
}

#[test]
fn a_second_run_in_the_same_second_gets_its_own_rrd_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = config(dir.path());
    // 2023-11-14T22:13:20Z.
    let wall = 1_700_000_000_000_000_000;
    let first = rrd_path(&cfg, "v", wall);
    assert_eq!(first, dir.path().join("v-20231114T221320Z.rrd"));
    std::fs::write(&first, b"").expect("write");
    assert_eq!(
        rrd_path(&cfg, "v", wall),
        dir.path().join("v-20231114T221320Z-1.rrd")
    );
}
