//! The Zenoh bridge: the daemon's bus and commands on a Zenoh network, for remote operators
//! (`parcelgcs remote`, a Python or any other Zenoh client) and for a fleet of daemons that share
//! one network, one daemon per vehicle.
//!
//! What it owns: one Zenoh session per run, its publishers, queryables and liveliness tokens.
//! - Telemetry: every bus topic except the raw MAVLink frames is published under
//!   `parcelgcs/<vehicle>/<topic>` ([`keys`]) as JSON in the layout of the topic's schema (the
//!   MCAP logger's: `foxglove.PoseInFrame` for mocap poses, `foxglove.Log` for log lines,
//!   `parcelgcs.<Type>` otherwise), with the declared encoding `application/json;<schema name>`.
//! - Commands: the queryable `parcelgcs/<vehicle>/cmd/*` ([`commands`]) answers each query with
//!   the vehicle's own outcome (the COMMAND_ACK result as the vehicle link reports it, the
//!   pre-flight report of an experiment start) as JSON, or with a Zenoh error reply when the
//!   daemon cannot carry the command out (no vehicle link, no offboard actor, unknown name).
//! - Configuration: the queryable `parcelgcs/<vehicle>/config/*` ([`config_requests`]): plan a
//!   parcel, look its gains up, autotune it, upload parameters, through the configurator.
//! - Liveliness: `parcelgcs/<vehicle>/alive/daemon` while the bridge runs, and
//!   `parcelgcs/<vehicle>/alive/link` while the vehicle's heartbeat is up (declared on the first
//!   heartbeat, undeclared when the link goes down), so operators see who is up.
//!
//! It never slows the control path: it reads the bus's firehose like a logger (publishing never
//! waits on it; what it loses by lagging is counted and published as [`LoggerStats`] with
//! `logger = "zenoh"` once a second), Zenoh's puts use its default congestion control for
//! publications (drop, never block), and each command runs in its own task so a command waiting
//! for its ACK never holds telemetry back.
//!
//! Access control is Zenoh's own and is configured in Zenoh's JSON5 file, passed through by
//! `[zenoh].config_file` ([`session`]): user/password authentication (`auth_usrpwd`), TLS
//! (`transport_tls`) and ACL rules on the router (operators may query `cmd/*`, observers only
//! subscribe). Nothing here checks who asks.
//!
//! Entry point for the daemon (a supervised actor in the logger stage, so remote operators see
//! the shutdown of everything else, restarted with backoff when the router is unreachable):
//! ```text
//! let bridge = Arc::new(ZenohBridge::from_config(&zenoh_cfg, &cfg.daemon.vehicle_name, targets)?);
//! sup.spawn("zenoh", Stage::Logger, Restart::Backoff, false, move |ctx| {
//!     let bridge = bridge.clone();
//!     async move { bridge.run(ctx).await }
//! });
//! ```
//! [`client`] is the operator's side, used by `parcelgcs remote`.
//!
//! Known limits: Zenoh runs its own tokio runtimes (threads named `app-*`, `net-*`, `rx-*`,
//! `tx-*`, sized by Zenoh, adjustable with its `ZENOH_RUNTIME` environment variable) beside the
//! daemon's. Every topic is serialized whether or not anyone subscribes. Two daemons with the
//! same vehicle name on one network cannot be told apart: names must differ.

pub mod client;
pub mod commands;
pub mod config_requests;
pub mod keys;
pub mod session;

use std::collections::HashMap;
use std::time::Duration;

use parcelgcs_config::ZenohConfig;
use tokio::task::JoinSet;
use tracing::{info, warn};
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::query::Query;

use crate::bus::{AnyMessage, LoggerStats, RecvEnd};
use crate::clock::Clock;
use crate::supervisor::{ActorCtx, ActorResult};
pub use commands::{Command, CommandError, CommandReply, CommandTargets};
pub use session::{SessionConfigError, session_config};

/// The bridge's name in [`LoggerStats`] and the log.
pub const LOGGER: &str = "zenoh";
/// How often the bridge's counters are published.
const STATS_PERIOD: Duration = Duration::from_secs(1);

/// The bridge actor's state that outlives one run.
#[derive(Debug)]
pub struct ZenohBridge {
    vehicle: String,
    config: zenoh::Config,
    targets: CommandTargets,
}

/// Counters of one run.
#[derive(Debug, Default)]
struct Counters {
    published: u64,
    bytes: u64,
    errors: u64,
}

impl ZenohBridge {
    /// A bridge publishing under `parcelgcs/<vehicle>/...` with the given Zenoh config.
    pub fn new(vehicle: impl Into<String>, config: zenoh::Config, targets: CommandTargets) -> Self {
        Self {
            vehicle: vehicle.into(),
            config,
            targets,
        }
    }

    /// The bridge a `[zenoh]` section asks for; its vehicle name, else the daemon's.
    pub fn from_config(
        cfg: &ZenohConfig,
        daemon_vehicle_name: &str,
        targets: CommandTargets,
    ) -> Result<Self, SessionConfigError> {
        let name = cfg
            .vehicle_name
            .clone()
            .unwrap_or_else(|| daemon_vehicle_name.to_owned());
        Ok(Self::new(name, session_config(cfg)?, targets))
    }

    /// The vehicle name the keys go under.
    pub fn vehicle(&self) -> &str {
        &self.vehicle
    }

    /// One run: opens the session, declares the queryables and the daemon's token, forwards
    /// the bus until cancelled, then undeclares everything and closes the session.
    pub async fn run(&self, ctx: ActorCtx) -> ActorResult {
        // Subscribed before the session opens: what is published meanwhile is forwarded (or
        // counted as lost), not silently skipped.
        let mut sub = ctx.bus.subscribe_all();
        let clock = *ctx.bus.clock();
        let session = zenoh::open(self.config.clone())
            .await
            .map_err(|e| format!("open the zenoh session: {e}"))?;
        let v = &self.vehicle;
        let commands = session
            .declare_queryable(keys::commands(v))
            .await
            .map_err(|e| format!("declare {}: {e}", keys::commands(v)))?;
        let configs = session
            .declare_queryable(keys::configs(v))
            .await
            .map_err(|e| format!("declare {}: {e}", keys::configs(v)))?;
        // Declared after the queryables: an operator who sees the token finds them declared.
        let daemon_token = session
            .liveliness()
            .declare_token(keys::alive_daemon(v))
            .await
            .map_err(|e| format!("declare {}: {e}", keys::alive_daemon(v)))?;
        info!(vehicle = %v, zid = %session.zid(), "zenoh bridge up");

        let mut link_token: Option<LivelinessToken> = None;
        let mut publishers: HashMap<&'static str, Publisher<'static>> = HashMap::new();
        let mut counters = Counters::default();
        let mut tasks = JoinSet::new();
        let mut stats = tokio::time::interval(STATS_PERIOD);
        let result: ActorResult = loop {
            tokio::select! {
                _ = ctx.cancel.cancelled() => break Ok(()),
                m = sub.recv() => match m {
                    Err(RecvEnd::Closed) => break Ok(()),
                    Ok(m) => {
                        self.link_liveliness(&session, &m, &mut link_token).await;
                        self.forward(&session, &mut publishers, &m, &clock, &mut counters).await;
                    }
                },
                q = commands.recv_async() => match q {
                    Ok(query) => {
                        let targets = self.targets.clone();
                        tasks.spawn(answer_command(query, targets));
                    }
                    Err(e) => break Err(format!("command queryable closed: {e}").into()),
                },
                q = configs.recv_async() => match q {
                    Ok(query) => {
                        tasks.spawn(answer_config(query, self.targets.configurator.clone()));
                    }
                    Err(e) => break Err(format!("config queryable closed: {e}").into()),
                },
                Some(_) = tasks.join_next(), if !tasks.is_empty() => {}
                _ = stats.tick() => {
                    ctx.bus.publish(LoggerStats {
                        logger: LOGGER.into(),
                        written: counters.published,
                        dropped: sub.lagged(),
                        bytes: counters.bytes,
                        files: 0,
                        errors: counters.errors,
                    });
                }
            }
        };
        tasks.shutdown().await;
        if let Some(t) = link_token.take() {
            let _ = t.undeclare().await;
        }
        let _ = daemon_token.undeclare().await;
        let _ = commands.undeclare().await;
        let _ = configs.undeclare().await;
        for (_, p) in publishers.drain() {
            let _ = p.undeclare().await;
        }
        if let Err(e) = session.close().await {
            warn!(error = %e, "zenoh session did not close cleanly");
        }
        info!(vehicle = %v, published = counters.published, lost = sub.lagged(), "zenoh bridge down");
        result
    }

    /// The vehicle's liveliness token follows its heartbeat: declared on a heartbeat (also
    /// after a restart of the bridge, when no link event comes), undeclared when the link goes
    /// down.
    async fn link_liveliness(
        &self,
        session: &zenoh::Session,
        m: &AnyMessage,
        token: &mut Option<LivelinessToken>,
    ) {
        let up = match m {
            AnyMessage::VehicleState(_) => true,
            AnyMessage::LinkEvent(e) => e.msg.up,
            _ => return,
        };
        if up && token.is_none() {
            let key = keys::alive_link(&self.vehicle);
            match session.liveliness().declare_token(key.clone()).await {
                Ok(t) => *token = Some(t),
                Err(e) => warn!(key = %key, error = %e, "cannot declare the link token"),
            }
        } else if !up && let Some(t) = token.take() {
            let _ = t.undeclare().await;
        }
    }

    /// Publishes one bus message (raw MAVLink frames stay local: they are binary, at the link's
    /// full rate, and the MCAP log has them).
    async fn forward(
        &self,
        session: &zenoh::Session,
        publishers: &mut HashMap<&'static str, Publisher<'static>>,
        m: &AnyMessage,
        clock: &Clock,
        counters: &mut Counters,
    ) {
        if matches!(m, AnyMessage::MavlinkFrame(_)) {
            return;
        }
        let topic = m.topic();
        if !publishers.contains_key(topic) {
            let (schema, _) = m.schema();
            let key = keys::telemetry(&self.vehicle, topic);
            match session
                .declare_publisher(key.clone())
                .encoding(Encoding::APPLICATION_JSON.with_schema(schema))
                .await
            {
                Ok(p) => {
                    publishers.insert(topic, p);
                }
                Err(e) => {
                    counters.errors += 1;
                    warn!(key = %key, error = %e, "cannot declare a publisher");
                    return;
                }
            }
        }
        let Some(publisher) = publishers.get(topic) else {
            return;
        };
        let payload = match serde_json::to_vec(&m.to_json(clock.wall_ns(m.stamp_ns()))) {
            Ok(p) => p,
            Err(_) => {
                counters.errors += 1;
                return;
            }
        };
        let len = payload.len() as u64;
        match publisher.put(payload).await {
            Ok(()) => {
                counters.published += 1;
                counters.bytes += len;
            }
            Err(_) => counters.errors += 1,
        }
    }
}

/// Carries out one command query and answers it.
async fn answer_command(query: Query, targets: CommandTargets) {
    let name = keys::last_chunk(query.key_expr().as_str()).to_owned();
    info!(command = %name, "command from zenoh");
    let outcome = commands::execute(&targets, &name, "zenoh").await;
    let sent = match outcome {
        Ok(reply) => {
            let body = serde_json::to_vec(&reply).unwrap_or_default();
            query
                .reply(query.key_expr().clone(), body)
                .encoding(Encoding::APPLICATION_JSON.with_schema(CommandReply::SCHEMA))
                .await
        }
        Err(e) => {
            warn!(command = %name, error = %e, "command not carried out");
            let body = serde_json::json!({ "command": name, "error": e.to_string() }).to_string();
            query
                .reply_err(body)
                .encoding(Encoding::APPLICATION_JSON)
                .await
        }
    };
    if let Err(e) = sent {
        warn!(command = %name, error = %e, "command reply not sent");
    }
}

/// Carries out one configuration query and answers it.
async fn answer_config(
    query: Query,
    configurator: Option<crate::configurator::ConfiguratorHandle>,
) {
    let name = keys::last_chunk(query.key_expr().as_str()).to_owned();
    info!(request = %name, "configuration request from zenoh");
    let body = query
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    let rule = query.parameters().get("rule").map(str::to_owned);
    let outcome =
        config_requests::execute(configurator.as_ref(), &name, &body, rule.as_deref()).await;
    let sent = match outcome {
        Ok((request, value)) => {
            query
                .reply(query.key_expr().clone(), value.to_string())
                .encoding(Encoding::APPLICATION_JSON.with_schema(request.schema()))
                .await
        }
        Err(e) => {
            warn!(request = %name, error = %e, "configuration request not served");
            let body = serde_json::json!({ "request": name, "error": e.to_string() }).to_string();
            query
                .reply_err(body)
                .encoding(Encoding::APPLICATION_JSON)
                .await
        }
    };
    if let Err(e) = sent {
        warn!(request = %name, error = %e, "configuration reply not sent");
    }
}

#[cfg(test)]
mod tests;
