//! The iceoryx2 publisher actor: the vehicle's pose, state and batteries as zero-copy
//! shared-memory samples for processes on the same machine (a planner, a display), with
//! microsecond latency and no serialization.
//!
//! Services (publish-subscribe, iceoryx2's `ipc` service type), `<prefix>` being
//! `[iceoryx2] service_prefix` (default `parcelgcs`) and `<vehicle>` `[daemon] vehicle_name`:
//!
//! | service | sample ([`samples`]) | from the bus topic | when |
//! | --- | --- | --- | --- |
//! | `<prefix>/<vehicle>/pose` | [`PoseSample`] (96 B) | `/mocap/pose` | every mocap pose |
//! | `<prefix>/<vehicle>/state` | [`VehicleStateSample`] (56 B) | `/vehicle/state` | every heartbeat |
//! | `<prefix>/<vehicle>/battery` | [`BatterySample`] (56 B) | `/battery/module` | every module report |
//!
//! Each service is created (or opened, after a restart) with the history, subscriber buffer and
//! subscriber count of `[iceoryx2]`, safe overflow on (a full subscriber queue loses its oldest
//! sample, the daemon never waits) and at most [`MAX_PUBLISHERS`] publishers. A sample is
//! loaned from shared memory, written in place and sent: the payload is never copied between
//! processes. A reader opens the service with the same type name, size and alignment
//! ([`samples::POSE_TYPE_NAME`], ...); `tests/python/iox_subscriber.py` is one in Python.
//!
//! iceoryx2's ports are blocking and not `Send` (the `ipc` service type), so they live on one
//! blocking thread that owns the node; the async side moves bus messages to it through a
//! bounded queue and drops (and counts) what does not fit, so a stalled thread can never slow
//! the bus. Counters are published as [`LoggerStats`] named [`NAME`] once a second.
//!
//! iceoryx2 logs to the console on its own: its level is set from `IOX2_LOG_LEVEL` (default
//! [`DEFAULT_LOG_LEVEL`], errors only) when the actor starts. Its state lives under `/tmp/iceoryx2` and
//! `/dev/shm/iox2_*`, owned by the user that created it; a daemon that was killed leaves its
//! node there, which iceoryx2 cleans up when the next node starts.
//!
//! Known limits: one vehicle per daemon, so one publisher per service; a reader of another user
//! needs the shared memory's permissions (iceoryx2's default is the creating user's).

pub mod samples;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use parcelgcs_config::Iceoryx2Config;
use tokio::sync::{mpsc, oneshot};
use tracing::{info, warn};

use crate::bus::{BatteryModule, LoggerStats, MocapPose, VehicleState};
use crate::mcap_log::naming;
use crate::supervisor::{ActorCtx, ActorResult};
pub use samples::{BatterySample, PoseSample, VehicleStateSample};

/// The actor's name in the supervisor, the log and [`LoggerStats::logger`].
pub const NAME: &str = "iceoryx2";
/// At most two publishers per service: the running one and, for a moment during a supervised
/// restart, the one being replaced.
pub const MAX_PUBLISHERS: usize = 2;
/// Samples between the bus and the publisher thread. A loan and send take a few microseconds,
/// so 1024 covers a stall of the thread far longer than any burst of the bus (mocap at 240 Hz,
/// heartbeats at 1 Hz, one battery report per module and second).
pub const QUEUE_DEPTH: usize = 1024;
/// iceoryx2's own console messages: errors only. At warning level it prints "no config file was
/// loaded" on every start (the daemon uses iceoryx2's defaults on purpose).
pub const DEFAULT_LOG_LEVEL: LogLevel = LogLevel::Error;
/// How often the counters are published.
pub const STATS_PERIOD: Duration = Duration::from_secs(1);

/// The suffixes of the three services.
pub const POSE_SERVICE: &str = "pose";
pub const STATE_SERVICE: &str = "state";
pub const BATTERY_SERVICE: &str = "battery";

/// Why the publisher could not start.
#[derive(Debug, thiserror::Error)]
pub enum IoxError {
    #[error("cannot create the iceoryx2 node: {reason}")]
    Node { reason: String },
    #[error("`{name}` is not a valid iceoryx2 service name: {reason}")]
    ServiceName { name: String, reason: String },
    #[error("cannot create or open iceoryx2 service `{service}`: {reason}")]
    Service { service: String, reason: String },
    #[error("cannot create a publisher on iceoryx2 service `{service}`: {reason}")]
    Publisher { service: String, reason: String },
    #[error("the iceoryx2 publisher thread ended before it started")]
    ThreadGone,
}

/// `<prefix>/<vehicle>/<suffix>`: the name of one of the three services.
pub fn service_name(prefix: &str, vehicle: &str, suffix: &str) -> String {
    format!("{prefix}/{}/{suffix}", naming::sanitize(vehicle))
}

/// What the publisher thread publishes.
#[derive(Debug, Clone, Copy)]
enum Outgoing {
    Pose(PoseSample),
    State(VehicleStateSample),
    Battery(BatterySample),
}

/// Counters shared by the async side and the thread.
#[derive(Debug, Default)]
struct Counters {
    published: AtomicU64,
    /// Queue full, or lost to bus lag.
    dropped: AtomicU64,
    /// Loans or sends iceoryx2 refused.
    errors: AtomicU64,
}

impl Counters {
    fn stats(&self, lagged: u64) -> LoggerStats {
        LoggerStats {
            logger: NAME.into(),
            written: self.published.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed) + lagged,
            bytes: 0,
            files: 0,
            errors: self.errors.load(Ordering::Relaxed),
        }
    }
}

/// Runs the publisher until `ctx.cancel`. The bus subscriptions are taken when `run` is called,
/// before the returned future first runs. Fails when the node, a service or a publisher cannot
/// be created (another daemon's service of the same name with other settings, no shared
/// memory).
pub fn run(
    ctx: ActorCtx,
    cfg: Iceoryx2Config,
    vehicle_name: String,
) -> impl Future<Output = ActorResult> + Send + 'static {
    let mut poses = ctx.bus.subscribe::<MocapPose>();
    let mut states = ctx.bus.subscribe::<VehicleState>();
    let mut batteries = ctx.bus.subscribe::<BatteryModule>();
    let clock = *ctx.bus.clock();
    async move {
        let counters = Arc::new(Counters::default());
        let (tx, rx) = mpsc::channel::<Outgoing>(QUEUE_DEPTH);
        let (ready_tx, ready_rx) = oneshot::channel();
        let thread = {
            let counters = counters.clone();
            tokio::task::spawn_blocking(move || {
                publisher_thread(&cfg, &vehicle_name, rx, ready_tx, &counters)
            })
        };
        match ready_rx.await {
            Ok(Ok(names)) => info!(services = ?names, "iceoryx2 services up"),
            Ok(Err(e)) => return Err(e.into()),
            Err(_) => return Err(IoxError::ThreadGone.into()),
        }
        let offer = |item: Outgoing| {
            if tx.try_send(item).is_err() {
                counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
        };
        let mut stats = tokio::time::interval(STATS_PERIOD);
        stats.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let lagged = |p: &crate::bus::Subscriber<MocapPose>,
                      s: &crate::bus::Subscriber<VehicleState>,
                      b: &crate::bus::Subscriber<BatteryModule>| {
            p.lagged() + s.lagged() + b.lagged()
        };
        loop {
            tokio::select! {
                biased;
                _ = ctx.cancel.cancelled() => break,
                _ = stats.tick() => {
                    ctx.bus.publish(counters.stats(lagged(&poses, &states, &batteries)));
                }
                Ok(m) = poses.recv() => offer(Outgoing::Pose(PoseSample::from_pose(&m.msg, &clock))),
                Ok(m) = states.recv() => {
                    offer(Outgoing::State(VehicleStateSample::from_state(&m.msg, m.stamp_ns, &clock)));
                }
                Ok(m) = batteries.recv() => {
                    offer(Outgoing::Battery(BatterySample::from_module(&m.msg, m.stamp_ns, &clock)));
                }
                // Every subscription closed: the bus is gone.
                else => break,
            }
        }
        drop(tx);
        let joined = thread.await;
        let last = counters.stats(lagged(&poses, &states, &batteries));
        info!(
            published = last.written,
            dropped = last.dropped,
            errors = last.errors,
            "iceoryx2 publisher finished"
        );
        ctx.bus.publish(last);
        joined.map_err(|e| format!("iceoryx2 publisher thread failed: {e}"))?;
        Ok(())
    }
}

/// A publisher of samples `T` on an `ipc` service without a user header.
type Publisher<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
/// The service a publisher belongs to (it lives while this is held).
type Service<T> = PubSubFactory<ipc::Service, T, ()>;

/// The three publishers, on the thread that owns the node.
struct Publishers {
    pose: Publisher<PoseSample>,
    state: Publisher<VehicleStateSample>,
    battery: Publisher<BatterySample>,
}

fn open_service<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    cfg: &Iceoryx2Config,
    name: &str,
) -> Result<(Service<T>, Publisher<T>), IoxError> {
    let service_name = ServiceName::new(name).map_err(|e| IoxError::ServiceName {
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })?;
    let service = node
        .service_builder(&service_name)
        .publish_subscribe::<T>()
        .history_size(cfg.history_size)
        .subscriber_max_buffer_size(cfg.subscriber_buffer)
        .max_subscribers(cfg.max_subscribers)
        .max_publishers(MAX_PUBLISHERS)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IoxError::Service {
            service: name.to_owned(),
            reason: format!("{e:?}"),
        })?;
    let publisher = service
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| IoxError::Publisher {
            service: name.to_owned(),
            reason: format!("{e:?}"),
        })?;
    Ok((service, publisher))
}

fn publisher_thread(
    cfg: &Iceoryx2Config,
    vehicle: &str,
    mut rx: mpsc::Receiver<Outgoing>,
    ready: oneshot::Sender<Result<[String; 3], IoxError>>,
    counters: &Counters,
) {
    set_log_level_from_env_or(DEFAULT_LOG_LEVEL);
    let names = [POSE_SERVICE, STATE_SERVICE, BATTERY_SERVICE]
        .map(|s| service_name(&cfg.service_prefix, vehicle, s));
    let started = (|| {
        let node = NodeBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| IoxError::Node {
                reason: format!("{e:?}"),
            })?;
        let [pose, state, battery] = &names;
        // The factories are kept beside the publishers: a service lives while one is held.
        let pose = open_service::<PoseSample>(&node, cfg, pose)?;
        let state = open_service::<VehicleStateSample>(&node, cfg, state)?;
        let battery = open_service::<BatterySample>(&node, cfg, battery)?;
        Ok::<_, IoxError>((node, pose, state, battery))
    })();
    let (_node, pose, state, battery) = match started {
        Ok(s) => {
            // The async side waits on this; if it is gone the actor was cancelled meanwhile.
            let _ = ready.send(Ok(names.clone()));
            s
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let publishers = Publishers {
        pose: pose.1,
        state: state.1,
        battery: battery.1,
    };
    let _factories = (pose.0, state.0, battery.0);
    let mut batch = Vec::with_capacity(64);
    let mut warned = false;
    while rx.blocking_recv_many(&mut batch, 64) > 0 {
        for item in batch.drain(..) {
            let sent = match item {
                Outgoing::Pose(s) => publish(&publishers.pose, s),
                Outgoing::State(s) => publish(&publishers.state, s),
                Outgoing::Battery(s) => publish(&publishers.battery, s),
            };
            match sent {
                Ok(()) => {
                    counters.published.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => {
                    counters.errors.fetch_add(1, Ordering::Relaxed);
                    if !warned {
                        // Once per run: a persistent failure would otherwise flood the log.
                        warn!(error = %e, "iceoryx2 publish failed");
                        warned = true;
                    }
                }
            }
        }
    }
}

/// Loans a sample in shared memory, writes `value` into it and sends it: zero-copy.
fn publish<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    publisher: &Publisher<T>,
    value: T,
) -> Result<(), String> {
    let sample = publisher
        .loan_uninit()
        .map_err(|e| format!("loan: {e:?}"))?;
    sample
        .write_payload(value)
        .send()
        .map(|_| ())
        .map_err(|e| format!("send: {e:?}"))
}

#[cfg(test)]
mod tests;
