//! The soak: one hour of simulated flight in the arena — the SITL vehicle on external vision,
//! the Motive emulator at the paper's 60 Hz with 50 ms latency, the daemon's vehicle link, mocap
//! actor, offboard actor streaming setpoints at 50 Hz, and the MCAP logger recording every bus
//! message to a temporary folder — all in this one process, on tokio's paused clock (lockstep:
//! simulated time advances whenever every part waits, so the run costs CPU time, not wall time).
//! The flight is Table 2 with its loop stretched so that the whole flight lasts the soak.
//!
//! Measured every sample period (a simulated minute in the full run): this process's resident
//! set (`VmRSS` of `/proc/self/status`: vehicle, emulator and daemon side together), the mocap
//! poses and setpoints published, the ODOMETRY and SET_POSITION_TARGET_LOCAL_NED frames the link
//! sent, the logger's written/dropped counters and bytes, and the lag counters of the bench's
//! own bus subscriptions. The MCAP logger runs on a second runtime on the wall clock (its writer
//! is a long `spawn_blocking` task, which keeps tokio from auto-advancing a paused clock); the
//! bus stamps its messages in simulated time all the same. Judged at the end:
//! - RSS flat: growth after the warm-up (the first 10 % of the flight) ≤ 1 MiB;
//! - no drops on the control path: every setpoint published went out as a frame, every pose as
//!   ODOMETRY, the logger dropped nothing, and no bench subscription lagged;
//! - log volume as expected: the logger's bytes per simulated second in the two halves of the
//!   flight after the warm-up within ±10 % of their mean (a steady flight writes at a steady
//!   rate), and the files on disk hold what the logger reported.
//!
//!     cargo bench -p parcelgcs-tests --bench soak -- --bench
//!
//! runs the full hour; without `--bench` (`cargo test --benches`) a two-minute flight checks
//! the rig and the drop criteria (RSS is printed, not judged: two minutes are mostly warm-up).
//! The time factor printed is simulated seconds per wall second, as the machine gave it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::time::{Duration, Instant};

use parcelgcs_actors::bus::{
    Direction, LoggerStats, MavlinkFrame, MocapPose, MocapStatus, OffboardEvent, OffboardSetpoint,
    Subscriber, Topic, VehicleState,
};
use parcelgcs_actors::mcap_log;
use parcelgcs_actors::offboard::{OffboardActor, OffboardSettings};
use parcelgcs_actors::supervisor::{ActorCtx, Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_airframe::trajectory::Trajectory;
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::{
    MavAddress, McapConfig, MocapConfig, MocapMode, OffboardConfig, VehicleConfig,
};
use parcelgcs_sim::sitl::arena::{self, ArenaConfig};

/// MAVLink message ids (common.xml).
const SET_POSITION_TARGET_LOCAL_NED_ID: u32 = 84;
const ODOMETRY_ID: u32 = 331;
/// The bound on RSS growth after warm-up.
const RSS_GROWTH_MAX_KB: i64 = 1024;

fn rss_kb() -> i64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

async fn next<T: Topic>(sub: &mut Subscriber<T>) -> parcelgcs_actors::bus::Stamped<T> {
    sub.recv().await.unwrap()
}

#[derive(Debug, Clone, Default)]
struct Row {
    sim_s: f64,
    wall_s: f64,
    rss_kb: i64,
    poses: u64,
    odometry: u64,
    setpoints: u64,
    setpoint_frames: u64,
    logged: u64,
    log_dropped: u64,
    log_bytes: u64,
    lagged: u64,
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let flight_s: f64 = if full { 3600.0 } else { 120.0 };
    let sample = Duration::from_secs(if full { 60 } else { 10 });
    let logs = tempfile::tempdir().unwrap();
    let dir = logs.path().to_path_buf();

    let log_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let log_rt_handle = log_rt.handle().clone();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    let wall = Instant::now();
    let rows = rt.block_on(async move {
        let log_rt = log_rt_handle;
        let catalog = Catalog::default_catalog().unwrap();
        let plan = plan(&Platform::A.parcel(), &catalog, &PlanSettings::default()).unwrap();
        let drone = plan.drone();
        let (arena_tx, arena_rx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let sim = tokio::spawn(async move {
            arena::serve(
                &drone,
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
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        let mut states = bus.subscribe::<VehicleState>();
        let mut status = bus.subscribe::<MocapStatus>();
        let mut events = bus.subscribe::<OffboardEvent>();
        let mut poses = bus.subscribe::<MocapPose>();
        let mut setpoints = bus.subscribe::<OffboardSetpoint>();
        let mut frames = bus.subscribe::<MavlinkFrame>();
        let mut logger = bus.subscribe::<LoggerStats>();

        let mcap = McapConfig {
            dir: dir.clone(),
            ..McapConfig::default()
        };
        // The logger runs on its own runtime on the wall clock: its writer is a long
        // `spawn_blocking` task, and tokio does not auto-advance a paused clock while one runs.
        // Its bus subscription is taken here, so it sees everything from the start.
        let cancel = tokio_util::sync::CancellationToken::new();
        let ctx = ActorCtx {
            name: "mcap",
            bus: bus.clone(),
            cancel: cancel.clone(),
            restarts: 0,
        };
        let log_task = log_rt.spawn(mcap_log::run(ctx, mcap, "soak".into()));
        let vehicle_cfg = VehicleConfig::new(MavAddress::UdpOut(arena.vehicle));
        let (link, vehicle) = VehicleLink::new(vehicle_cfg, Vec::new());
        let link = std::sync::Arc::new(link);
        sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
            let link = link.clone();
            async move { link.run(ctx).await }
        });
        let mocap = MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: arena.motive.port(),
            mode: MocapMode::Unicast,
            ..MocapConfig::default()
        };
        parcelgcs_actors::mocap::spawn(&mut sup, mocap, Some(vehicle.clone()), 1, 1);
        // Table 2 stretched to the soak: the loop takes what the other phases leave.
        let cfg = OffboardConfig {
            preflight_skip: vec!["batteries".into(), "params".into()],
            lissajous_s: flight_s - 20.0,
            ..OffboardConfig::default()
        };
        let (settings, table2) = OffboardSettings::from_config(&cfg);
        let traj = Trajectory::new(table2).unwrap();
        let (actor, offboard) = OffboardActor::new(settings, traj, vehicle.clone());
        sup.spawn_once("offboard", Stage::Control, false, move |ctx| actor.run(ctx));
        next(&mut states).await;
        eprintln!("soak: heartbeat");
        // The vehicle runs in this process, so its memory is in the RSS measured here. PX4's
        // logger would buffer an hour's ULog in it (the sim keeps logs in memory), so logging
        // is switched off on the vehicle as an operator would, SDLOG_MODE -1 over PARAM_SET,
        // and what is measured is the daemon's side.
        let sdlog = parcelgcs_actors::configurator::upload_params(
            &vehicle,
            &bus,
            parcelgcs_actors::configurator::Target {
                system: 1,
                component: 1,
            },
            &[("SDLOG_MODE".into(), ParamValue::Int(-1))],
            parcelgcs_actors::configurator::UploadSettings::default(),
        )
        .await
        .unwrap();
        assert!(sdlog.all_ok(), "SDLOG_MODE: {sdlog:?}");
        next(&mut status).await;
        eprintln!("soak: mocap status");
        // The estimator settles on the mocap before the pre-flight compares the two.
        tokio::time::sleep(Duration::from_secs(5)).await;
        eprintln!("soak: pre-flight");
        let report = offboard.start().await.unwrap();
        assert!(report.passed, "pre-flight: {report:?}");

        // Counted from the start of the stream: what queued up during the start-up is not.
        while poses.try_recv().is_some() {}
        while setpoints.try_recv().is_some() {}
        while frames.try_recv().is_some() {}
        while events.try_recv().is_some() {}
        let lag0 = poses.lagged() + setpoints.lagged() + frames.lagged() + events.lagged()
            + logger.lagged();
        let mut rows = Vec::new();
        let mut row = Row::default();
        let started = Instant::now();
        let t0 = tokio::time::Instant::now();
        let mut tick = tokio::time::interval_at(t0 + sample, sample);
        let mut done = false;
        while !done {
            tokio::select! {
                _ = tick.tick() => {
                    row.sim_s = t0.elapsed().as_secs_f64();
                    row.wall_s = started.elapsed().as_secs_f64();
                    row.rss_kb = rss_kb();
                    row.lagged = poses.lagged() + setpoints.lagged() + frames.lagged()
                        + events.lagged() + logger.lagged() - lag0;
                    eprintln!("soak: {:.0} s simulated, {:.1} s wall, RSS {} kB", row.sim_s, row.wall_s, row.rss_kb);
                    rows.push(row.clone());
                }
                e = next(&mut events) => {
                    assert_ne!(e.msg.phase, "aborted", "{:?}", e.msg);
                    done = e.msg.phase == "done";
                }
                _ = next(&mut poses) => row.poses += 1,
                _ = next(&mut setpoints) => row.setpoints += 1,
                f = next(&mut frames) => {
                    if f.msg.direction == Direction::Out {
                        match f.msg.msg_id {
                            SET_POSITION_TARGET_LOCAL_NED_ID => row.setpoint_frames += 1,
                            ODOMETRY_ID => row.odometry += 1,
                            _ => {}
                        }
                    }
                }
                l = next(&mut logger) => {
                    row.logged = l.msg.written;
                    row.log_dropped = l.msg.dropped;
                    row.log_bytes = l.msg.bytes;
                }
            }
        }
        let _ = sup.shutdown(Duration::from_secs(10)).await;
        cancel.cancel();
        log_task.await.unwrap().unwrap();
        let _ = stop_tx.send(());
        sim.await.unwrap().unwrap();
        rows
    });
    let wall_s = wall.elapsed().as_secs_f64();
    let on_disk: u64 = std::fs::read_dir(logs.path())
        .unwrap()
        .filter_map(|e| e.ok()?.metadata().ok())
        .map(|m| m.len())
        .sum();

    println!(
        "| sim s | wall s | RSS kB | poses | ODOMETRY out | setpoints | SET_POSITION_TARGET out | logged | log dropped | log MB | lagged |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {:.0} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {:.2} | {} |",
            r.sim_s,
            r.wall_s,
            r.rss_kb,
            r.poses,
            r.odometry,
            r.setpoints,
            r.setpoint_frames,
            r.logged,
            r.log_dropped,
            r.log_bytes as f64 / 1e6,
            r.lagged
        );
    }
    let last = rows.last().unwrap().clone();
    let warm = rows.len() / 10;
    let after: Vec<&Row> = rows.iter().skip(warm.max(1)).collect();
    let rss_growth = after.last().unwrap().rss_kb - after.first().unwrap().rss_kb;
    let rss_max_growth = after.iter().map(|r| r.rss_kb).max().unwrap() - after[0].rss_kb;
    // The logger reports once a wall second, so per-sample volumes jitter; compare the two
    // halves of the flight after the warm-up instead, bytes per simulated second.
    let mid = after.len() / 2;
    let rate = |a: &Row, b: &Row| (b.log_bytes - a.log_bytes) as f64 / (b.sim_s - a.sim_s);
    let first_half = rate(after[0], after[mid]);
    let second_half = rate(after[mid], after[after.len() - 1]);
    let mean = (first_half + second_half) / 2.0;
    let spread = (first_half - second_half).abs() / mean / 2.0;
    let sim_s = last.sim_s;
    println!();
    println!(
        "flight {flight_s:.0} s simulated in {wall_s:.1} s wall: time factor {:.1}x",
        sim_s / last.wall_s
    );
    println!(
        "RSS after warm-up ({:.0} s): {} kB -> {} kB, growth {rss_growth} kB (peak +{rss_max_growth} kB)",
        after[0].sim_s,
        after[0].rss_kb,
        after.last().unwrap().rss_kb
    );
    println!(
        "rates: mocap {:.1} Hz, setpoints {:.1} Hz; log {:.1} kB per simulated s (halves ±{:.1} %), {:.1} MB on disk",
        last.poses as f64 / sim_s,
        last.setpoints as f64 / sim_s,
        mean / 1e3,
        spread * 100.0,
        on_disk as f64 / 1e6
    );
    let mut failed = Vec::new();
    // The counters are sampled mid-stream: a frame can trail its bus message by one tick.
    if last.setpoints.abs_diff(last.setpoint_frames) > 1 {
        failed.push("setpoints published != SET_POSITION_TARGET sent");
    }
    if last.poses.abs_diff(last.odometry) > 1 {
        failed.push("poses published != ODOMETRY sent");
    }
    if last.log_dropped != 0 {
        failed.push("the logger dropped messages");
    }
    if last.lagged != 0 {
        failed.push("a bench subscription lagged");
    }
    if full {
        if rss_max_growth > RSS_GROWTH_MAX_KB {
            failed.push("RSS grew more than 1 MiB after warm-up");
        }
        if spread > 0.10 {
            failed.push("log volume of the two halves differs by more than 10 %");
        }
        if on_disk < last.log_bytes {
            failed.push("the files on disk hold less than the logger reported");
        }
    }
    if failed.is_empty() {
        println!("soak: PASS");
    } else {
        println!("soak: FAIL: {}", failed.join("; "));
        std::process::exit(1);
    }
}
