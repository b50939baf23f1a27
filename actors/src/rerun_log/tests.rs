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

const POSITIONS_DF: &str = include_str!("positions_df.py");

/// `/world/position` and `/world/vehicle` as rerun-sdk's dataframe API reads them.
fn positions_df(path: &Path) -> Value {
    let out = Command::new(venv_bin("python"))
        .arg("-c")
        .arg(POSITIONS_DF)
        .arg(path)
        .output()
        .expect("the venv's python runs");
    assert!(
        out.status.success(),
        "positions_df.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("positions_df.py prints json")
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
    // The same positions through rerun-sdk's dataframe API (a DataFusion query).
    let df = positions_df(&files[0]);
    let want: Vec<Value> = (0..50)
        .map(|i| serde_json::json!([i as f64, 2.0 * i as f64, -1.5]))
        .collect();
    assert_eq!(df["/world/position"]["values"], serde_json::json!(want));
    assert_eq!(
        df["/world/position"]["capture_time"],
        serde_json::json!(stamps)
    );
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

// ---- The drone, the paths, batteries, flight time; replay of the MCAP log --------------------

use crate::bus::{
    BatteryModule, MocapPose, OffboardEvent, OffboardSetpoint, SafetyEvent, VehicleState,
};
use parcelgcs_airframe::{AssembledDrone, Catalog, PlanSettings, Platform, Spin, plan};

fn platform_a() -> AssembledDrone {
    let catalog = Catalog::default_catalog().expect("catalog");
    plan(&Platform::A.parcel(), &catalog, &PlanSettings::default())
        .expect("plan")
        .drone()
}

fn heartbeat(armed: bool) -> VehicleState {
    VehicleState {
        system_id: 1,
        component_id: 1,
        armed,
        mode: "OFFBOARD".into(),
        custom_mode: 393_216,
        base_mode: if armed { 157 } else { 29 },
        system_status: if armed { 4 } else { 3 },
        autopilot: 12,
        vehicle_type: 2,
    }
}

fn module(motor: u32, voltage_v: f32) -> BatteryModule {
    BatteryModule {
        motor,
        belt: 1,
        node_id: 20 + motor as u8,
        source: "dronecan".into(),
        voltage_v,
        cell_voltage_v: voltage_v / 4.0,
        current_a: 2.5,
        temperature_c: 30.0,
        state_of_charge_pct: Some(80),
        used_pct: Some(1.5),
        status_flags: 0,
        health: Some("ok".into()),
        discharged: false,
        discharged_reason: None,
        lost: false,
        last_seen_ns: Some(1),
    }
}

/// What one short flight puts on the bus, and the wall times the tests check against.
struct Flown {
    /// (wall ns, position) of each LOCAL_POSITION_NED.
    positions: Vec<(u64, [f32; 3])>,
    armed_wall_ns: u64,
    disarmed_wall_ns: u64,
    /// Wall ns of the mocap pose's capture.
    mocap_capture_wall_ns: u64,
    setpoints: Vec<[f32; 3]>,
}

/// A take-off, a few metres of flight and a landing, with its setpoints, batteries, a mocap
/// pose, a phase change and a safety event.
fn fly(bus: &Bus) -> Flown {
    let wall = |stamp| bus.clock().wall_ns(stamp);
    let position = |i: u32| LocalPosition {
        time_boot_ms: i,
        x_m: 0.5 * i as f32,
        y_m: -0.25 * i as f32,
        z_m: -(i.min(4) as f32) * 0.4,
        vx_m_s: 0.0,
        vy_m_s: 0.0,
        vz_m_s: 0.0,
    };
    let mut positions = Vec::new();
    let mut record = |bus: &Bus, i: u32| {
        let p = position(i);
        let stamp = bus.publish(p.clone());
        positions.push((wall(stamp), [p.x_m, p.y_m, p.z_m]));
    };
    bus.publish(heartbeat(false));
    record(bus, 0);
    let armed_wall_ns = wall(bus.publish(heartbeat(true)));
    let mut setpoints = Vec::new();
    for i in 1..=12u32 {
        let sp = [0.5 * i as f32, -0.25 * i as f32, -1.6];
        setpoints.push(sp);
        bus.publish(OffboardSetpoint {
            t_s: i as f64 * 0.1,
            phase: "lissajous".into(),
            position_ned_m: sp.map(f64::from),
            velocity_ned_m_s: [0.0; 3],
            acceleration_ned_m_s2: [0.0; 3],
            yaw_rad: 0.0,
            yaw_rate_rad_s: 0.0,
        });
        record(bus, i);
        if i == 3 {
            bus.publish(module(1, 16.2));
            bus.publish(module(2, 16.0));
            bus.publish(OffboardEvent {
                phase: "lissajous".into(),
                t_s: 0.3,
                detail: "loop 1 of 1".into(),
            });
        }
    }
    let latency_ns = 4_000_000;
    let mocap_stamp = bus.publish(MocapPose {
        body: "parcel".into(),
        body_id: 1,
        frame_number: 77,
        capture_ns: 0,
        latency_ns,
        position_ned_m: [6.0, -3.0, -1.6],
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        mean_error_m: 0.0003,
    });
    bus.publish(module(1, 15.8));
    bus.publish(SafetyEvent {
        source: "battery".into(),
        kind: "discharged".into(),
        action: "land".into(),
        commanded: Some("land".into()),
        message: "module 2 discharged".into(),
        discharged: 1,
        lost: 0,
        modules_total: 4,
        modules: vec![],
    });
    let disarmed_wall_ns = wall(bus.publish(heartbeat(false)));
    record(bus, 13);
    Flown {
        positions,
        armed_wall_ns,
        disarmed_wall_ns,
        mocap_capture_wall_ns: wall(mocap_stamp) - latency_ns,
        setpoints,
    }
}

fn as_f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number") as f32)
        .collect()
}

/// Rerun's packed `0xRRGGBBAA` of an opaque colour.
fn rgba(c: [u8; 3]) -> u64 {
    (u64::from(c[0]) << 24) | (u64::from(c[1]) << 16) | (u64::from(c[2]) << 8) | 0xff
}

#[tokio::test]
async fn a_flight_draws_the_planned_drone_its_paths_batteries_events_and_flight_time() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "rerun",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let drone = platform_a();
    let logger = tokio::spawn(run_with_airframe(
        ctx,
        config(dir.path()),
        "v".into(),
        Some(drone.clone()),
    ));
    let flown = fly(&bus);
    cancel.cancel();
    logger.await.expect("task").expect("logger ran");

    let files = rrd_files(dir.path());
    let (ok, text) = verify(&files[0]);
    assert!(
        ok && text.contains("1 file verified without error"),
        "{text}"
    );
    let e = &read_back(&files[0])["entities"];

    // The planned drone, static under the vehicle's transform.
    let parcel = &e["/world/vehicle/parcel"];
    assert_eq!(parcel["static"], serde_json::json!([true]));
    let s = drone.parcel_size_m;
    assert_eq!(
        as_f32s(&parcel["box_half_sizes"][0]),
        [0.5 * s.x as f32, 0.5 * s.y as f32, 0.5 * s.z as f32]
    );
    let modules = &e["/world/vehicle/modules"];
    let colors: Vec<u64> = modules["colors"][0]
        .as_array()
        .expect("one colour per module")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    let want: Vec<u64> = drone
        .rotors
        .iter()
        .map(|r| match r.spin {
            Spin::Cw => rgba(airframe::CW_RGB),
            Spin::Ccw => rgba(airframe::CCW_RGB),
        })
        .collect();
    assert_eq!(colors, want, "Fig. 10 colours, green CW and cyan CCW");
    let labels = modules["labels"][0].as_array().expect("labels");
    assert_eq!(labels.len(), drone.rotors.len());
    assert!(
        labels[0].as_str().is_some_and(|l| l.starts_with("M1 ")),
        "{labels:?}"
    );
    assert_eq!(
        e["/world/vehicle/propellers"]["strips"][0]
            .as_array()
            .map(Vec::len),
        Some(drone.rotors.len()),
        "one disc per module"
    );

    // The flown path: every position (they are 0.5 m apart), as the last strip logged.
    let strips = e["/world/trajectory"]["strips"].as_array().expect("strips");
    let last: Vec<Vec<f32>> = strips
        .last()
        .and_then(Value::as_array)
        .expect("a strip")
        .iter()
        .map(as_f32s)
        .collect();
    let want: Vec<Vec<f32>> = flown.positions.iter().map(|(_, p)| p.to_vec()).collect();
    assert_eq!(last, want);
    let sp_last: Vec<Vec<f32>> = e["/world/setpoint_path"]["strips"]
        .as_array()
        .and_then(|s| s.last())
        .and_then(Value::as_array)
        .expect("setpoint strip")
        .iter()
        .map(as_f32s)
        .collect();
    assert_eq!(
        sp_last,
        flown
            .setpoints
            .iter()
            .map(|p| p.to_vec())
            .collect::<Vec<_>>()
    );

    // Flight time: none before arming, wall time since arming while armed, none after.
    let vehicle = &e["/world/vehicle"];
    let capture: Vec<u64> = vehicle["capture_time"]
        .as_array()
        .expect("capture times")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    let flight = vehicle["flight_time"].as_array().expect("flight times");
    assert_eq!(capture.len(), flown.positions.len());
    for (i, (t, f)) in capture.iter().zip(flight).enumerate() {
        if *t < flown.armed_wall_ns || *t >= flown.disarmed_wall_ns {
            assert!(f.is_null(), "row {i}: not armed, not on flight_time: {f}");
        } else {
            assert_eq!(f.as_u64(), Some(t - flown.armed_wall_ns), "row {i}");
        }
    }

    // Batteries per module; the mocap pose at its capture time; events as text.
    assert_eq!(
        e["/battery/module/1/voltage_v"]["scalars"],
        serde_json::json!([16.200000762939453, 15.800000190734863])
    );
    assert_eq!(e["/battery/module/2/voltage_v"]["rows"], 1);
    assert_eq!(
        e["/world/mocap"]["capture_time"],
        serde_json::json!([flown.mocap_capture_wall_ns])
    );
    assert_eq!(
        e["/safety/event"]["text"],
        serde_json::json!(["battery discharged (land): module 2 discharged"])
    );
    assert_eq!(e["/safety/event"]["level"], serde_json::json!(["CRITICAL"]));
    assert_eq!(
        e["/offboard/event"]["text"],
        serde_json::json!(["lissajous at t = 0.30 s: loop 1 of 1"])
    );
}

#[tokio::test]
async fn replaying_the_mcap_log_of_a_flight_gives_the_live_recordings_positions_and_events() {
    let dir = tempfile::tempdir().expect("tempdir");
    let live_dir = dir.path().join("live");
    let mcap_dir = dir.path().join("mcap");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = |name| ActorCtx {
        name,
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let drone = platform_a();
    let rerun_logger = tokio::spawn(run_with_airframe(
        ctx("rerun"),
        config(&live_dir),
        "v".into(),
        Some(drone.clone()),
    ));
    let mcap_cfg = parcelgcs_config::sections::McapConfig {
        dir: mcap_dir.clone(),
        ..Default::default()
    };
    let mcap_logger = tokio::spawn(crate::mcap_log::run(ctx("mcap"), mcap_cfg, "v".into()));
    fly(&bus);
    cancel.cancel();
    rerun_logger.await.expect("task").expect("rerun logger");
    mcap_logger.await.expect("task").expect("mcap logger");

    let mut mcaps: Vec<PathBuf> = std::fs::read_dir(&mcap_dir)
        .expect("mcap dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    mcaps.sort();
    assert_eq!(mcaps.len(), 1, "{mcaps:?}");
    let replayed = dir.path().join("replay.rrd");
    let counts = replay::replay_files(
        &mcaps,
        &replay::ReplayOptions {
            rrd: Some(replayed.clone()),
            airframe: Some(drone),
            recording_name: "v (replay)".into(),
            ..Default::default()
        },
    )
    .expect("replay");
    assert_eq!(counts.files, 1);
    assert_eq!(counts.truncated, 0);
    assert_eq!(counts.errors, 0);
    assert!(counts.messages > 30, "{counts:?}");

    let (ok, text) = verify(&replayed);
    assert!(
        ok && text.contains("1 file verified without error"),
        "{text}"
    );
    let live_rrd = rrd_files(&live_dir)[0].clone();
    assert_eq!(
        positions_df(&replayed),
        positions_df(&live_rrd),
        "the dataframe API reads the same positions from both"
    );
    let live = read_back(&live_rrd);
    let again = read_back(&replayed);
    for path in [
        "/world/vehicle",
        "/world/position",
        "/world/trajectory",
        "/world/setpoint_path",
        "/world/mocap",
        "/world/vehicle/parcel",
        "/world/vehicle/modules",
        "/world/vehicle/propellers",
        "/battery/module/1/voltage_v",
        "/vehicle/local_position/x_m",
        "/offboard/setpoint/position_ned_m/0",
        "/safety/event",
        "/offboard/event",
    ] {
        assert_eq!(
            again["entities"][path], live["entities"][path],
            "{path}: the replay draws what the live logger drew"
        );
    }
    assert!(
        live["entities"]["/world/vehicle"]["translation"]
            .as_array()
            .is_some_and(|t| t.len() == 14),
        "14 positions: {}",
        live["entities"]["/world/vehicle"]
    );
}

#[test]
fn a_file_that_is_not_mcap_is_refused_by_name_and_the_recording_still_closes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bogus = dir.path().join("flight.mcap");
    std::fs::write(&bogus, b"not an mcap file").expect("write");
    let out = dir.path().join("out.rrd");
    let err = replay::replay_files(
        std::slice::from_ref(&bogus),
        &replay::ReplayOptions {
            rrd: Some(out.clone()),
            ..Default::default()
        },
    )
    .expect_err("refused");
    assert!(
        err.to_string().contains("flight.mcap is not an mcap file"),
        "{err}"
    );
    let (ok, text) = verify(&out);
    assert!(
        ok && text.contains("1 file verified without error"),
        "{text}"
    );
}
