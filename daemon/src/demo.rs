//! `parcelgcs demo`: the paper's indoor experiment (Table 2) on the built-in simulator, in one
//! command. Plans the platform, starts the simulated vehicle on loopback, runs the daemon's
//! actors in-process (bus, supervisor, vehicle link, MCAP and Rerun loggers, the offboard
//! actor), runs the pre-flight check, flies Table 2, and prints the RMSE table and where the
//! recordings are.
//!
//! Known limits (said in the output too): gains are PX4's defaults (the gains database is not
//! wired here yet); the simulated vehicle's estimator uses its own internal vision source, so the
//! Motive emulator and the mocap actor are not in the loop and the pre-flight items that need
//! them (mocap, estimator vs mocap), the battery item (no CAN emulator) and the parameter item
//! (no planned parameter list) are skipped by name, reported as skipped; the flight runs in
//! real time (about 65 s), since the offboard stream runs on the wall clock.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context as _, bail};
use parcelgcs_actors::analyze::{Source, Window};
use parcelgcs_actors::bus::{OffboardEvent, VehicleState};
use parcelgcs_actors::offboard::{OffboardActor, OffboardSettings};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::trajectory::Trajectory;
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::{Config, MavAddress, OffboardConfig, VehicleConfig};
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// One of the paper's Table 1 platforms.
    #[arg(long, value_parser = ["A", "B", "C", "D"], default_value = "A")]
    pub platform: String,
    /// Where the recordings, report and plots go.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
}

pub fn run(args: &DemoArgs) -> anyhow::Result<()> {
    let platform = match args.platform.as_str() {
        "A" => Platform::A,
        "B" => Platform::B,
        "C" => Platform::C,
        _ => Platform::D,
    };
    let catalog = Catalog::default_catalog().context("default module catalog")?;
    let drone = plan(&platform.parcel(), &catalog, &PlanSettings::default())
        .context("plan the platform")?
        .drone();
    println!(
        "parcelgcs demo: platform {} ({} rotors), PX4 default gains (gains database not wired in the demo)",
        args.platform,
        drone.rotors.len()
    );
    std::fs::create_dir_all(&args.out).with_context(|| format!("create {}", args.out.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("start the async runtime")?;
    let mcap_dir = args.out.join("mcap");
    let rerun_dir = args.out.join("rerun");
    rt.block_on(fly(drone, &mcap_dir, &rerun_dir))?;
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

async fn fly(
    drone: parcelgcs_airframe::AssembledDrone,
    mcap_dir: &Path,
    rerun_dir: &Path,
) -> anyhow::Result<()> {
    // The simulated vehicle on loopback, port 0; it answers whoever speaks first.
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim = tokio::spawn(async move {
        serve(
            &drone,
            SitlConfig::default(),
            ServeOptions::default(),
            |local| {
                let _ = addr_tx.send(local);
            },
            async {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let sim_addr = addr_rx
        .await
        .context("the simulated vehicle did not start")?;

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
    crate::wiring::spawn_loggers(&mut sup, &cfg);
    let (link, vehicle) =
        VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(sim_addr)), Vec::new());
    let link = Arc::new(link);
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });

    // The `[offboard]` defaults (the paper's Table 2); the items whose sources the demo does
    // not run are skipped by name and reported as skipped.
    let offboard_cfg = OffboardConfig {
        preflight_skip: ["mocap", "estimator", "batteries", "params"]
            .map(String::from)
            .to_vec(),
        ..OffboardConfig::default()
    };
    let (settings, table2) = OffboardSettings::from_config(&offboard_cfg);
    let traj = Trajectory::new(table2).context("the Table 2 trajectory")?;
    let (actor, offboard) = OffboardActor::new(settings, traj, vehicle);
    let mut slot = Some(actor);
    let mut events = bus.subscribe::<OffboardEvent>();
    let mut states = bus.subscribe::<VehicleState>();
    sup.spawn(
        "offboard",
        Stage::Control,
        Restart::Never,
        false,
        move |ctx| {
            let actor = slot.take();
            async move {
                match actor {
                    Some(a) => a.run(ctx).await,
                    None => Ok(()),
                }
            }
        },
    );

    // Wait for the vehicle's heartbeat before the pre-flight check.
    tokio::time::timeout(Duration::from_secs(10), states.recv())
        .await
        .context("no heartbeat from the simulated vehicle within 10 s")?
        .map_err(|_| anyhow::anyhow!("bus closed"))?;
    let report = offboard.start().await.context("start the offboard actor")?;
    println!("pre-flight check:");
    for i in &report.items {
        println!(
            "  {:<10} {:<12} {}",
            i.name,
            format!("{:?}", i.status).to_lowercase(),
            i.detail
        );
    }
    if !report.passed {
        bail!("pre-flight check failed: arming refused");
    }
    let outcome = loop {
        let ev = tokio::time::timeout(Duration::from_secs(120), events.recv())
            .await
            .context("the flight stalled")?
            .map_err(|_| anyhow::anyhow!("bus closed"))?;
        println!(
            "  t = {:5.1} s  {}  {}",
            ev.msg.t_s, ev.msg.phase, ev.msg.detail
        );
        if ev.msg.phase == "done" || ev.msg.phase == "aborted" {
            break ev.msg;
        }
    };
    // Let AUTO.LAND finish and disarm (it is already on the ground at the end of Table 2).
    let _ = tokio::time::timeout(Duration::from_secs(10), async {
        while let Ok(s) = states.recv().await {
            if !s.msg.armed {
                break;
            }
        }
    })
    .await;
    drop(offboard);
    let shutdown = sup.shutdown(Duration::from_secs(10)).await;
    if !shutdown.stragglers.is_empty() {
        eprintln!(
            "parcelgcs demo: actors past the shutdown deadline: {:?}",
            shutdown.stragglers
        );
    }
    let _ = stop_tx.send(());
    let _ = sim.await;
    if outcome.phase == "aborted" {
        bail!("the flight was aborted: {}", outcome.detail);
    }
    Ok(())
}
