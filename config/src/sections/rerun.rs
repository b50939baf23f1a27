//! `[rerun]`: the Rerun recording of every run, and optionally a live viewer.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::Scope;

/// Recordings go beside the MCAP files by default.
pub const DEFAULT_DIR: &str = "logs";
/// 16384 messages between the bus and the recording stream. Rerun batches on its own thread,
/// so this only has to cover the bursts; a quarter of the MCAP logger's depth since Rerun gets
/// decoded values, not raw frames as well.
pub const DEFAULT_QUEUE_DEPTH: usize = 16384;
/// The schemes Rerun's gRPC client accepts for a viewer or server.
pub const URL_SCHEMES: [&str; 2] = ["rerun+http://", "rerun+https://"];

/// `[rerun]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RerunConfig {
    /// Whether the Rerun logger runs.
    pub enabled: bool,
    /// Folder for the `.rrd` recording of each run.
    pub dir: PathBuf,
    /// A live viewer to stream to as well, e.g. `rerun+http://127.0.0.1:9876/proxy` (what
    /// `rerun` listens on by default); none when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub connect_url: Option<String>,
    /// Messages buffered between the bus and the recording; beyond it they are dropped and
    /// counted.
    pub queue_depth: usize,
}

impl Default for RerunConfig {
    fn default() -> Self {
        RerunConfig {
            enabled: true,
            dir: PathBuf::from(DEFAULT_DIR),
            connect_url: None,
            queue_depth: DEFAULT_QUEUE_DEPTH,
        }
    }
}

impl RerunConfig {
    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        if self.dir.as_os_str().is_empty() {
            scope.fail(
                "dir",
                "must not be empty (write \".\" for the working directory)",
            );
        }
        if let Some(url) = &self.connect_url {
            match URL_SCHEMES.iter().find_map(|s| url.strip_prefix(s)) {
                None => scope.fail(
                    "connect_url",
                    format!("`{url}` must start with `rerun+http://` or `rerun+https://`"),
                ),
                Some("") => scope.fail("connect_url", format!("`{url}` has no host")),
                Some(_) => {}
            }
        }
        scope.range("queue_depth", self.queue_depth, 1024..);
    }
}
