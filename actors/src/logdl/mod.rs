//! The vehicle's own flight log, fetched over MAVLink's log protocol after landing and archived
//! beside the MCAP — as the paper retrieved its PX4 logs after each flight.
//!
//! [`LogClient`] drives the sans-IO [`logic::List`] and [`logic::Download`] over a
//! [`VehicleHandle`]: it sends through the handle and hears the vehicle through the bus's raw
//! [`MavlinkFrame`]s (decoded here, so the vehicle link needs no log-specific code). Progress and
//! the outcome are published as [`LogDownloadEvent`]s ("listed", "progress", "done", "failed").
//!
//! Entry points: `LogClient::new(handle, bus, target)`, then `list`, `download`, `download_to`
//! or `archive_newest(dir, name)` (the newest log written to `dir/name.ulg`, its size checked on
//! disk); [`OwnLink`] runs a vehicle link of its own for the client, [`archive_after_flight`]
//! uses it once the flight's link has stopped.
//!
//! Known limits: one transfer at a time per vehicle (the protocol has no transfer id); frames on
//! a signed link are decoded without the key (the vehicle link already checked them); a
//! subscriber that lags on the bus loses frames, which the download re-requests like any loss.

pub mod logic;

use std::path::{Path, PathBuf};

use parcelgcs_protocols::mav::Framer;
use parcelgcs_protocols::mav::common::MavMessage;

use crate::bus::{Bus, Direction, LogDownloadEvent, MavlinkFrame, Subscriber, VehicleState};
use crate::supervisor::{Backoff, Restart, Stage, Supervisor};
use crate::vehicle::{VehicleHandle, VehicleLink};
use logic::{
    DEFAULT_RETRIES, DEFAULT_TIMEOUT_NS, Download, List, LogEntry, LogError, Progress, Target,
};
use parcelgcs_config::VehicleConfig;

/// Decodes the target's frames from the bus.
struct Incoming {
    frames: Subscriber<MavlinkFrame>,
    framer: Framer,
    system: u8,
    pending: std::collections::VecDeque<MavMessage>,
}

impl Incoming {
    fn new(bus: &Bus, system: u8) -> Self {
        Self {
            frames: bus.subscribe::<MavlinkFrame>(),
            framer: Framer::new(None),
            system,
            pending: std::collections::VecDeque::new(),
        }
    }

    /// The next message from the target system; None when the bus closed.
    async fn next(&mut self) -> Option<MavMessage> {
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Some(m);
            }
            let f = self.frames.recv().await.ok()?;
            if f.msg.direction != Direction::In || f.msg.system_id != self.system {
                continue;
            }
            for r in self.framer.decode_datagram(&f.msg.bytes) {
                if let Ok(frame) = r
                    && let Some(m) = frame.message
                {
                    self.pending.push_back(m);
                }
            }
        }
    }
}

/// A sans-IO exchange the client can drive.
trait Exchange {
    fn on_message(&mut self, msg: &MavMessage, now: u64) -> Option<MavMessage>;
    fn tick(&mut self, now: u64) -> Option<MavMessage>;
    fn deadline(&self) -> Option<u64>;
    fn finished(&self) -> bool;
}

impl Exchange for List {
    fn on_message(&mut self, msg: &MavMessage, now: u64) -> Option<MavMessage> {
        List::on_message(self, msg, now)
    }
    fn tick(&mut self, now: u64) -> Option<MavMessage> {
        List::tick(self, now)
    }
    fn deadline(&self) -> Option<u64> {
        List::deadline(self)
    }
    fn finished(&self) -> bool {
        self.result().is_some()
    }
}

impl Exchange for Download {
    fn on_message(&mut self, msg: &MavMessage, now: u64) -> Option<MavMessage> {
        Download::on_message(self, msg, now)
    }
    fn tick(&mut self, now: u64) -> Option<MavMessage> {
        Download::tick(self, now)
    }
    fn deadline(&self) -> Option<u64> {
        Download::deadline(self)
    }
    fn finished(&self) -> bool {
        self.result().is_some()
    }
}

/// The client side of the log protocol.
#[derive(Debug, Clone)]
pub struct LogClient {
    vehicle: VehicleHandle,
    bus: Bus,
    target: Target,
    /// Re-request after this long without news, ns.
    pub timeout_ns: u64,
    pub retries: u32,
}

/// Progress is published each time another tenth of the log has arrived.
const PROGRESS_STEPS: u32 = 10;

impl LogClient {
    pub fn new(vehicle: VehicleHandle, bus: Bus, target: Target) -> Self {
        Self {
            vehicle,
            bus,
            target,
            timeout_ns: DEFAULT_TIMEOUT_NS,
            retries: DEFAULT_RETRIES,
        }
    }

    fn send(&self, msg: MavMessage) -> Result<(), LogError> {
        self.vehicle.send(msg).map_err(|_| LogError::LinkDown)
    }

    /// Runs an exchange to its end; `on_progress` sees it after every message.
    async fn drive<E: Exchange>(
        &self,
        incoming: &mut Incoming,
        e: &mut E,
        first: Option<MavMessage>,
        mut on_progress: impl FnMut(&E),
    ) -> Result<(), LogError> {
        let clock = *self.bus.clock();
        if let Some(m) = first {
            self.send(m)?;
        }
        while !e.finished() {
            let deadline = e.deadline().map(|d| clock.instant_of(d));
            let out = tokio::select! {
                m = incoming.next() => {
                    let Some(m) = m else { return Err(LogError::LinkDown) };
                    let out = e.on_message(&m, clock.now());
                    on_progress(e);
                    out
                }
                _ = async {
                    match deadline {
                        Some(d) => tokio::time::sleep_until(d).await,
                        None => std::future::pending().await,
                    }
                } => e.tick(clock.now()),
            };
            if let Some(m) = out {
                self.send(m)?;
            }
        }
        Ok(())
    }

    fn event(&self, kind: &str, id: u16, p: Progress, detail: String) {
        self.bus.publish(LogDownloadEvent {
            kind: kind.into(),
            id,
            size: p.size,
            received: p.received,
            rerequests: p.rerequests,
            detail,
        });
    }

    /// The vehicle's logs, by id (oldest first on PX4).
    pub async fn list(&self) -> Result<Vec<LogEntry>, LogError> {
        let mut incoming = Incoming::new(&self.bus, self.target.system);
        let now = self.bus.clock().now();
        let (mut l, first) = List::new(self.target, self.timeout_ns, self.retries, now);
        self.drive(&mut incoming, &mut l, Some(first), |_| {})
            .await?;
        let r = l.result().cloned().unwrap_or(Err(LogError::LinkDown));
        let zero = Progress {
            received: 0,
            size: 0,
            rerequests: 0,
            ignored: 0,
        };
        match &r {
            Ok(entries) => self.event(
                "listed",
                entries.last().map_or(0, |e| e.id),
                zero,
                format!("{} logs", entries.len()),
            ),
            Err(e) => self.event("failed", 0, zero, e.to_string()),
        }
        r
    }

    /// Downloads one log into memory.
    pub async fn download(&self, entry: &LogEntry) -> Result<Vec<u8>, LogError> {
        self.fetch(entry).await.map(|(bytes, _)| bytes)
    }

    async fn fetch(&self, entry: &LogEntry) -> Result<(Vec<u8>, Progress), LogError> {
        let mut incoming = Incoming::new(&self.bus, self.target.system);
        let now = self.bus.clock().now();
        let (mut d, first) = Download::new(self.target, entry, self.timeout_ns, self.retries, now)?;
        let step = (entry.size / PROGRESS_STEPS).max(1);
        let mut next_report = step;
        let id = entry.id;
        let driven = self
            .drive(&mut incoming, &mut d, first, |d| {
                let p = d.progress();
                if p.received >= next_report && p.received < p.size {
                    next_report = (p.received / step + 1) * step;
                    self.event("progress", id, p, String::new());
                }
            })
            .await;
        let p = d.progress();
        let r = driven.and_then(|()| d.result().cloned().unwrap_or(Err(LogError::LinkDown)));
        match r {
            Ok(()) => Ok((d.into_data().unwrap_or_default(), p)),
            Err(e) => {
                self.event("failed", id, p, e.to_string());
                Err(e)
            }
        }
    }

    /// Downloads `entry` to `path` (its folder created), checks the size on disk, and publishes
    /// "done" with the path.
    pub async fn download_to(&self, entry: &LogEntry, path: &Path) -> Result<PathBuf, LogError> {
        let (bytes, progress) = self.fetch(entry).await?;
        let write_err = |e: std::io::Error| LogError::Write {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        if let Some(dir) = path.parent() {
            tokio::fs::create_dir_all(dir).await.map_err(write_err)?;
        }
        tokio::fs::write(path, &bytes).await.map_err(write_err)?;
        let got = tokio::fs::metadata(path).await.map_err(write_err)?.len();
        if got != u64::from(entry.size) {
            return Err(LogError::SizeMismatch {
                path: path.display().to_string(),
                got,
                expected: entry.size,
            });
        }
        self.event("done", entry.id, progress, path.display().to_string());
        Ok(path.to_path_buf())
    }

    /// The newest log on the vehicle, written to `dir/<name>.ulg`.
    pub async fn archive_newest(
        &self,
        dir: &Path,
        name: &str,
    ) -> Result<(LogEntry, PathBuf), LogError> {
        let entries = self.list().await?;
        let entry = logic::newest(&entries).ok_or(LogError::NoLogs)?;
        let path = dir.join(format!("{name}.ulg"));
        let path = self.download_to(&entry, &path).await?;
        Ok((entry, path))
    }
}

/// A [`LogClient`] on a vehicle link of its own, for when no other link talks to the vehicle
/// (after the flight, or from the command line): one peer at a time, as the SITL vehicle and a
/// serial radio want. [`OwnLink::close`] stops the link.
pub struct OwnLink {
    pub client: LogClient,
    sup: Supervisor,
}

impl std::fmt::Debug for OwnLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OwnLink")
            .field("client", &self.client)
            .finish_non_exhaustive()
    }
}

impl OwnLink {
    pub fn start(bus: &Bus, vehicle: VehicleConfig) -> Self {
        let target = Target {
            system: vehicle.target_system,
            component: vehicle.target_component,
        };
        let (link, handle) = VehicleLink::new(vehicle, Vec::new());
        let link = std::sync::Arc::new(link);
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        sup.spawn(
            "log-link",
            Stage::Link,
            Restart::Backoff,
            false,
            move |ctx| {
                let link = link.clone();
                async move { link.run(ctx).await }
            },
        );
        Self {
            client: LogClient::new(handle, bus.clone(), target),
            sup,
        }
    }

    pub async fn close(self) {
        let _ = self.sup.shutdown(LINK_STOP).await;
    }
}

/// After the flight, when the daemon's own vehicle link has stopped: waits (up to
/// [`DISARM_WAIT`]) for a heartbeat saying the vehicle is disarmed — its logger closes the log at
/// disarming, PX4's SDLOG_MODE 0 — then archives the newest log as `dir/<name>.ulg` over an
/// [`OwnLink`]. What the demo calls after landing.
pub async fn archive_after_flight(
    bus: &Bus,
    vehicle: VehicleConfig,
    dir: &Path,
    name: &str,
) -> Result<(LogEntry, PathBuf), LogError> {
    let system = vehicle.target_system;
    let mut states = bus.subscribe::<VehicleState>();
    let own = OwnLink::start(bus, vehicle);
    let disarmed = tokio::time::timeout(DISARM_WAIT, async {
        while let Ok(s) = states.recv().await {
            if s.msg.system_id == system && !s.msg.armed {
                return true;
            }
        }
        false
    })
    .await;
    let r = match disarmed {
        Ok(true) => own.client.archive_newest(dir, name).await,
        Ok(false) => Err(LogError::LinkDown),
        Err(_) => Err(LogError::StillArmed {
            waited_s: DISARM_WAIT.as_secs(),
        }),
    };
    own.close().await;
    r
}

/// How long [`archive_after_flight`] waits for the disarm: AUTO.LAND from the 2 m of Table 2 at
/// PX4's 0.7 m/s, the land detector and COM_DISARM_LAND take well under this.
pub const DISARM_WAIT: std::time::Duration = std::time::Duration::from_secs(60);

/// How long an own link gets to stop.
const LINK_STOP: std::time::Duration = std::time::Duration::from_secs(2);

#[cfg(test)]
mod tests;
