//! `[supervisor]`: how failed link actors are restarted.
//!
//! A failed link restarts after `restart_initial_backoff_ms`, each further failure multiplies the
//! wait by `restart_backoff_multiplier` up to `restart_max_backoff_ms`, and a link that has run
//! for `restart_reset_after_ms` without failing starts over from the initial backoff.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::check::{Above, Scope};

/// First restart after 200 ms: long enough that a port still closing is free again, short
/// enough that a dropped UDP socket is back before the vehicle's own 1 s heartbeat is missed.
pub const DEFAULT_RESTART_INITIAL_BACKOFF_MS: u64 = 200;
/// At most 10 s between attempts, so an unplugged radio is picked up soon after it returns.
pub const DEFAULT_RESTART_MAX_BACKOFF_MS: u64 = 10_000;
/// Doubling, the usual exponential backoff.
pub const DEFAULT_RESTART_BACKOFF_MULTIPLIER: f64 = 2.0;
/// 30 s of healthy running forgives earlier failures.
pub const DEFAULT_RESTART_RESET_AFTER_MS: u64 = 30_000;

/// The longest any supervisor wait may be: an hour. Beyond it a link is as good as off.
const MAX_BACKOFF_MS: u64 = 3_600_000;

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Wait before the first restart of a failed link, in milliseconds.
    pub restart_initial_backoff_ms: u64,
    /// Upper bound of the wait between restarts, in milliseconds.
    pub restart_max_backoff_ms: u64,
    /// Factor applied to the wait after each further failure.
    pub restart_backoff_multiplier: f64,
    /// Healthy run time after which the backoff starts over, in milliseconds.
    pub restart_reset_after_ms: u64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            restart_initial_backoff_ms: DEFAULT_RESTART_INITIAL_BACKOFF_MS,
            restart_max_backoff_ms: DEFAULT_RESTART_MAX_BACKOFF_MS,
            restart_backoff_multiplier: DEFAULT_RESTART_BACKOFF_MULTIPLIER,
            restart_reset_after_ms: DEFAULT_RESTART_RESET_AFTER_MS,
        }
    }
}

impl SupervisorConfig {
    /// `restart_initial_backoff_ms` as a duration.
    pub fn restart_initial_backoff(&self) -> Duration {
        Duration::from_millis(self.restart_initial_backoff_ms)
    }

    /// `restart_max_backoff_ms` as a duration.
    pub fn restart_max_backoff(&self) -> Duration {
        Duration::from_millis(self.restart_max_backoff_ms)
    }

    /// `restart_reset_after_ms` as a duration.
    pub fn restart_reset_after(&self) -> Duration {
        Duration::from_millis(self.restart_reset_after_ms)
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        // 0 would restart a failing link in a busy loop, and 0 times any factor stays 0.
        scope.range(
            "restart_initial_backoff_ms",
            self.restart_initial_backoff_ms,
            1..=MAX_BACKOFF_MS,
        );
        scope.range(
            "restart_max_backoff_ms",
            self.restart_max_backoff_ms,
            1..=MAX_BACKOFF_MS,
        );
        if self.restart_max_backoff_ms < self.restart_initial_backoff_ms {
            scope.fail(
                "restart_max_backoff_ms",
                format!(
                    "{} is below restart_initial_backoff_ms ({}): the cap must not be less \
                     than the first wait",
                    self.restart_max_backoff_ms, self.restart_initial_backoff_ms
                ),
            );
        }
        scope.range(
            "restart_backoff_multiplier",
            self.restart_backoff_multiplier,
            Above(1.0),
        );
        scope.range(
            "restart_reset_after_ms",
            self.restart_reset_after_ms,
            1..=MAX_BACKOFF_MS,
        );
    }
}
