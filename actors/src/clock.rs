//! The daemon's one clock: a host monotonic clock for every timestamp on the bus, plus the
//! wall-clock time at start, recorded once, to turn monotonic stamps into wall time in the logs.
//!
//! Built on `tokio::time::Instant`, so tests that run with paused tokio time drive it too.

use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::time::Instant;

/// Monotonic nanoseconds since the daemon started.
pub type MonoNs = u64;

#[derive(Debug, Clone, Copy)]
pub struct Clock {
    start: Instant,
    /// Wall time at `start`, nanoseconds since the Unix epoch.
    start_wall_ns: u64,
}

impl Clock {
    pub fn new() -> Self {
        let start_wall_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        Self {
            start: Instant::now(),
            start_wall_ns,
        }
    }

    /// Monotonic nanoseconds since start.
    pub fn now(&self) -> MonoNs {
        self.mono_of(Instant::now())
    }

    /// The monotonic stamp of an instant (saturating at 0 for instants before start).
    pub fn mono_of(&self, at: Instant) -> MonoNs {
        at.saturating_duration_since(self.start).as_nanos() as u64
    }

    /// The instant of a monotonic stamp.
    pub fn instant_of(&self, mono: MonoNs) -> Instant {
        self.start + Duration::from_nanos(mono)
    }

    /// Wall-clock nanoseconds since the Unix epoch of a monotonic stamp.
    pub fn wall_ns(&self, mono: MonoNs) -> u64 {
        self.start_wall_ns.saturating_add(mono)
    }

    pub fn start_wall_ns(&self) -> u64 {
        self.start_wall_ns
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}
