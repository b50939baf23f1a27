//! Which actors a config starts, and in which stage.

use anyhow::Context as _;
use parcelgcs_actors::battery::BatteryActor;
use parcelgcs_actors::configurator::{
    Configurator, ConfiguratorHandle, ConfiguratorSettings, Target, control,
};
use parcelgcs_actors::offboard::{OffboardActor, OffboardHandle, OffboardSettings};
use parcelgcs_actors::rtk::RtkRelay;
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::{VehicleHandle, VehicleLink};
use parcelgcs_actors::zenoh_bridge::{CommandTargets, ZenohBridge};
use parcelgcs_actors::{iox, mcap_log, mocap, rerun_log};
use parcelgcs_config::Config;

/// The MCAP and Rerun loggers and the iceoryx2 publisher, in the logger stage (stopped last, so
/// they record the shutdown of everything else and then finalize their files; local readers see
/// the vehicle's state to the end).
pub fn spawn_loggers(
    sup: &mut Supervisor,
    cfg: &Config,
    airframe: Option<&parcelgcs_airframe::AssembledDrone>,
) {
    let vehicle = cfg.daemon.vehicle_name.clone();
    if let Some(iox_cfg) = &cfg.iceoryx2 {
        let (iox_cfg, name) = (iox_cfg.clone(), vehicle.clone());
        sup.spawn(
            iox::NAME,
            Stage::Logger,
            Restart::Backoff,
            false,
            move |ctx| iox::run(ctx, iox_cfg.clone(), name.clone()),
        );
    }
    if cfg.mcap.enabled {
        let (mcap, name) = (cfg.mcap.clone(), vehicle.clone());
        sup.spawn("mcap", Stage::Logger, Restart::Backoff, false, move |ctx| {
            mcap_log::run(ctx, mcap.clone(), name.clone())
        });
    }
    if cfg.rerun.enabled {
        let (rerun, name, airframe) = (cfg.rerun.clone(), vehicle, airframe.cloned());
        sup.spawn(
            "rerun",
            Stage::Logger,
            Restart::Backoff,
            false,
            move |ctx| {
                rerun_log::run_with_airframe(ctx, rerun.clone(), name.clone(), airframe.clone())
            },
        );
    }
}

/// The vehicle link (with its GCS routes), in the link stage; restarted with backoff, critical
/// as configured. Returns the handle other actors send through.
pub fn spawn_vehicle(sup: &mut Supervisor, cfg: &Config) -> Option<VehicleHandle> {
    let v = cfg.vehicle.as_ref()?;
    let (link, handle) = VehicleLink::new(v.clone(), cfg.route.clone());
    let link = std::sync::Arc::new(link);
    sup.spawn(
        "vehicle",
        Stage::Link,
        Restart::Backoff,
        v.critical,
        move |ctx| {
            let link = link.clone();
            async move { link.run(ctx).await }
        },
    );
    Some(handle)
}

/// Inputs from outside: the mocap client (feeding ODOMETRY to the vehicle when there is one) and
/// the RTK correction relay (GPS_RTCM_DATA to the vehicle).
pub fn spawn_sources(sup: &mut Supervisor, cfg: &Config, vehicle: Option<&VehicleHandle>) {
    if let (Some(rtk), Some(v)) = (&cfg.rtk, vehicle) {
        let relay = std::sync::Arc::new(RtkRelay::new(rtk.clone(), std::sync::Arc::new(v.clone())));
        sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
            let relay = relay.clone();
            async move { relay.run(ctx).await }
        });
    } else if cfg.rtk.is_some() {
        tracing::warn!("[rtk] is configured but there is no [vehicle] to relay to: not started");
    }
    if let Some(m) = &cfg.mocap {
        let (sys, comp) = cfg
            .vehicle
            .as_ref()
            .map(|v| (v.target_system, v.target_component))
            .unwrap_or((1, 1));
        mocap::spawn(sup, m.clone(), vehicle.cloned(), sys, comp);
    }
}

/// Decisions: battery safety from the modules' power boards. Critical: its failures are
/// escalated (never silent); it restarts with backoff, its latched policy state kept.
pub fn spawn_control(
    sup: &mut Supervisor,
    cfg: &Config,
    vehicle: Option<&VehicleHandle>,
    backoff: Backoff,
) {
    if let Some(b) = &cfg.battery {
        let actor = std::sync::Arc::new(BatteryActor::new(b.clone(), vehicle.cloned(), backoff));
        sup.spawn(
            parcelgcs_actors::battery::NAME,
            Stage::Control,
            Restart::Backoff,
            true,
            move |ctx| {
                let actor = actor.clone();
                async move { actor.run(ctx).await }
            },
        );
    }
}

/// The configurator (plan, gains, files, verified parameter upload) and its local control
/// socket, when `[control]` is given, in the control stage. The socket is bound before anything
/// else runs, so a second daemon on the same path is refused at start. Returns the
/// configurator's handle for other front ends (the Zenoh bridge's queryables).
pub async fn spawn_configurator(
    sup: &mut Supervisor,
    cfg: &Config,
    vehicle: Option<&VehicleHandle>,
) -> anyhow::Result<Option<ConfiguratorHandle>> {
    let Some(c) = &cfg.control else {
        return Ok(None);
    };
    let mut settings = ConfiguratorSettings {
        output_dir: c.output_dir.clone(),
        ..ConfiguratorSettings::default()
    };
    if let Some(db) = &c.gains_db {
        settings.gains_db = db.clone();
    }
    if let Some(v) = &cfg.vehicle {
        settings.target = Target {
            system: v.target_system,
            component: v.target_component,
        };
    }
    settings.upload.timeout_ns = c.upload_timeout_ms.saturating_mul(1_000_000);
    settings.upload.retries = c.upload_retries;
    let path = c.socket_path(&cfg.daemon.vehicle_name);
    let listener = control::bind(&path)
        .await
        .with_context(|| format!("the [control] socket {}", path.display()))?;
    let (actor, handle) = Configurator::new(settings, vehicle.cloned());
    sup.spawn_once("configurator", Stage::Control, false, move |ctx| {
        actor.run(ctx)
    });
    let endpoint = handle.clone();
    sup.spawn_once("control", Stage::Control, false, move |ctx| async move {
        control::serve(listener, path, endpoint, ctx.cancel.clone()).await;
        Ok(())
    });
    Ok(Some(handle))
}

/// The offboard actor of the paper's Table 2 experiment, when `[offboard]` and `[vehicle]` are
/// given, in the control stage. It streams nothing until a start arrives (the Zenoh bridge's
/// `cmd/start_experiment`), then runs its pre-flight check and the flight; `cmd/abort`, a mocap
/// dropout, link loss or a battery safety event end it. Without a plan at hand the pre-flight
/// compares no parameters (the configurator verifies an upload read-back instead) and expects as
/// many modules as `[battery]` lists. It flies once: it is not restarted, so a second experiment
/// needs a daemon restart.
pub fn spawn_offboard(
    sup: &mut Supervisor,
    cfg: &Config,
    vehicle: Option<&VehicleHandle>,
) -> anyhow::Result<Option<OffboardHandle>> {
    let (Some(o), Some(vehicle)) = (&cfg.offboard, vehicle) else {
        return Ok(None);
    };
    let (mut settings, table2) = OffboardSettings::from_config(o);
    settings.modules_expected = cfg
        .battery
        .as_ref()
        .map_or(0, |b| u32::try_from(b.module.len()).unwrap_or(u32::MAX));
    let traj = parcelgcs_airframe::trajectory::Trajectory::new(table2)
        .context("the [offboard] trajectory")?;
    let (actor, handle) = OffboardActor::new(settings, traj, vehicle.clone());
    sup.spawn_once("offboard", Stage::Control, false, move |ctx| actor.run(ctx));
    Ok(Some(handle))
}

/// The Zenoh bridge for remote operators, in the logger stage (it stops after the vehicle link,
/// so operators see the shutdown); restarted with backoff while the router is unreachable. Its
/// commands go through the vehicle link and a mission client on it, its configuration requests
/// through the configurator (when `[control]` runs one). A Zenoh config file that
/// cannot be read refuses the start.
pub fn spawn_zenoh(
    sup: &mut Supervisor,
    cfg: &Config,
    vehicle: Option<&VehicleHandle>,
    configurator: Option<&parcelgcs_actors::configurator::ConfiguratorHandle>,
    offboard: Option<&OffboardHandle>,
) -> anyhow::Result<()> {
    let Some(z) = &cfg.zenoh else {
        return Ok(());
    };
    let mission = match (vehicle, &cfg.vehicle) {
        (Some(h), Some(v)) => Some(parcelgcs_actors::mission::MissionClient::new(
            h.clone(),
            sup.bus().clone(),
            parcelgcs_actors::mission::logic::Target {
                system: v.target_system,
                component: v.target_component,
            },
        )),
        _ => None,
    };
    let targets = CommandTargets {
        vehicle: vehicle.cloned(),
        mission,
        offboard: offboard.cloned(),
        configurator: configurator.cloned(),
    };
    let bridge = std::sync::Arc::new(ZenohBridge::from_config(
        z,
        &cfg.daemon.vehicle_name,
        targets,
    )?);
    sup.spawn(
        "zenoh",
        Stage::Logger,
        Restart::Backoff,
        false,
        move |ctx| {
            let bridge = bridge.clone();
            async move { bridge.run(ctx).await }
        },
    );
    Ok(())
}
