//! The paper's indoor arena, simulated: the SITL vehicle taking its vision from outside (ODOMETRY
//! over MAVLink, as PX4's EKF2 on external vision) and the Motive emulator ([`super::natnet`])
//! streaming that vehicle's ground truth over NatNet, each on its own UDP socket. A ground station
//! between them — the daemon's mocap actor and vehicle link — closes the loop exactly as in the
//! lab: Motive → NatNet → ground station → MAVLink ODOMETRY → the vehicle's estimator.
//!
//! It owns the wiring of the two emulated devices only: the vehicle's truth goes to the emulator
//! after every pacer step, and a watch channel shows the caller that truth and the vehicle's
//! TIMESYNC state (so a test can check what a ground station can only infer).
//!
//! Time: everything runs on tokio's clock (the SITL pacer, the emulator's exposure grid, the
//! daemon's clock). Faster-than-real-time runs pause tokio's clock (`start_paused`), which drives
//! every part together; a SITL `speed` other than 1 would split the vehicle's time from the
//! emulator's and is refused.
//!
//! Known limits: the emulator samples the truth of the last pacer step, so a pose is up to one
//! pacer tick (default 1 ms here) older than its exposure stamp says; one rigid body (the first of
//! the emulator's `bodies`).

use super::logic::{SitlConfig, VisionSource};
use super::natnet::{self, BodyPose, EmulatorConfig, EmulatorError};
use super::runner::{ServeOptions, SitlError, serve_observed};
use crate::Truth;
use parcelgcs_airframe::AssembledDrone;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::watch;

/// How the arena runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ArenaConfig {
    /// The vehicle; its vision is forced to [`VisionSource::External`].
    pub sitl: SitlConfig,
    /// The vehicle's socket and pacer; `speed` must be 1.
    pub serve: ServeOptions,
    /// Motive: rate, latency, noise, the rigid body streamed.
    pub motive: EmulatorConfig,
}

impl ArenaConfig {
    /// The paper's arena: Motive streams at the simulator's own mocap model's rate, latency and
    /// noise (`SimConfig::default().mocap`: 60 Hz, 50 ms, 0.5 mm and 0.002 rad), the vehicle's
    /// sensor noise stays on, and the pacer steps every millisecond (the physics rate, so the
    /// emulator's poses are at most 1 ms older than their exposure).
    pub fn paper() -> Self {
        let sitl = SitlConfig {
            vision: VisionSource::External,
            ..SitlConfig::default()
        };
        let model = crate::SimConfig::default().mocap.unwrap_or_default();
        let motive = EmulatorConfig {
            rate_hz: model.rate_hz,
            latency: Duration::from_secs_f64(model.latency_s),
            position_noise_m: model.position_noise_m,
            attitude_noise_rad: model.attitude_noise_rad,
            ..EmulatorConfig::default()
        };
        let serve = ServeOptions {
            tick: Duration::from_millis(1),
            ..ServeOptions::default()
        };
        Self {
            sitl,
            serve,
            motive,
        }
    }
}

/// What the arena shows its caller after every pacer step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArenaState {
    pub truth: Truth,
    /// The vehicle's TIMESYNC filter has converged (PX4 maps ODOMETRY stamps from then on).
    pub timesync_converged: bool,
    pub armed: bool,
}

/// The arena's sockets and its state, once both are bound.
#[derive(Debug, Clone)]
pub struct Arena {
    /// The vehicle's MAVLink socket (a ground station's `udpout:` target).
    pub vehicle: SocketAddr,
    /// Motive's command socket (NAT_CONNECT goes here).
    pub motive: SocketAddr,
    /// `None` until the vehicle's first pacer step.
    pub state: watch::Receiver<Option<ArenaState>>,
}

/// Why the arena stopped.
#[derive(Debug, thiserror::Error)]
pub enum ArenaError {
    #[error(transparent)]
    Vehicle(#[from] SitlError),
    #[error(transparent)]
    Motive(#[from] EmulatorError),
    #[error("the arena runs the vehicle at speed 1 (got {speed}); pause tokio's clock instead")]
    Speed { speed: f64 },
    #[error("the Motive emulator has no rigid body to stream")]
    NoBody,
}

/// Serves the vehicle and Motive until `shutdown` completes or one of them fails. `on_bound` is
/// told both addresses and given the state channel once both sockets are bound.
pub async fn serve(
    drone: &AssembledDrone,
    config: ArenaConfig,
    on_bound: impl FnOnce(Arena) + Send + 'static,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ArenaError> {
    if config.serve.speed != 1.0 {
        return Err(ArenaError::Speed {
            speed: config.serve.speed,
        });
    }
    let body_id = config
        .motive
        .bodies
        .first()
        .map(|(id, _)| *id)
        .ok_or(ArenaError::NoBody)?;
    let mut sitl = config.sitl;
    sitl.vision = VisionSource::External;
    let (state_tx, state_rx) = watch::channel(None::<ArenaState>);
    let motive_state = state_rx.clone();

    // The two callbacks fire as each socket binds; whichever comes second tells the caller.
    type Pending = (
        Option<SocketAddr>,
        Option<SocketAddr>,
        Option<Box<dyn FnOnce(Arena) + Send>>,
    );
    let bound: Arc<Mutex<Pending>> = Arc::new(Mutex::new((None, None, Some(Box::new(on_bound)))));
    let tell = {
        let state = state_rx.clone();
        move |bound: &Arc<Mutex<Pending>>,
              vehicle: Option<SocketAddr>,
              motive: Option<SocketAddr>| {
            let Ok(mut b) = bound.lock() else { return };
            b.0 = b.0.or(vehicle);
            b.1 = b.1.or(motive);
            if let (Some(vehicle), Some(motive)) = (b.0, b.1)
                && let Some(f) = b.2.take()
            {
                f(Arena {
                    vehicle,
                    motive,
                    state: state.clone(),
                });
            }
        }
    };
    let (b1, b2) = (bound.clone(), bound);
    let (t1, t2) = (tell.clone(), tell);

    let vehicle = serve_observed(
        drone,
        sitl,
        config.serve,
        move |a| t1(&b1, Some(a), None),
        move |v| {
            state_tx.send_replace(Some(ArenaState {
                truth: v.sim().truth(),
                timesync_converged: v.timesync_converged(),
                armed: v.sim().status().armed,
            }));
        },
        std::future::pending::<()>(),
    );
    let motive = natnet::serve(
        config.motive,
        move |_| {
            let pose = match *motive_state.borrow() {
                Some(s) => natnet::body_from_truth(body_id, &s.truth),
                // Before the vehicle's first step there is nothing to see: untracked.
                None => BodyPose {
                    id: body_id,
                    position_ned_m: Default::default(),
                    attitude: Default::default(),
                    tracked: false,
                },
            };
            vec![pose]
        },
        move |a| t2(&b2, None, Some(a)),
        std::future::pending::<()>(),
    );
    tokio::select! {
        r = vehicle => r.map_err(ArenaError::from),
        r = motive => r.map_err(ArenaError::from),
        _ = shutdown => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_arena_streams_the_sim_mocap_models_rate_latency_and_noise() {
        let c = ArenaConfig::paper();
        let model = crate::MocapConfig::default();
        assert_eq!(c.sitl.vision, VisionSource::External);
        assert_eq!(c.motive.rate_hz, model.rate_hz);
        assert_eq!(c.motive.latency, Duration::from_millis(50));
        assert_eq!(c.motive.position_noise_m, model.position_noise_m);
        assert_eq!(c.motive.attitude_noise_rad, model.attitude_noise_rad);
        assert_eq!(c.serve.speed, 1.0);
    }

    #[tokio::test]
    async fn a_scaled_vehicle_speed_is_refused() {
        let mut c = ArenaConfig::paper();
        c.serve.speed = 4.0;
        let r = serve(&crate::fixtures::box8(), c, |_| {}, async {}).await;
        assert!(
            matches!(r, Err(ArenaError::Speed { speed }) if speed == 4.0),
            "{r:?}"
        );
    }
}
