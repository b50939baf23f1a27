//! `parcelgcs demo`: the paper's indoor experiment (Table 2) on the built-in simulator, in one
//! command. Plans the platform (Table 1's A by default, or any parcel), looks its gains up in the
//! shipped gains database, starts the simulated arena (`sim::sitl::arena`: the SITL vehicle on
//! external vision and the Motive emulator streaming its truth over NatNet with 50 ms latency and
//! the simulator's noise), and runs the daemon's side in process — bus, supervisor, MCAP and Rerun
//! loggers, and `actors::experiment::fly` (vehicle link, mocap actor, verified parameter upload,
//! the wait for the vehicle's TIMESYNC, pre-flight check, offboard actor). Prints the gains and
//! their confidence, the upload, the pre-flight report, each phase, and the RMSE table with where
//! the recordings are.
//!
//! It runs in real time, about two minutes: the MCAP and Rerun writers run on blocking threads,
//! which tokio's paused clock cannot drive, and the demo shows the flight as it happens. Of that,
//! about 50 s is the wait for the vehicle's TIMESYNC filter: PX4 maps our ODOMETRY stamps only
//! after 500 samples of its 10 Hz requests (before that it stamps poses at arrival, 50 ms late),
//! and the demo says so while it waits. The end-to-end test flies the same call in lockstep time.
//!
//! Known limits: no CAN battery emulator runs, so the pre-flight's battery item is skipped by
//! name (and reported as skipped); a parcel outside the gains database's hull is refused (tune it
//! with `parcelgcs tune` first).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context as _, bail};
use parcelgcs_actors::analyze::{Source, Window};
use parcelgcs_actors::configurator::ParamStatus;
use parcelgcs_actors::experiment::{self, ExperimentSettings, Progress};
use parcelgcs_actors::offboard::OffboardSettings;
use parcelgcs_actors::supervisor::{Backoff, Supervisor};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::{PlanSettings, plan};
use parcelgcs_config::{Config, MavAddress, MocapConfig, MocapMode, OffboardConfig, VehicleConfig};
use parcelgcs_sim::sitl::arena::{self, ArenaConfig};

use crate::parcel::{ParcelArgs, TablePlatform};

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// The parcel: Table 1's platform A without any option.
    #[command(flatten)]
    pub parcel: ParcelArgs,
    /// Where the recordings, report and plots go.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
}

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let mut parcel = args.parcel.clone();
    let measured = [
        parcel.length_m,
        parcel.width_m,
        parcel.height_m,
        parcel.mass_kg,
    ];
    if parcel.platform.is_none() && measured.iter().all(Option::is_none) {
        parcel.platform = Some(TablePlatform::A);
    }
    let name = match parcel.platform {
        Some(p) if measured.iter().all(Option::is_none) => format!("platform {p:?}"),
        _ => "the given parcel".to_string(),
    };
    let planned = plan(
        &parcel.parcel()?,
        &parcel.catalog()?,
        &PlanSettings::default(),
    )
    .context("plan the drone")?;
    let gains = experiment::database_gains(&planned).context("gains from the database")?;
    let g = &gains.gains;
    println!(
        "parcelgcs demo: {name}, {} modules, {:.3} kg",
        planned.modules(),
        planned.drone().mass_kg
    );
    println!(
        "gains from the database ({} tuned rows, {} rule), confidence {:.2}:",
        gains.rows,
        g.rule,
        g.confidence.unwrap_or(f64::NAN)
    );
    for (axis, a) in [("roll", &g.roll), ("pitch", &g.pitch)] {
        println!(
            "  {axis:<6} P {:.4}  I {:.4}  D {:.5}  (Ku {:.4}, Tu {:.4} s)",
            a.p, a.i, a.d, a.ku, a.tu_s
        );
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("create {}", args.out.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("start the async runtime")?;
    let mcap_dir = args.out.join("mcap");
    let rerun_dir = args.out.join("rerun");
    let drone = planned.drone();
    rt.block_on(fly(drone, gains.params, &mcap_dir, &rerun_dir))?;
    let files = newest_mcap(&mcap_dir)?;
    println!("\nRMSE against the setpoint over the Lissajous loop (aligned at its start):");
    let json = args.out.join("report.json");
    let plots = args.out.join("plots");
    crate::analyze::analyze_files(
        std::slice::from_ref(&files),
        Source::Vehicle,
        Window::Loop,
        Some(&json),
        Some(&plots),
    )?;
    println!("mcap: {}", files.display());
    println!("rerun: {}", rerun_dir.display());
    Ok(())
}

/// The MCAP file this run wrote (the newest in the folder).
fn newest_mcap(dir: &Path) -> anyhow::Result<PathBuf> {
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    for e in std::fs::read_dir(dir).with_context(|| format!("read {}", dir.display()))? {
        let e = e?;
        let p = e.path();
        if p.extension().is_some_and(|x| x == "mcap") {
            let t = e.metadata()?.modified()?;
            if best.as_ref().is_none_or(|(b, _)| t > *b) {
                best = Some((t, p));
            }
        }
    }
    best.map(|(_, p)| p).context("no mcap file was written")
}

fn print_progress(p: Progress<'_>) {
    match p {
        Progress::Heartbeat(s) => println!(
            "vehicle: heartbeat from system {} ({})",
            s.system_id, s.mode
        ),
        Progress::Uploaded(r) => {
            println!(
                "parameters uploaded and read back: {} of {} ok",
                r.count(ParamStatus::Ok),
                r.params.len()
            );
            println!(
                "waiting for the vehicle's TIMESYNC window: PX4 maps our ODOMETRY stamps only after \
                 500 samples of its 10 Hz requests (about 50 s); before that it would stamp the \
                 50 ms old poses at arrival"
            );
        }
        Progress::Timesync {
            answered,
            needed,
            rtt_ms,
        } => println!("  TIMESYNC {answered:>3}/{needed} answered (round trip {rtt_ms:.2} ms)"),
        Progress::Preflight(r) => {
            println!("pre-flight check:");
            for i in &r.items {
                println!(
                    "  {:<10} {:<12} {}",
                    i.name,
                    format!("{:?}", i.status).to_lowercase(),
                    i.detail
                );
            }
        }
        Progress::Phase(e) => println!("  t = {:5.1} s  {}  {}", e.t_s, e.phase, e.detail),
    }
}

/// The vehicle's ULog of this flight, downloaded over MAVLink's log protocol and archived beside
/// the MCAP as `<out>/logs/<mcap name>.ulg`; a failure is reported, not fatal (the flight is
/// recorded already).
async fn archive_flight_log(bus: &Bus, vehicle: std::net::SocketAddr, mcap_dir: &Path) {
    let name = newest_mcap(mcap_dir)
        .ok()
        .and_then(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "flight".into());
    let dir = mcap_dir.parent().unwrap_or(mcap_dir).join("logs");
    let cfg = VehicleConfig::new(MavAddress::UdpOut(vehicle));
    match parcelgcs_actors::logdl::archive_after_flight(bus, cfg, &dir, &name).await {
        Ok((entry, path)) => println!(
            "ulog: {} (the vehicle's log {}, {} bytes)",
            path.display(),
            entry.id,
            entry.size
        ),
        Err(e) => eprintln!("parcelgcs demo: the vehicle's flight log was not archived: {e}"),
    }
}

/// The demo's mocap dropout time, ms (see where it is used).
const DEMO_DROPOUT_MS: u64 = 250;

async fn fly(
    drone: parcelgcs_airframe::AssembledDrone,
    upload: Vec<(String, parcelgcs_airframe::export::px4::ParamValue)>,
    mcap_dir: &Path,
    rerun_dir: &Path,
) -> anyhow::Result<()> {
    // The simulated arena on loopback, ports the OS picks.
    let (arena_tx, arena_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let arena_drone = drone.clone();
    let sim = tokio::spawn(async move {
        arena::serve(
            &arena_drone,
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
    let arena = arena_rx
        .await
        .context("the simulated arena did not start")?;
    println!(
        "arena: vehicle on udp {} (vision from ODOMETRY), Motive on udp {} (60 Hz, 50 ms latency)",
        arena.vehicle, arena.motive
    );

    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut cfg = Config::default();
    cfg.mcap.enabled = true;
    cfg.mcap.dir = mcap_dir.to_path_buf();
    // One file for the whole flight.
    cfg.mcap.max_file_duration_s = 3600;
    cfg.mcap.max_file_size_mb = 4096;
    cfg.rerun.enabled = true;
    cfg.rerun.dir = rerun_dir.to_path_buf();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    crate::wiring::spawn_loggers(&mut sup, &cfg, Some(&drone));

    // The `[offboard]` defaults (the paper's Table 2); no CAN battery emulator runs here.
    let (offboard, table2) = OffboardSettings::from_config(&OffboardConfig {
        preflight_skip: vec!["batteries".into()],
        ..OffboardConfig::default()
    });
    let mocap = MocapConfig {
        rigid_body: "parcel".into(),
        server: "127.0.0.1".into(),
        command_port: arena.motive.port(),
        mode: MocapMode::Unicast,
        // Here Motive is the simulator's emulator, in this process beside the vehicle simulation
        // and the daemon's actors: a scheduling stall on a busy machine delays its frames, which
        // a real camera system's would not be. The daemon's default (3 frames, 50 ms) would
        // abort the flight on such a stall, so the demo allows 250 ms; the dropout path itself is
        // tested at the default in the test suite.
        dropout_ms: DEMO_DROPOUT_MS,
        ..MocapConfig::default()
    };
    let mut settings = ExperimentSettings::new(
        VehicleConfig::new(MavAddress::UdpOut(arena.vehicle)),
        mocap,
        offboard,
        table2,
    );
    settings.upload = upload;
    // The ground station infers the vehicle's TIMESYNC state from the requests it answered; the
    // simulator can show the truth, printed beside the pre-flight report.
    let state = arena.state.clone();
    let outcome = experiment::fly(&bus, &mut sup, settings, |p| {
        if let Progress::Preflight(_) = p {
            let converged = state.borrow().is_some_and(|s| s.timesync_converged);
            println!(
                "vehicle's own TIMESYNC filter (the simulator's state): {}",
                if converged {
                    "converged, ODOMETRY stamps mapped"
                } else {
                    "NOT converged yet, ODOMETRY stamped at arrival"
                }
            );
        }
        print_progress(p);
    })
    .await;

    let shutdown = sup.shutdown(Duration::from_secs(10)).await;
    if !shutdown.stragglers.is_empty() {
        eprintln!(
            "parcelgcs demo: actors past the shutdown deadline: {:?}",
            shutdown.stragglers
        );
    }
    // The vehicle's own flight log, fetched after landing as the paper retrieved its logs.
    archive_flight_log(&bus, arena.vehicle, mcap_dir).await;
    let _ = stop_tx.send(());
    match sim.await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => eprintln!("parcelgcs demo: the arena stopped with: {e}"),
        Err(e) => eprintln!("parcelgcs demo: the arena task failed: {e}"),
    }
    match outcome {
        Ok(o) => {
            println!(
                "flown: {} phases, {} setpoints, {} positions; TIMESYNC waited {:.1} s",
                o.phases.len(),
                o.flight.setpoints.len(),
                o.flight.positions.len(),
                o.timesync_wait.as_secs_f64()
            );
            Ok(())
        }
        Err(e) => bail!("the experiment did not fly: {e}"),
    }
}
