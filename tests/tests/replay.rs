//! A real flight into Rerun twice: platform A flies the paper's Table 2 in the simulated arena
//! (`actors::experiment::fly`, as `parcelgcs demo` does, in lockstep with tokio's clock paused,
//! see tests/tests/offboard.rs); the daemon's MCAP and Rerun writers (`McapSink`, `RerunSink`)
//! record the flight's bus; then the MCAP file is replayed into a second `.rrd`
//! (`rerun_log::replay`, what `parcelgcs replay` runs). Both recordings pass `rerun rrd verify`
//! (its words checked, since it exits 0 on nothing), rerun-sdk's dataframe API reads every
//! LOCAL_POSITION_NED of the flight back from both at its bus stamp, and the replay draws what
//! the live recording drew (transforms, paths, the planned drone, flight-time timeline).
//!
//! The writers are fed from the firehose recorded during the flight, in bus order, with the same
//! `Sink::handle` calls the loggers' writer threads make: the loggers themselves run their
//! writers under `spawn_blocking`, and tokio's paused clock does not advance while a blocking
//! task runs, which would stall the lockstep flight.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use std::sync::Arc;

use parcelgcs_actors::bus::{AnyMessage, LocalPosition};
use parcelgcs_actors::experiment::{self, ExperimentSettings};
use parcelgcs_actors::mcap_log::pipe::Sink;
use parcelgcs_actors::mcap_log::{FileSettings, McapSink, WriterCounters, create_new_file};
use parcelgcs_actors::offboard::OffboardSettings;
use parcelgcs_actors::rerun_log::{RerunSink, replay};
use parcelgcs_actors::supervisor::{Backoff, Supervisor};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::sections::McapConfig;
use parcelgcs_config::{MavAddress, MocapConfig, MocapMode, OffboardConfig, VehicleConfig};
use parcelgcs_sim::sitl::arena::{self, ArenaConfig};
use parcelgcs_tests::{python, root};
use serde_json::Value;

fn files_in(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut f: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    f.sort();
    f
}

/// `rerun rrd verify`: success and its "verified" sentence.
fn verify(path: &Path) {
    let out = Command::new(root().join(".venv/bin/rerun"))
        .args(["rrd", "verify"])
        .arg(path)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success() && text.contains("1 file verified without error"),
        "rerun rrd verify {}: {text}",
        path.display()
    );
}

/// The vehicle's positions through rerun-sdk's dataframe API (actors/src/rerun_log/positions_df.py).
fn positions_df(path: &Path) -> Value {
    let out = Command::new(python())
        .arg(root().join("actors/src/rerun_log/positions_df.py"))
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "positions_df.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The recording as rerun-sdk reads it (actors/src/rerun_log/check_rrd.py).
fn read_back(path: &Path) -> Value {
    let out = Command::new(python())
        .arg(root().join("actors/src/rerun_log/check_rrd.py"))
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_rrd.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_flown_table_2_replayed_from_its_mcap_gives_the_live_recordings_positions() {
    let dir = tempfile::tempdir().unwrap();
    let (mcap_dir, rerun_dir) = (dir.path().join("mcap"), dir.path().join("rerun"));
    let catalog = Catalog::default_catalog().unwrap();
    let planned = plan(&Platform::A.parcel(), &catalog, &PlanSettings::default()).unwrap();
    let gains = experiment::database_gains(&planned).unwrap();
    let drone = planned.drone();

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    let (positions, messages, clock, start_stamp) = rt.block_on(async {
        let (arena_tx, arena_rx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let sim_drone = drone.clone();
        let sim = tokio::spawn(async move {
            arena::serve(
                &sim_drone,
                ArenaConfig::paper(),
                move |a| {
                    let _ = arena_tx.send(a);
                },
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
        });
        let arena = arena_rx.await.unwrap();
        let bus = Bus::new(Clock::new(), BusCapacity::default());
        // Every position the flight puts on the bus, collected as it goes (a topic keeps 1024).
        let mut seen = bus.subscribe::<LocalPosition>();
        let (done_tx, mut done_rx) = tokio::sync::oneshot::channel::<()>();
        let clock = *bus.clock();
        let collector = tokio::spawn(async move {
            let mut out = Vec::new();
            loop {
                tokio::select! {
                    biased;
                    m = seen.recv() => match m {
                        Ok(m) => out.push((clock.wall_ns(m.stamp_ns), [m.msg.x_m, m.msg.y_m, m.msg.z_m])),
                        Err(_) => break,
                    },
                    _ = &mut done_rx => break,
                }
            }
            while let Some(m) = seen.try_recv() {
                out.push((clock.wall_ns(m.stamp_ns), [m.msg.x_m, m.msg.y_m, m.msg.z_m]));
            }
            assert_eq!(seen.lagged(), 0, "the test saw every position");
            out
        });
        // The whole bus of the flight, for the writers afterwards.
        let mut firehose = bus.subscribe_all();
        let (fire_tx, mut fire_rx) = tokio::sync::oneshot::channel::<()>();
        let recorder = tokio::spawn(async move {
            let mut out: Vec<AnyMessage> = Vec::new();
            loop {
                tokio::select! {
                    biased;
                    m = firehose.recv() => match m {
                        Ok(m) => out.push(m),
                        Err(_) => break,
                    },
                    _ = &mut fire_rx => break,
                }
            }
            while let Some(m) = firehose.try_recv() {
                out.push(m);
            }
            assert_eq!(firehose.lagged(), 0, "the recorder saw every message");
            out
        });
        let start_stamp = clock.now();
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        let (offboard, table2) = OffboardSettings::from_config(&OffboardConfig {
            preflight_skip: vec!["batteries".into()],
            ..OffboardConfig::default()
        });
        let mocap = MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: arena.motive.port(),
            mode: MocapMode::Unicast,
            ..MocapConfig::default()
        };
        let mut settings = ExperimentSettings::new(
            VehicleConfig::new(MavAddress::UdpOut(arena.vehicle)),
            mocap,
            offboard,
            table2,
        );
        settings.upload = gains.params.clone();
        experiment::fly(&bus, &mut sup, settings, |_| {})
            .await
            .expect("the flight");
        let report = sup.shutdown(Duration::from_secs(10)).await;
        assert!(report.stragglers.is_empty(), "{:?}", report.stragglers);
        let _ = stop_tx.send(());
        sim.await.unwrap().unwrap();
        let _ = done_tx.send(());
        let _ = fire_tx.send(());
        (collector.await.unwrap(), recorder.await.unwrap(), clock, start_stamp)
    });
    // The daemon's two writers over the flight's bus, as its loggers' threads drive them.
    std::fs::create_dir_all(&mcap_dir).unwrap();
    std::fs::create_dir_all(&rerun_dir).unwrap();
    let run_start = clock.wall_ns(start_stamp);
    let mcap_cfg = McapConfig {
        dir: mcap_dir.clone(),
        ..McapConfig::default()
    };
    let counters = Arc::new(WriterCounters::default());
    let mut mcap = McapSink::new(
        FileSettings::new(&mcap_cfg, "parcel_a", run_start),
        create_new_file(),
        clock,
        counters.clone(),
        start_stamp,
    );
    let rerun_counters = Arc::new(WriterCounters::default());
    let mut rerun = RerunSink::create(
        &rerun_dir.join("parcel_a.rrd"),
        None,
        "parcel_a",
        run_start,
        clock,
        rerun_counters.clone(),
    )
    .unwrap();
    rerun.log_airframe(&drone);
    for m in messages {
        mcap.handle(m.clone());
        rerun.handle(m);
    }
    mcap.finish();
    rerun.finish();
    for c in [&counters, &rerun_counters] {
        assert_eq!(c.errors.load(std::sync::atomic::Ordering::Relaxed), 0);
    }
    assert!(
        positions.len() > 1000,
        "a Table 2 flight streams thousands of positions, got {}",
        positions.len()
    );

    let live = files_in(&rerun_dir, "rrd");
    assert_eq!(live.len(), 1, "{live:?}");
    let mcaps = files_in(&mcap_dir, "mcap");
    assert_eq!(mcaps.len(), 1, "{mcaps:?}");
    let replayed = dir.path().join("replayed.rrd");
    let counts = replay::replay_files(
        &mcaps,
        &replay::ReplayOptions {
            rrd: Some(replayed.clone()),
            airframe: Some(drone),
            recording_name: "parcel_a (replay)".into(),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        (counts.files, counts.truncated, counts.errors),
        (1, 0, 0),
        "{counts:?}"
    );

    verify(&live[0]);
    verify(&replayed);
    // rerun-sdk's dataframe API reads every position of the flight, at its bus stamp, from both.
    // In lockstep several messages share a stamp; the reader orders rows by (time, value), so
    // the expectation is put in that order too. Values are compared as the f32 they were logged
    // as (serde_json's default float parsing can be one f64 ulp off Python's printing).
    let mut want: Vec<(u64, [f32; 3])> = positions.clone();
    want.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.partial_cmp(&b.1).unwrap()));
    let want_times: Vec<u64> = want.iter().map(|(t, _)| *t).collect();
    for rrd in [&live[0], &replayed] {
        let df = positions_df(rrd);
        let got: Vec<[f32; 3]> = df["/world/position"]["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                let c: Vec<f32> = v
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect();
                [c[0], c[1], c[2]]
            })
            .collect();
        assert_eq!(got.len(), want.len(), "{}: every position", rrd.display());
        let first_diff = got.iter().zip(&want).position(|(g, w)| *g != w.1);
        assert_eq!(
            first_diff,
            None,
            "{}: the positions are the bus's",
            rrd.display()
        );
        assert_eq!(
            df["/world/position"]["capture_time"],
            serde_json::json!(want_times)
        );
    }
    let live = read_back(&live[0]);
    let again = read_back(&replayed);
    let vehicle = &live["entities"]["/world/vehicle/parcel"];
    assert_eq!(
        vehicle["static"],
        serde_json::json!([true]),
        "the planned parcel"
    );

    // The positions rerun-sdk reads from the live recording are the bus's, at their stamps.
    let e = &live["entities"]["/world/position"];
    let points = e["points"].as_array().unwrap();
    let times = e["capture_time"].as_array().unwrap();
    assert_eq!(points.len(), positions.len());
    for (i, ((t, p), (got_p, got_t))) in positions.iter().zip(points.iter().zip(times)).enumerate()
    {
        let got: Vec<f32> = got_p
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(got, p.to_vec(), "position {i}");
        assert_eq!(got_t.as_u64(), Some(*t), "capture time of position {i}");
    }
    let flight = e["flight_time"].as_array().unwrap();
    assert!(
        flight.iter().filter(|f| !f.is_null()).count() > positions.len() / 2,
        "most of the flight is on the flight_time timeline"
    );
    // The replay: the same positions, times, transforms, paths and drone.
    for path in [
        "/world/position",
        "/world/vehicle",
        "/world/trajectory",
        "/world/setpoint_path",
        "/world/vehicle/parcel",
        "/world/vehicle/modules",
        "/offboard/event",
    ] {
        assert_eq!(
            again["entities"][path], live["entities"][path],
            "{path}: the replay draws what the live logger drew"
        );
    }
}
