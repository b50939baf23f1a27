//! The supervisor: starts the actors the config enables, restarts failed links with exponential
//! backoff, escalates failures of critical actors, and shuts everything down in order.
//!
//! Each actor belongs to a [`Stage`]. Shutdown cancels the stages one after the other — sources
//! first (mocap, RTK, CAN), then control (offboard, safety), then the vehicle link (so it can
//! still send what the control stage asked for), loggers last (so they record all of it and
//! finalize their files) — each waiting for its actors within what is left of one overall
//! deadline. Actors still running at the deadline are reported by name and abandoned.
//!
//! Every start, failure, restart and escalation is a [`SupervisorEvent`] on the bus (ractor's
//! `SupervisionEvent`, made data). An actor's panic is caught (it runs in its own task) and
//! treated as a failure, so one panicking actor never takes the daemon down.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tracing::{Instrument, error, info, info_span, warn};

use crate::bus::{Bus, SupervisorEvent};

/// What an actor's run returns on failure.
pub type ActorError = Box<dyn std::error::Error + Send + Sync + 'static>;
pub type ActorResult = Result<(), ActorError>;
type BoxFuture = Pin<Box<dyn Future<Output = ActorResult> + Send + 'static>>;
type Factory = Box<dyn FnMut(ActorCtx) -> BoxFuture + Send + 'static>;

/// Shutdown order: lower stages stop first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Stage {
    /// Inputs from outside: mocap, RTK sources, CAN adapters, remote bridges.
    Source = 0,
    /// Decisions: offboard, safety, configurator.
    Control = 1,
    /// The vehicle link and routing.
    Link = 2,
    /// MCAP and Rerun loggers: stop last, after recording everything.
    Logger = 3,
}

const STAGES: [Stage; 4] = [Stage::Source, Stage::Control, Stage::Link, Stage::Logger];

/// What to do when an actor's run ends with an error or a panic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Restart with exponential backoff (links: vehicle, mocap, RTK, CAN).
    Backoff,
    /// Never restart: the failure is final (and escalated when the actor is critical).
    Never,
}

/// Exponential backoff between restarts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
    pub multiplier: f64,
    /// An actor that ran this long since its last start counts as healthy: its backoff resets.
    pub reset_after: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(200),
            max: Duration::from_secs(10),
            multiplier: 2.0,
            reset_after: Duration::from_secs(30),
        }
    }
}

impl Backoff {
    /// The delay before restart number `n` (0-based) of a run of failures.
    pub fn delay(&self, n: u32) -> Duration {
        let factor = self.multiplier.max(1.0).powi(n.min(64) as i32);
        let ms = (self.initial.as_secs_f64() * factor).min(self.max.as_secs_f64());
        Duration::from_secs_f64(ms.max(0.0))
    }
}

/// What an actor gets when it starts.
#[derive(Debug, Clone)]
pub struct ActorCtx {
    pub name: &'static str,
    pub bus: Bus,
    /// Cancelled when the actor's stage shuts down: return promptly (after finishing what must
    /// be finished, such as finalizing a file).
    pub cancel: CancellationToken,
    /// 0 on the first start, then the number of restarts so far.
    pub restarts: u32,
}

/// A critical actor failed: the daemon decides what follows (a safety action, a shutdown).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Escalation {
    pub actor: &'static str,
    pub error: String,
    /// The actor will not come back (its restart policy is `Never`).
    pub fatal: bool,
}

struct Entry {
    name: &'static str,
    stage: Stage,
    running: Arc<AtomicBool>,
}

/// Runs the actors.
pub struct Supervisor {
    bus: Bus,
    backoff: Backoff,
    stage_tokens: [CancellationToken; 4],
    trackers: [TaskTracker; 4],
    entries: Vec<Entry>,
    escalate_tx: mpsc::Sender<Escalation>,
    escalate_rx: Option<mpsc::Receiver<Escalation>>,
}

impl std::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Supervisor")
            .field(
                "actors",
                &self.entries.iter().map(|e| e.name).collect::<Vec<_>>(),
            )
            .finish_non_exhaustive()
    }
}

/// How shutdown went.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ShutdownReport {
    /// Actors still running at the deadline, by name.
    pub stragglers: Vec<&'static str>,
}

impl Supervisor {
    pub fn new(bus: Bus, backoff: Backoff) -> Self {
        let (escalate_tx, escalate_rx) = mpsc::channel(64);
        Self {
            bus,
            backoff,
            stage_tokens: std::array::from_fn(|_| CancellationToken::new()),
            trackers: std::array::from_fn(|_| TaskTracker::new()),
            entries: Vec::new(),
            escalate_tx,
            escalate_rx: Some(escalate_rx),
        }
    }

    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Escalations of critical actors; take it once.
    pub fn escalations(&mut self) -> Option<mpsc::Receiver<Escalation>> {
        self.escalate_rx.take()
    }

    /// Starts an actor that cannot be built again because it owns what it was made with (a
    /// mailbox whose handle others hold, a bound socket): it runs once and is never restarted.
    /// Its end and its failure are reported, and escalated when critical, like any other's.
    pub fn spawn_once<F, Fut>(&mut self, name: &'static str, stage: Stage, critical: bool, run: F)
    where
        F: FnOnce(ActorCtx) -> Fut + Send + 'static,
        Fut: Future<Output = ActorResult> + Send + 'static,
    {
        let mut run = Some(run);
        self.spawn(name, stage, Restart::Never, critical, move |ctx| {
            let run = run.take();
            async move {
                match run {
                    Some(f) => f(ctx).await,
                    None => Err(format!("{name} runs once and is not restarted").into()),
                }
            }
        });
    }

    /// Starts an actor. `factory` builds one run of it; it is called again for each restart.
    pub fn spawn<F, Fut>(
        &mut self,
        name: &'static str,
        stage: Stage,
        restart: Restart,
        critical: bool,
        mut factory: F,
    ) where
        F: FnMut(ActorCtx) -> Fut + Send + 'static,
        Fut: Future<Output = ActorResult> + Send + 'static,
    {
        let factory: Factory = Box::new(move |ctx| Box::pin(factory(ctx)));
        let running = Arc::new(AtomicBool::new(true));
        self.entries.push(Entry {
            name,
            stage,
            running: running.clone(),
        });
        let token = self.stage_tokens[stage as usize].clone();
        let run = supervise(
            name,
            restart,
            critical,
            factory,
            self.bus.clone(),
            token,
            self.backoff,
            self.escalate_tx.clone(),
        );
        self.trackers[stage as usize].spawn(
            async move {
                run.await;
                running.store(false, Ordering::Release);
            }
            .instrument(info_span!("actor", name)),
        );
    }

    /// Cancels the stages in order, each waiting within what is left of `deadline`.
    pub async fn shutdown(self, deadline: Duration) -> ShutdownReport {
        let end = Instant::now() + deadline;
        let mut report = ShutdownReport::default();
        for stage in STAGES {
            let i = stage as usize;
            self.stage_tokens[i].cancel();
            self.trackers[i].close();
            // A stage reached after the deadline (an earlier one overran) still gets a tenth of
            // it: the loggers must have their moment to finalize the files.
            let stage_end = end.max(Instant::now() + deadline / 10);
            if tokio::time::timeout_at(stage_end, self.trackers[i].wait())
                .await
                .is_err()
            {
                for e in self.entries.iter().filter(|e| e.stage == stage) {
                    if e.running.load(Ordering::Acquire) {
                        warn!(actor = e.name, "still running at the shutdown deadline");
                        self.bus.publish(SupervisorEvent {
                            actor: e.name.into(),
                            kind: "straggler".into(),
                            detail: format!("still running after {} ms", deadline.as_millis()),
                            restarts: 0,
                            backoff_ms: None,
                        });
                        report.stragglers.push(e.name);
                    }
                }
            }
        }
        report
    }
}

#[allow(clippy::too_many_arguments)]
async fn supervise(
    name: &'static str,
    restart: Restart,
    critical: bool,
    mut factory: Factory,
    bus: Bus,
    token: CancellationToken,
    backoff: Backoff,
    escalate: mpsc::Sender<Escalation>,
) {
    let mut restarts = 0u32;
    let mut failures_in_a_row = 0u32;
    let event = |kind: &str, detail: String, restarts: u32, backoff_ms: Option<u64>| {
        bus.publish(SupervisorEvent {
            actor: name.into(),
            kind: kind.into(),
            detail,
            restarts,
            backoff_ms,
        });
    };
    loop {
        let ctx = ActorCtx {
            name,
            bus: bus.clone(),
            cancel: token.child_token(),
            restarts,
        };
        event("started", String::new(), restarts, None);
        let started = Instant::now();
        // Its own task, so a panic is a JoinError here rather than the end of the supervisor.
        let outcome = tokio::spawn(factory(ctx)).await;
        let error = match outcome {
            Ok(Ok(())) => {
                info!(actor = name, "stopped");
                event("stopped", String::new(), restarts, None);
                return;
            }
            Ok(Err(e)) => e.to_string(),
            Err(join) if join.is_panic() => format!("panicked: {}", panic_message(join)),
            Err(join) => format!("aborted: {join}"),
        };
        error!(actor = name, error = %error, "failed");
        event("failed", error.clone(), restarts, None);
        if token.is_cancelled() {
            return;
        }
        if critical {
            event("escalated", error.clone(), restarts, None);
            let _ = escalate.try_send(Escalation {
                actor: name,
                error: error.clone(),
                fatal: restart == Restart::Never,
            });
        }
        if restart == Restart::Never {
            return;
        }
        if started.elapsed() >= backoff.reset_after {
            failures_in_a_row = 0;
        }
        let delay = backoff.delay(failures_in_a_row);
        failures_in_a_row = failures_in_a_row.saturating_add(1);
        restarts = restarts.saturating_add(1);
        warn!(
            actor = name,
            backoff_ms = delay.as_millis() as u64,
            restarts,
            "restarting"
        );
        event(
            "restarting",
            error,
            restarts,
            Some(delay.as_millis() as u64),
        );
        tokio::select! {
            _ = token.cancelled() => return,
            _ = tokio::time::sleep(delay) => {}
        }
    }
}

fn panic_message(join: tokio::task::JoinError) -> String {
    let payload = join.into_panic();
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".into()
    }
}

#[cfg(test)]
mod tests;
