//! The vehicle's own flight log: the SITL vehicle writes a ULog from arming to disarming and
//! serves it over MAVLink's log protocol; a ground station downloads it after landing and a
//! third-party parser (pyulog) reads it. Two ground stations: pymavlink (a third-party client,
//! flying and downloading the way QGroundControl does) and the daemon's own `actors::logdl`
//! (over the vehicle link, as `parcelgcs demo` archives the log beside the MCAP).
//!
//! The flight is short: arm, take off to 2 m, hover 3 s, land, the vehicle disarms itself.
//! pyulog must find PX4's topics and fields, the hover at z ≈ −2 m in `vehicle_local_position`,
//! armed then standby in `vehicle_status`, the parameters and the logger's strings.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::bus::{LocalPosition, LogDownloadEvent, VehicleState};
use parcelgcs_actors::logdl::{self, LogClient, logic::Target};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::vehicle::logic::CommandRequest;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, VehicleConfig};
use parcelgcs_protocols::mav::common::MavCmd;
use parcelgcs_sim::fixtures::quad_x;
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};
use parcelgcs_tests::{Peer, python, root};

/// pyulog's summary of a ULog (tests/python/ulog_check.py), run as a plain process so it works
/// from any runtime, paused or not.
fn pyulog_summary(path: &Path) -> serde_json::Value {
    let out = std::process::Command::new(python())
        .arg(root().join("tests/python/ulog_check.py"))
        .arg(path)
        .output()
        .expect("run ulog_check.py");
    assert!(
        out.status.success(),
        "pyulog could not read {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("ulog_check.py prints JSON")
}

/// What both downloads must show about the flight.
fn check_flight_log(s: &serde_json::Value) {
    let topics = s["topics"].as_object().unwrap();
    for (topic, fields) in [
        (
            "vehicle_local_position",
            &[
                "timestamp",
                "x",
                "y",
                "z",
                "vx",
                "vy",
                "vz",
                "heading",
                "xy_valid",
            ][..],
        ),
        ("vehicle_attitude", &["timestamp", "q[0]", "q[3]"][..]),
        (
            "vehicle_local_position_setpoint",
            &["timestamp", "x", "z", "yaw", "thrust[2]"][..],
        ),
        (
            "actuator_motors",
            &["timestamp", "control[0]", "control[3]"][..],
        ),
        (
            "vehicle_status",
            &["timestamp", "arming_state", "nav_state"][..],
        ),
    ] {
        let t = topics
            .get(topic)
            .unwrap_or_else(|| panic!("no {topic} in {:?}", topics.keys()));
        let have: Vec<&str> = t["fields"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f.as_str().unwrap())
            .collect();
        for f in fields {
            assert!(have.contains(f), "{topic} lacks {f}: {have:?}");
        }
        assert!(t["samples"].as_u64().unwrap() > 0, "{topic} has no samples");
    }
    // 10 Hz over a flight of more than 8 s.
    assert!(
        topics["vehicle_local_position"]["samples"]
            .as_u64()
            .unwrap()
            > 80
    );
    let hover = s["hover_z"]
        .as_f64()
        .expect("the log shows a hover above 1.5 m");
    eprintln!(
        "pyulog: hover z {hover:.3} m, {} local positions, {} topics, {} params",
        topics["vehicle_local_position"]["samples"],
        topics.len(),
        s["params"]
    );
    assert!(
        (hover + 2.0).abs() < 0.1,
        "hover at z = {hover:.3} m, expected about -2 m"
    );
    // ARMED (2) during the flight and STANDBY (1) written at the disarm; AUTO.TAKEOFF (17) and
    // AUTO.LAND (18) among the nav states.
    assert_eq!(s["arming_states"], serde_json::json!([1, 2]));
    let nav: Vec<u64> = s["nav_states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert!(nav.contains(&17) && nav.contains(&18), "{nav:?}");
    assert!(s["params"].as_u64().unwrap() > 50, "parameters at arming");
    assert_eq!(s["info"]["sys_name"], "PX4");
    let strings: Vec<&str> = s["strings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        strings.iter().any(|m| m.contains("logging started")),
        "{strings:?}"
    );
    assert!(
        strings.iter().any(|m| m.contains("logging stopped")),
        "{strings:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pymavlink_ground_station_flies_downloads_the_log_and_pyulog_reads_the_hover() {
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim = tokio::spawn(async move {
        serve(
            &quad_x(),
            SitlConfig::default(),
            // Twice real time: pymavlink runs on the wall clock, the flight takes about 15 s.
            ServeOptions {
                speed: 2.0,
                ..ServeOptions::default()
            },
            |a| {
                let _ = addr_tx.send(a);
            },
            async {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let addr = addr_rx.await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pymavlink.ulg");
    let mut gcs = Peer::start(
        "ulog_pymavlink_download.py",
        &[&addr.port().to_string(), out.to_str().unwrap()],
    );
    for step in ["armed", "airborne", "disarmed", "entries", "downloaded"] {
        let ev = loop {
            let ev = gcs.next().await;
            assert_ne!(ev["event"], "error", "{ev}");
            if ev["event"] == step {
                break ev;
            }
        };
        if step == "entries" {
            assert_eq!(ev["num_logs"], 1, "one arm cycle, one log");
        }
        if step == "downloaded" {
            eprintln!("pymavlink download: {ev}");
        }
    }
    gcs.finish().await;
    let _ = stop_tx.send(());
    sim.await.unwrap().unwrap();
    check_flight_log(&pyulog_summary(&out));
}

async fn command(
    handle: &parcelgcs_actors::vehicle::VehicleHandle,
    cmd: MavCmd,
    p: [f32; 7],
) -> String {
    handle
        .command(CommandRequest {
            command: cmd,
            params: p,
            requested_by: "test".into(),
        })
        .await
        .unwrap()
        .result
}

#[test]
fn the_daemons_log_client_archives_the_flight_log_after_landing_and_pyulog_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    // Lockstep: the SITL pacer, the vehicle link and the client all on tokio's paused clock.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    let (path, events) = rt.block_on(async {
        let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let sim = tokio::spawn(async move {
            serve(
                &quad_x(),
                SitlConfig::default(),
                ServeOptions::default(),
                |a| {
                    let _ = addr_tx.send(a);
                },
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
        });
        let addr = addr_rx.await.unwrap();
        let bus = Bus::new(Clock::new(), BusCapacity::default());
        let mut states = bus.subscribe::<VehicleState>();
        let mut positions = bus.subscribe::<LocalPosition>();
        let mut events = bus.subscribe::<LogDownloadEvent>();
        let cfg = VehicleConfig::new(MavAddress::UdpOut(addr));
        let (link, handle) = VehicleLink::new(cfg.clone(), Vec::new());
        let link = Arc::new(link);
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
            let link = link.clone();
            async move { link.run(ctx).await }
        });
        states.recv().await.unwrap();

        // Before any flight the vehicle has no log.
        let client = LogClient::new(
            handle.clone(),
            bus.clone(),
            Target {
                system: 1,
                component: 1,
            },
        );
        assert!(client.list().await.unwrap().is_empty());

        // Arming waits for the estimator on the simulator's vision.
        let mut armed = false;
        for _ in 0..20 {
            if command(
                &handle,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .await
                == "accepted"
            {
                armed = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
        assert!(armed, "the vehicle never armed");
        let nan = f32::NAN;
        assert_eq!(
            command(
                &handle,
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, nan, 0.0, 0.0, 2.0]
            )
            .await,
            "accepted"
        );
        let t_hover = loop {
            let p = positions.recv().await.unwrap();
            if p.msg.z_m < -1.9 {
                break p.msg.time_boot_ms;
            }
        };
        loop {
            let p = positions.recv().await.unwrap();
            if p.msg.time_boot_ms > t_hover + 3000 {
                break;
            }
        }
        assert_eq!(
            command(&handle, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).await,
            "accepted"
        );
        loop {
            if !states.recv().await.unwrap().msg.armed {
                break;
            }
        }

        // The flight's link stops, then the after-flight download runs its own (as the demo).
        let _ = sup.shutdown(Duration::from_secs(2)).await;
        let (entry, path) = logdl::archive_after_flight(&bus, cfg, &logs, "flight_0001")
            .await
            .unwrap();
        assert_eq!(entry.num_logs, 1);
        assert_eq!(
            std::fs::metadata(&path).unwrap().len(),
            u64::from(entry.size)
        );
        let mut kinds = Vec::new();
        while let Some(e) = events.try_recv() {
            if e.msg.kind == "done" {
                eprintln!("logdl: {:?}", e.msg);
            }
            kinds.push(e.msg.kind);
        }
        let _ = stop_tx.send(());
        sim.await.unwrap().unwrap();
        (path, kinds)
    });
    assert_eq!(path, logs.join("flight_0001.ulg"));
    assert_eq!(events.first().map(String::as_str), Some("listed"));
    assert_eq!(events.last().map(String::as_str), Some("done"));
    check_flight_log(&pyulog_summary(&path));
}
