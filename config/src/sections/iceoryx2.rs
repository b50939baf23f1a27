//! `[iceoryx2]`: zero-copy shared-memory publishing of the vehicle's pose, state and batteries
//! for processes on the same machine (a planner, a display), see `actors/src/iox`.
//!
//! The section is optional: without it nothing is published over iceoryx2 (and nothing is put
//! under `/dev/shm` or `/tmp/iceoryx2`). Service names are `<service_prefix>/<vehicle>/pose`,
//! `.../state` and `.../battery`, `<vehicle>` being `[daemon] vehicle_name`.
//!
//! The quality-of-service keys are the ones a subscriber must agree with when it opens the
//! service: a reader opening with a larger history, buffer or subscriber count than the daemon
//! created is refused by iceoryx2. Known limits: iceoryx2's own global settings (shared-memory
//! root, node naming) are its defaults; no iceoryx2 config file is read.

use serde::{Deserialize, Serialize};

use crate::check::Scope;

/// The first element of every service name: the project's name, as Zenoh's key prefix has it.
pub const DEFAULT_SERVICE_PREFIX: &str = "parcelgcs";
/// A late subscriber gets the newest sample of each service at once: enough for the latest pose
/// or state. Battery samples are one per module, so a late reader gets the rest within a report
/// period (DroneCAN BatteryInfo comes at 1 Hz or more).
pub const DEFAULT_HISTORY_SIZE: usize = 1;
/// 16 samples queued per subscriber: a quarter second of 60 Hz mocap poses (the paper's rate)
/// for a reader that polls at 4 Hz; beyond it the oldest are overwritten (safe overflow), so a
/// slow reader never holds the publisher up.
pub const DEFAULT_SUBSCRIBER_BUFFER: usize = 16;
/// Eight local readers per service: a planner, a display and tools, with room to spare; each one
/// costs the publisher a queue in shared memory.
pub const DEFAULT_MAX_SUBSCRIBERS: usize = 8;
/// iceoryx2's ceiling is far higher; 64 queues per service is past any use beside one vehicle.
pub const MAX_SUBSCRIBERS: usize = 64;
/// Upper bound of history and buffer: 1024 samples (about 17 s of 60 Hz poses).
pub const MAX_QUEUE: usize = 1024;
/// Service names are at most 255 bytes in iceoryx2; the prefix leaves room for the vehicle name
/// (at most 64) and the suffix.
pub const MAX_PREFIX_LEN: usize = 128;

/// `[iceoryx2]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Iceoryx2Config {
    /// The first part of each service name, `/`-separated segments of `[A-Za-z0-9_-]`.
    pub service_prefix: String,
    /// Samples kept for a subscriber that connects late.
    pub history_size: usize,
    /// Samples queued per subscriber before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Subscribers each service admits.
    pub max_subscribers: usize,
}

impl Default for Iceoryx2Config {
    fn default() -> Self {
        Iceoryx2Config {
            service_prefix: DEFAULT_SERVICE_PREFIX.to_owned(),
            history_size: DEFAULT_HISTORY_SIZE,
            subscriber_buffer: DEFAULT_SUBSCRIBER_BUFFER,
            max_subscribers: DEFAULT_MAX_SUBSCRIBERS,
        }
    }
}

impl Iceoryx2Config {
    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        let prefix = &self.service_prefix;
        if prefix.is_empty() {
            scope.fail("service_prefix", "must not be empty");
        } else if prefix.len() > MAX_PREFIX_LEN {
            scope.fail(
                "service_prefix",
                format!(
                    "is {} characters long, at most {MAX_PREFIX_LEN} allowed",
                    prefix.len()
                ),
            );
        } else if prefix.split('/').any(str::is_empty) {
            scope.fail(
                "service_prefix",
                format!("`{prefix}` has an empty segment (a leading, trailing or double `/`)"),
            );
        } else if let Some(bad) = prefix
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/')))
        {
            scope.fail(
                "service_prefix",
                format!("`{prefix}` contains {bad:?}; allowed are ASCII letters, digits, `_`, `-` and `/`"),
            );
        }
        scope.range("history_size", self.history_size, 0..=MAX_QUEUE);
        scope.range("subscriber_buffer", self.subscriber_buffer, 1..=MAX_QUEUE);
        if self.history_size > self.subscriber_buffer {
            scope.fail(
                "history_size",
                format!(
                    "{} is more than subscriber_buffer ({}): a subscriber could not hold the history",
                    self.history_size, self.subscriber_buffer
                ),
            );
        }
        scope.range("max_subscribers", self.max_subscribers, 1..=MAX_SUBSCRIBERS);
    }
}

#[cfg(test)]
mod tests {
    fn errors(text: &str) -> Vec<String> {
        match crate::parse(text, "t.toml") {
            Ok(_) => Vec::new(),
            Err(e) => {
                e.0.iter()
                    .map(|e| format!("{}: {}", e.key, e.message))
                    .collect()
            }
        }
    }

    #[test]
    fn an_empty_section_is_valid_with_every_default() {
        let cfg = crate::parse("[iceoryx2]\n", "t.toml").expect("valid");
        assert_eq!(cfg.iceoryx2, Some(super::Iceoryx2Config::default()));
    }

    #[test]
    fn a_prefix_with_an_empty_segment_or_a_dot_is_refused() {
        for bad in [
            "\"/parcelgcs\"",
            "\"a//b\"",
            "\"a/\"",
            "\"\"",
            "\"a.b\"",
            "\"a b\"",
        ] {
            let e = errors(&format!("[iceoryx2]\nservice_prefix = {bad}\n"));
            assert_eq!(e.len(), 1, "{bad}: {e:?}");
            assert!(e[0].starts_with("iceoryx2.service_prefix: "), "{e:?}");
        }
        assert!(errors("[iceoryx2]\nservice_prefix = \"lab/parcel-gcs_2\"\n").is_empty());
    }

    #[test]
    fn a_history_longer_than_the_subscriber_buffer_is_refused() {
        let e = errors("[iceoryx2]\nhistory_size = 8\nsubscriber_buffer = 4\n");
        assert_eq!(
            e,
            [
                "iceoryx2.history_size: 8 is more than subscriber_buffer (4): a subscriber could \
              not hold the history"
            ]
        );
    }
}
