//! Which actors a config starts, and in which stage.

use parcelgcs_actors::supervisor::{Restart, Stage, Supervisor};
use parcelgcs_actors::{mcap_log, rerun_log};
use parcelgcs_config::Config;

/// The MCAP and Rerun loggers, in the logger stage (stopped last, so they record the shutdown
/// of everything else and then finalize their files).
pub fn spawn_loggers(sup: &mut Supervisor, cfg: &Config) {
    let vehicle = cfg.daemon.vehicle_name.clone();
    if cfg.mcap.enabled {
        let (mcap, name) = (cfg.mcap.clone(), vehicle.clone());
        sup.spawn("mcap", Stage::Logger, Restart::Backoff, false, move |ctx| {
            mcap_log::run(ctx, mcap.clone(), name.clone())
        });
    }
    if cfg.rerun.enabled {
        let (rerun, name) = (cfg.rerun.clone(), vehicle);
        sup.spawn(
            "rerun",
            Stage::Logger,
            Restart::Backoff,
            false,
            move |ctx| rerun_log::run(ctx, rerun.clone(), name.clone()),
        );
    }
}
