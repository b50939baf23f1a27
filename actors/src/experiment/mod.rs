//! The paper's indoor experiment (Table 2) as one call, from the ground station's side: what
//! `parcelgcs demo` and the end-to-end test both run, so the two cannot drift apart.
//!
//! [`fly`] starts, under the caller's supervisor and on its bus, the vehicle link, the mocap actor
//! (NatNet in, ODOMETRY stamped with the capture time out) and the offboard actor; waits for the
//! vehicle's heartbeat; uploads the parcel's parameters (the gains from the database, the
//! control-allocation geometry) with the configurator's verified PARAM upload; waits until the
//! vehicle's TIMESYNC filter can have converged; runs the pre-flight check (which compares the
//! vehicle's REAL32 parameters with the uploaded ones); flies Table 2; and returns what the analysis
//! needs. It knows only addresses: the same call flies a real PX4 in a real arena. Loggers, if
//! any, are the caller's (spawned on the same supervisor before the call).
//!
//! Why the wait for the vehicle's TIMESYNC: PX4 maps an ODOMETRY `time_usec` into its own clock
//! only once its filter has 500 samples (`CONVERGENCE_WINDOW` in PX4's `Timesync`); before that,
//! `sync_stamp` returns the arrival time, so the EKF fuses 50 ms old poses as if they were
//! current — the very delay the mocap path compensates. PX4 requests TIMESYNC at 10 Hz (the
//! TIMESYNC stream of its onboard and external-vision MAVLink modes), so the filter converges
//! about 50 s after the ground station starts answering. PX4 does not report its filter's state
//! over MAVLink; the ground station counts the vehicle's requests it answered while its own
//! round trip stayed under PX4's 10 ms sample cut (`MAX_RTT_SAMPLE`): once that count reaches
//! the window, those samples were usable and the filter has converged. A lagging bus subscriber
//! can only miss requests, never invent them, so that way the wait errs long; the one way it can
//! err short is under Known limits.
//!
//! Known limits: our round trip is sampled at the link's own TIMESYNC rate, so a single answer
//! that reaches the vehicle after PX4's 10 ms cut between two of our samples is still counted: on
//! a congested link the count can run a little ahead of the vehicle's filter (the demo prints the
//! simulator's own filter state beside the pre-flight, the end-to-end test asserts it); one
//! vehicle and one rigid body; parameters outside the database's hull are not
//! uploaded (the configurator's rule) and the experiment refuses to fly them; a vehicle whose
//! filter resets (a reboot) after the wait is not detected here (the pre-flight's estimator item
//! still compares its position with the mocap pose).

use std::time::Duration;

use parcelgcs_airframe::Plan;
use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_airframe::gains::{GainsDb, Interpolator, default_database_path};
use parcelgcs_airframe::trajectory::{Table2, Trajectory, TrajectoryError};
use parcelgcs_config::{MocapConfig, VehicleConfig};
use parcelgcs_protocols::mav::Framer;
use parcelgcs_protocols::mav::common::MavMessage;
use parcelgcs_protocols::mav::timesync::{CONVERGENCE_WINDOW, MAX_RTT_SAMPLE_NS};
use tokio::time::Instant;

use crate::analyze::{Flight, SetpointSample};
use crate::bus::{
    Attitude, Bus, Direction, LocalPosition, MavlinkFrame, MocapStatus, OffboardEvent,
    OffboardSetpoint, PreflightReport, PreflightStatus, Stamped, Subscriber, TimesyncEstimate,
    Topic, VehicleState,
};
use crate::configurator::{self, Gains, Target, UploadReport, UploadSettings};
use crate::offboard::{OffboardActor, OffboardSettings};
use crate::supervisor::{Restart, Stage, Supervisor};
use crate::vehicle::VehicleLink;

/// MAVLink's TIMESYNC message id.
const TIMESYNC_ID: u32 = 111;

/// What one experiment needs besides the bus and the supervisor.
#[derive(Debug, Clone)]
pub struct ExperimentSettings {
    pub vehicle: VehicleConfig,
    /// The mocap client, pointed at Motive, selecting this vehicle's rigid body.
    pub mocap: MocapConfig,
    /// The offboard actor's settings; its `expected_params` are replaced by `upload`'s list.
    pub offboard: OffboardSettings,
    pub table2: Table2,
    /// Parameters to upload before the flight (gains, geometry), checked again by the pre-flight.
    pub upload: Vec<(String, ParamValue)>,
    /// Vehicle TIMESYNC requests to answer before the pre-flight (PX4's window: 500).
    pub vehicle_timesync_samples: u32,
    /// Longest wait for the first heartbeat.
    pub heartbeat_timeout: Duration,
    /// Longest wait for the vehicle's TIMESYNC (the window at PX4's 10 Hz is 50 s).
    pub timesync_timeout: Duration,
    /// Longest wait between two phase events once flying, and for the mocap's first status.
    pub stall_timeout: Duration,
}

impl ExperimentSettings {
    /// PX4's window, the timeouts sized for it, no parameters to upload.
    pub fn new(
        vehicle: VehicleConfig,
        mocap: MocapConfig,
        offboard: OffboardSettings,
        table2: Table2,
    ) -> Self {
        Self {
            vehicle,
            mocap,
            offboard,
            table2,
            upload: Vec::new(),
            vehicle_timesync_samples: CONVERGENCE_WINDOW,
            heartbeat_timeout: Duration::from_secs(10),
            // Twice the window at PX4's 10 Hz.
            timesync_timeout: Duration::from_secs(100),
            // The longest Table 2 phase is the 40 s loop.
            stall_timeout: Duration::from_secs(60),
        }
    }
}

/// How far the experiment has come, for a progress display.
#[derive(Debug)]
pub enum Progress<'a> {
    /// The vehicle's first heartbeat.
    Heartbeat(&'a VehicleState),
    Uploaded(&'a UploadReport),
    /// Vehicle TIMESYNC requests answered so far (counted while our round trip was under PX4's
    /// 10 ms cut), of `needed`.
    Timesync {
        answered: u32,
        needed: u32,
        rtt_ms: f64,
    },
    Preflight(&'a PreflightReport),
    Phase(&'a OffboardEvent),
}

/// What an experiment measured.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Setpoints, PX4's local position and heading, from the start of the offboard run.
    pub flight: Flight,
    /// Every phase announced, in order.
    pub phases: Vec<String>,
    pub preflight: PreflightReport,
    /// `None` when there was nothing to upload.
    pub upload: Option<UploadReport>,
    /// Vehicle TIMESYNC requests answered before the pre-flight, and how long that took.
    pub timesync_answered: u32,
    pub timesync_wait: Duration,
}

/// Why an experiment did not fly to the end.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("the Table 2 trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    #[error("no heartbeat from the vehicle within {waited_s} s")]
    NoHeartbeat { waited_s: f64 },
    #[error("the vehicle link stopped during the parameter upload")]
    UploadLinkDown,
    #[error("parameter upload: {failed} of {total} not on the vehicle as sent ({detail})")]
    Upload {
        failed: usize,
        total: usize,
        detail: String,
    },
    #[error(
        "the vehicle's TIMESYNC: {answered} of {needed} requests answered in {waited_s} s \
         (round trip {rtt_ms:.1} ms, PX4 drops samples over 10 ms)"
    )]
    Timesync {
        answered: u32,
        needed: u32,
        waited_s: f64,
        rtt_ms: f64,
    },
    #[error("no mocap status within {waited_s} s (is Motive streaming the rigid body?)")]
    NoMocap { waited_s: f64 },
    #[error("the offboard actor is not running")]
    OffboardGone,
    #[error("pre-flight check failed, arming refused: {failed}")]
    Preflight {
        failed: String,
        report: PreflightReport,
    },
    #[error("the flight was aborted in phase {phase}: {detail}")]
    Aborted { phase: String, detail: String },
    #[error("no phase change for {waited_s} s (last phase {phase})")]
    Stalled { phase: String, waited_s: f64 },
    #[error("the bus closed")]
    BusClosed,
}

/// Gains for a planned drone from the shipped gains database (the configurator's lookup), and
/// the parameters a configuration uploads (the gains, then the control-allocation geometry).
#[derive(Debug, Clone)]
pub struct DatabaseGains {
    pub gains: Gains,
    pub params: Vec<(String, ParamValue)>,
    /// Stable tuned rows the interpolation used.
    pub rows: usize,
}

/// Why the database gave no gains.
#[derive(Debug, thiserror::Error)]
pub enum GainsError {
    #[error("gains database {path}: {reason}")]
    Database { path: String, reason: String },
    #[error("the database's gains must not fly: {0}")]
    Unfit(String),
}

/// Looks `plan` up in the shipped database (`airframe/data/gains.sqlite`). Gains outside the
/// database's hull are refused, as the configurator refuses to upload them.
pub fn database_gains(plan: &Plan) -> Result<DatabaseGains, GainsError> {
    let path = default_database_path();
    let db_err = |reason: String| GainsError::Database {
        path: path.display().to_string(),
        reason,
    };
    let db = GainsDb::open_read_only(&path).map_err(|e| db_err(e.to_string()))?;
    let rows = db.tuned().map_err(|e| db_err(e.to_string()))?;
    let ip = Interpolator::new(&rows).map_err(|e| db_err(e.to_string()))?;
    let gains = configurator::lookup(&ip, plan).map_err(|e| db_err(e.to_string()))?;
    if let Some(why) = gains.unfit() {
        return Err(GainsError::Unfit(why));
    }
    let params = configurator::vehicle_params(plan, &gains);
    Ok(DatabaseGains {
        gains,
        params,
        rows: ip.rows(),
    })
}

/// The next message of `rx` (a lag's losses are skipped and counted by the subscriber).
async fn next<T: Topic>(rx: &mut Subscriber<T>) -> Result<Stamped<T>, ExperimentError> {
    rx.recv().await.map_err(|_| ExperimentError::BusClosed)
}

/// A TIMESYNC request (tc1 = 0) from the vehicle, in a raw frame the link received.
fn is_vehicle_timesync_request(framer: &mut Framer, f: &MavlinkFrame) -> bool {
    if f.direction != Direction::In || f.link != "vehicle" || f.msg_id != TIMESYNC_ID {
        return false;
    }
    framer
        .decode_datagram(&f.bytes)
        .into_iter()
        .flatten()
        .any(|fr| matches!(fr.message, Some(MavMessage::TIMESYNC(t)) if t.tc1 == 0))
}

/// Flies one Table 2 experiment (see the module docs). The actors it starts stay under `sup`;
/// the caller shuts the supervisor down afterwards (which also finalizes its loggers).
pub async fn fly(
    bus: &Bus,
    sup: &mut Supervisor,
    settings: ExperimentSettings,
    mut progress: impl FnMut(Progress<'_>),
) -> Result<Outcome, ExperimentError> {
    let traj = Trajectory::new(settings.table2)?;
    // Subscribe before anything starts, so nothing that matters slips past.
    let mut states = bus.subscribe::<VehicleState>();
    let mut frames = bus.subscribe::<MavlinkFrame>();
    let mut sync = bus.subscribe::<TimesyncEstimate>();
    let mut mocap_status = bus.subscribe::<MocapStatus>();
    let mut events = bus.subscribe::<OffboardEvent>();
    let mut setpoints = bus.subscribe::<OffboardSetpoint>();
    let mut positions = bus.subscribe::<LocalPosition>();
    let mut attitudes = bus.subscribe::<Attitude>();

    let target = Target {
        system: settings.vehicle.target_system,
        component: settings.vehicle.target_component,
    };
    let (link, vehicle) = VehicleLink::new(settings.vehicle.clone(), Vec::new());
    let link = std::sync::Arc::new(link);
    let critical = settings.vehicle.critical;
    sup.spawn(
        "vehicle",
        Stage::Link,
        Restart::Backoff,
        critical,
        move |ctx| {
            let link = link.clone();
            async move { link.run(ctx).await }
        },
    );
    crate::mocap::spawn(
        sup,
        settings.mocap.clone(),
        Some(vehicle.clone()),
        target.system,
        target.component,
    );
    let mut offboard_settings = settings.offboard.clone();
    // The pre-flight compares floats, so it re-checks the REAL32 parameters; an INT32 one
    // travels byte-wise in PARAM_VALUE's float field (PX4's PARAM_ENCODE_BYTEWISE), where a float
    // comparison means nothing, and is verified by the upload's type-aware read-back instead.
    offboard_settings.expected_params = settings
        .upload
        .iter()
        .filter_map(|(n, v)| match v {
            ParamValue::Real(x) => Some((n.clone(), *x)),
            ParamValue::Int(_) => None,
        })
        .collect();
    let (actor, offboard) = OffboardActor::new(offboard_settings, traj, vehicle.clone());
    sup.spawn_once("offboard", Stage::Control, false, move |ctx| actor.run(ctx));

    // 1. The vehicle is there.
    let first = tokio::time::timeout(settings.heartbeat_timeout, next(&mut states))
        .await
        .map_err(|_| ExperimentError::NoHeartbeat {
            waited_s: settings.heartbeat_timeout.as_secs_f64(),
        })??;
    progress(Progress::Heartbeat(&first.msg));

    // 2. The parcel's parameters, verified one by one.
    let upload = if settings.upload.is_empty() {
        None
    } else {
        let report = configurator::upload_params(
            &vehicle,
            bus,
            target,
            &settings.upload,
            UploadSettings::default(),
        )
        .await
        .map_err(|_| ExperimentError::UploadLinkDown)?;
        progress(Progress::Uploaded(&report));
        if !report.all_ok() {
            let bad: Vec<String> = report
                .params
                .iter()
                .filter(|p| p.status != configurator::ParamStatus::Ok)
                .map(|p| format!("{} {}: {}", p.name, p.status.name(), p.detail))
                .collect();
            return Err(ExperimentError::Upload {
                failed: bad.len(),
                total: report.params.len(),
                detail: bad.join("; "),
            });
        }
        Some(report)
    };

    // 3. The vehicle's TIMESYNC filter has had its window of usable samples.
    let needed = settings.vehicle_timesync_samples;
    let started = Instant::now();
    let deadline = started + settings.timesync_timeout;
    let mut framer = Framer::new(None);
    let mut answered = 0u32;
    let mut rtt_ns: Option<u64> = None;
    while answered < needed {
        tokio::select! {
            _ = tokio::time::sleep_until(deadline) => {
                return Err(ExperimentError::Timesync {
                    answered,
                    needed,
                    waited_s: settings.timesync_timeout.as_secs_f64(),
                    rtt_ms: rtt_ns.map_or(f64::NAN, |r| r as f64 * 1e-6),
                });
            }
            f = next(&mut frames) => {
                let f = f?;
                let usable = rtt_ns.is_some_and(|r| r < MAX_RTT_SAMPLE_NS);
                if usable && is_vehicle_timesync_request(&mut framer, &f.msg) {
                    answered += 1;
                    if answered.is_multiple_of(50) || answered == needed {
                        progress(Progress::Timesync {
                            answered,
                            needed,
                            rtt_ms: rtt_ns.map_or(f64::NAN, |r| r as f64 * 1e-6),
                        });
                    }
                }
            }
            s = next(&mut sync) => rtt_ns = Some(s?.msg.rtt_ns),
        }
    }
    let timesync_wait = started.elapsed();

    // 4. Mocap reports its rate (once a second) before the pre-flight judges it.
    tokio::time::timeout(settings.stall_timeout, next(&mut mocap_status))
        .await
        .map_err(|_| ExperimentError::NoMocap {
            waited_s: settings.stall_timeout.as_secs_f64(),
        })??;

    // 5. The pre-flight check; the experiment starts only if it passes.
    let preflight = offboard
        .start()
        .await
        .map_err(|_| ExperimentError::OffboardGone)?;
    progress(Progress::Preflight(&preflight));
    if !preflight.passed {
        let failed = preflight
            .items
            .iter()
            .filter(|i| {
                matches!(
                    i.status,
                    PreflightStatus::Fail | PreflightStatus::Unavailable
                )
            })
            .map(|i| format!("{}: {}", i.name, i.detail))
            .collect::<Vec<_>>()
            .join("; ");
        return Err(ExperimentError::Preflight {
            failed,
            report: preflight,
        });
    }

    // 6. Table 2, recorded as the analysis reads it.
    let mut flight = Flight::default();
    let mut phases = Vec::new();
    let t = |ns: u64| ns as f64 * 1e-9;
    let mut stall = Instant::now() + settings.stall_timeout;
    loop {
        tokio::select! {
            _ = tokio::time::sleep_until(stall) => {
                return Err(ExperimentError::Stalled {
                    phase: phases.last().cloned().unwrap_or_default(),
                    waited_s: settings.stall_timeout.as_secs_f64(),
                });
            }
            e = next(&mut events) => {
                let e = e?;
                progress(Progress::Phase(&e.msg));
                phases.push(e.msg.phase.clone());
                stall = Instant::now() + settings.stall_timeout;
                if e.msg.phase == "aborted" {
                    let phase = phases.iter().rev().nth(1).cloned().unwrap_or_default();
                    return Err(ExperimentError::Aborted { phase, detail: e.msg.detail });
                }
                if e.msg.phase == "done" {
                    break;
                }
            }
            s = next(&mut setpoints) => {
                let s = s?;
                flight.setpoints.push(SetpointSample {
                    t_s: t(s.stamp_ns),
                    phase: s.msg.phase,
                    position_ned_m: s.msg.position_ned_m,
                    yaw_rad: s.msg.yaw_rad,
                });
            }
            p = next(&mut positions) => {
                let p = p?;
                flight.positions.push((
                    t(p.stamp_ns),
                    [f64::from(p.msg.x_m), f64::from(p.msg.y_m), f64::from(p.msg.z_m)],
                ));
            }
            a = next(&mut attitudes) => {
                let a = a?;
                flight.yaws.push((t(a.stamp_ns), f64::from(a.msg.yaw_rad)));
            }
        }
    }
    // Table 2 ends on the ground in AUTO.LAND; wait (briefly) for the disarm.
    let _ = tokio::time::timeout(Duration::from_secs(10), async {
        while let Ok(s) = next(&mut states).await {
            if !s.msg.armed {
                break;
            }
        }
    })
    .await;
    Ok(Outcome {
        flight,
        phases,
        preflight,
        upload,
        timesync_answered: answered,
        timesync_wait,
    })
}

#[cfg(test)]
mod tests;
