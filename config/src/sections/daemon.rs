//! `[daemon]`: who this daemon is and how long it may take to stop.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::check::{Scope, check_name};

/// The first drone of a fleet; the name goes into log file names and, later, Zenoh keys.
pub const DEFAULT_VEHICLE_NAME: &str = "parcel1";
/// Time from SIGINT/SIGTERM to a forced exit. 3 s lets the MCAP and Rerun loggers write their
/// last chunk and summary (the ordered shutdown) without making an operator wait.
pub const DEFAULT_SHUTDOWN_DEADLINE_MS: u64 = 3000;

/// `[daemon]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// The vehicle this daemon speaks for: a-z, 0-9, `_`, `-`.
    pub vehicle_name: String,
    /// Deadline for the ordered shutdown, in milliseconds.
    pub shutdown_deadline_ms: u64,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            vehicle_name: DEFAULT_VEHICLE_NAME.to_owned(),
            shutdown_deadline_ms: DEFAULT_SHUTDOWN_DEADLINE_MS,
        }
    }
}

impl DaemonConfig {
    /// `shutdown_deadline_ms` as a duration.
    pub fn shutdown_deadline(&self) -> Duration {
        Duration::from_millis(self.shutdown_deadline_ms)
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        check_name(scope, "vehicle_name", &self.vehicle_name);
        // Below 100 ms a logger cannot finalize a file; above a minute the daemon looks hung.
        scope.range(
            "shutdown_deadline_ms",
            self.shutdown_deadline_ms,
            100..=60_000,
        );
    }
}
