//! The Rerun logger actor: the bus of every run into a Rerun recording, an `.rrd` file per run
//! under `[rerun] dir` (`<vehicle>-<UTC date-time>.rrd`) and, when `connect_url` is set, live to
//! a viewer over gRPC (the daemon only ever connects out; it never serves, so nothing listens on
//! a public address).
//!
//! What goes where. Timelines: `capture_time` (the wall time of each bus stamp; for a mocap
//! pose its capture time) and `flight_time` (time since the vehicle armed, while it is armed).
//! - `world`: static NED view coordinates (x north, y east, z down: Rerun's `FRD`).
//! - `world/vehicle`: a `Transform3D` from the latest LOCAL_POSITION_NED and ATTITUDE, the
//!   rotation a quaternion built from roll, pitch and yaw ([`pose::quaternion_from_euler`]).
//!   Under it, static, the planned drone when one is given ([`run_with_airframe`]):
//!   `parcel` (`Boxes3D`), `modules` (hub points labelled `M<n> CW|CCW`) and `propellers`
//!   (disc rims), coloured by spin as in the paper's Fig. 10 ([`airframe`]).
//! - `world/position`: the vehicle position as a point; `world/trajectory`: the flown path as a
//!   line strip; `world/setpoint` and `world/setpoint_path`: the streamed setpoint and its path;
//!   `world/mocap`: mocap poses at their capture time.
//! - `/battery/module/<motor>/<field>`: each module's battery figures as `Scalars`.
//! - events (link up/down, STATUSTEXT, supervisor events, command outcomes, daemon log lines,
//!   safety, mission, offboard phase, RTK and mocap dropout events, the pre-flight report): a
//!   `TextLog` at the topic's path with a level.
//! - everything else (telemetry, setpoints, counters): each numeric or boolean field of the
//!   message's JSON as `Scalars` at `<topic>/<field>`.
//! - raw MAVLink frames are left to the MCAP log (bytes are no use in a plot).
//!
//! Every message is drawn from its topic and its JSON as the MCAP log holds it ([`record`]), so
//! [`replay`] of an MCAP file draws the same recording through the same code.
//!
//! Rerun's SDK calls can block (the gRPC sink applies back-pressure), so they run on the
//! logger's blocking thread behind the same bounded, dropping queue as the MCAP logger
//! ([`crate::mcap_log::pipe`]). At shutdown the recording is flushed (at most
//! [`FLUSH_TIMEOUT`], for a viewer that went away) and the file sink finalized.
//!
//! Known limits: Rerun's file sink writes on its own thread and reports write errors only to its
//! own log and through a failed flush, so an I/O error is counted once, at the next flush.

pub mod airframe;
pub mod pose;
pub mod record;
pub mod replay;
mod sink;

use std::future::Future;
use std::sync::Arc;

use parcelgcs_airframe::AssembledDrone;
use parcelgcs_config::sections::RerunConfig;

use crate::mcap_log::{WriterCounters, naming, pipe};
use crate::supervisor::{ActorCtx, ActorResult};
pub use sink::{FLIGHT_TIMELINE, RerunSink, SinkOptions, TIMELINE, paths};

/// The logger's name in [`crate::bus::LoggerStats`] and the log.
pub const LOGGER: &str = "rerun";
/// The application id of every recording.
pub const APPLICATION_ID: &str = "parcelgcs";
/// How long the final flush waits for a live viewer before giving up on it.
pub const FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// The recording's file: `<dir>/<vehicle>-<UTC date-time>.rrd`, or with `-1`, `-2`, ... before
/// the extension when a run of the same second left one already (a quick restart).
pub fn rrd_path(
    cfg: &RerunConfig,
    vehicle_name: &str,
    run_start_wall_ns: u64,
) -> std::path::PathBuf {
    let stem = format!(
        "{}-{}",
        naming::sanitize(vehicle_name),
        naming::utc_basic(run_start_wall_ns)
    );
    let mut path = cfg.dir.join(format!("{stem}.rrd"));
    let mut n = 1;
    while path.exists() && n < 1000 {
        path = cfg.dir.join(format!("{stem}-{n}.rrd"));
        n += 1;
    }
    path
}

/// Runs the Rerun logger until `ctx.cancel`, then drains what is queued and finalizes the
/// recording.
///
/// The bus subscription is taken when `run` is called, before the returned future first runs.
/// Fails when the folder or the file cannot be created or `connect_url` is not a Rerun proxy
/// URL; an unreachable viewer is not an error (Rerun keeps trying to connect).
pub fn run(
    ctx: ActorCtx,
    cfg: RerunConfig,
    vehicle_name: String,
) -> impl Future<Output = ActorResult> + Send + 'static {
    run_with_airframe(ctx, cfg, vehicle_name, None)
}

/// [`run`], with the planned drone drawn on the vehicle (parcel, modules, spin colours).
pub fn run_with_airframe(
    ctx: ActorCtx,
    cfg: RerunConfig,
    vehicle_name: String,
    airframe: Option<AssembledDrone>,
) -> impl Future<Output = ActorResult> + Send + 'static {
    let sub = ctx.bus.subscribe_all();
    let clock = *ctx.bus.clock();
    // The run starts at the call, with the subscription: every logged message is stamped after it.
    let start_stamp = clock.now();
    async move {
        tokio::fs::create_dir_all(&cfg.dir)
            .await
            .map_err(|e| format!("cannot create rerun folder {}: {e}", cfg.dir.display()))?;
        let counters = Arc::new(WriterCounters::default());
        // Creating the stream spawns Rerun's threads and creates the file: off the async path.
        let sink = {
            let counters = counters.clone();
            let url = cfg.connect_url.clone();
            let cfg = cfg.clone();
            tokio::task::spawn_blocking(move || {
                let start = clock.wall_ns(start_stamp);
                let path = rrd_path(&cfg, &vehicle_name, start);
                let sink = RerunSink::create(
                    &path,
                    url.as_deref(),
                    &vehicle_name,
                    start,
                    clock,
                    counters,
                )?;
                if let Some(drone) = &airframe {
                    sink.log_airframe(drone);
                }
                Ok::<_, crate::supervisor::ActorError>(sink)
            })
            .await
            .map_err(|e| format!("rerun logger start failed: {e}"))??
        };
        pipe::run_pipe(ctx, sub, LOGGER, cfg.queue_depth, counters, move || sink).await
    }
}

#[cfg(test)]
mod tests;
