//! `parcelgcs run`: build the bus and the supervisor, start what the config enables, wait for a
//! signal, shut down in order.

use std::path::Path;
use std::time::Duration;

use anyhow::Context as _;
use parcelgcs_actors::log_layer::BusLogLayer;
use parcelgcs_actors::supervisor::{Backoff, Supervisor};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use tokio::signal::unix::{SignalKind, signal};
use tracing::{error, info, warn};

pub fn run(config: &Path, log_layer: BusLogLayer) -> anyhow::Result<()> {
    let cfg = parcelgcs_config::load(config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("parcelgcs")
        .build()
        .context("start the async runtime")?;
    rt.block_on(run_async(cfg, log_layer))
}

async fn run_async(cfg: parcelgcs_config::Config, log_layer: BusLogLayer) -> anyhow::Result<()> {
    let clock = Clock::new();
    let bus = Bus::new(
        clock,
        BusCapacity {
            per_topic: 1024,
            firehose: cfg.mcap.queue_depth.max(1024),
        },
    );
    log_layer.attach(bus.clone());
    let s = &cfg.supervisor;
    let backoff = Backoff {
        initial: Duration::from_millis(s.restart_initial_backoff_ms),
        max: Duration::from_millis(s.restart_max_backoff_ms),
        multiplier: s.restart_backoff_multiplier,
        reset_after: Duration::from_millis(s.restart_reset_after_ms),
    };
    let mut sup = Supervisor::new(bus.clone(), backoff);
    let mut escalations = sup.escalations().context("escalation channel")?;

    // No plan at hand: the Rerun recording shows the vehicle's pose without its parcel drawn.
    crate::wiring::spawn_loggers(&mut sup, &cfg, None);
    let vehicle = crate::wiring::spawn_vehicle(&mut sup, &cfg);
    crate::wiring::spawn_sources(&mut sup, &cfg, vehicle.as_ref());
    crate::wiring::spawn_control(&mut sup, &cfg, vehicle.as_ref(), backoff);
    // Also asked by the Zenoh bridge's config/* queryables.
    let configurator = crate::wiring::spawn_configurator(&mut sup, &cfg, vehicle.as_ref()).await?;
    // Started by the Zenoh bridge's cmd/start_experiment.
    let offboard = crate::wiring::spawn_offboard(&mut sup, &cfg, vehicle.as_ref())?;
    crate::wiring::spawn_zenoh(
        &mut sup,
        &cfg,
        vehicle.as_ref(),
        configurator.as_ref(),
        offboard.as_ref(),
    )?;
    info!(vehicle = %cfg.daemon.vehicle_name, "parcelgcs running");

    let mut sigint = signal(SignalKind::interrupt()).context("install SIGINT handler")?;
    let mut sigterm = signal(SignalKind::terminate()).context("install SIGTERM handler")?;
    // The battery watch's own failure commands its safe action once per run, not per restart.
    let mut battery_failed_safe = false;
    loop {
        tokio::select! {
            _ = sigint.recv() => {
                info!("SIGINT: shutting down");
                break;
            }
            _ = sigterm.recv() => {
                info!("SIGTERM: shutting down");
                break;
            }
            Some(e) = escalations.recv() => {
                error!(actor = e.actor, error = %e.error, fatal = e.fatal, "critical actor failed");
                if let (Some(b), true, false) = (
                    &cfg.battery,
                    e.actor == parcelgcs_actors::battery::NAME,
                    battery_failed_safe,
                ) {
                    battery_failed_safe = true;
                    let (bus, vehicle, b, error) =
                        (bus.clone(), vehicle.clone(), b.clone(), e.error.clone());
                    // Off the select: the ACK wait must not hold up signals or other escalations.
                    tokio::spawn(async move {
                        let answer =
                            parcelgcs_actors::battery::fail_safe(&bus, vehicle.as_ref(), &b, &error)
                                .await;
                        warn!(action = b.on_actor_failure.name(), answer = ?answer,
                            "battery watch failed: safe action sent");
                    });
                }
                // A critical actor that restarts keeps the daemon up; only a final failure
                // ends the run.
                if e.fatal {
                    break;
                }
            }
        }
    }
    // A second Ctrl-C during the ordered shutdown exits at once.
    tokio::spawn(async move {
        if sigint.recv().await.is_some() {
            eprintln!("parcelgcs: second SIGINT, exiting now");
            std::process::exit(130);
        }
    });
    let deadline = Duration::from_millis(cfg.daemon.shutdown_deadline_ms);
    let report = sup.shutdown(deadline).await;
    if !report.stragglers.is_empty() {
        warn!(stragglers = ?report.stragglers, "shutdown deadline passed");
    }
    info!("parcelgcs stopped");
    Ok(())
}
