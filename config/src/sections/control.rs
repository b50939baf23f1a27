//! `[control]`: the running daemon's local control endpoint — a Unix domain socket speaking JSON
//! lines, through which `parcelgcs configure` reaches the configurator (plan, gains, files and a
//! verified parameter upload to the vehicle). Without this section the daemon has no endpoint.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::Scope;

/// Per-parcel folders go under `parcels/` in the working directory unless told otherwise.
pub const DEFAULT_OUTPUT_DIR: &str = "parcels";
/// 1 s per PARAM_SET / PARAM_REQUEST_READ attempt: about 25 round trips of a 57600-baud radio.
pub const DEFAULT_UPLOAD_TIMEOUT_MS: u64 = 1000;
/// 3 repeats of an unanswered parameter message before the next step.
pub const DEFAULT_UPLOAD_RETRIES: u32 = 3;
/// `sun_path` holds 108 bytes on Linux, the terminating NUL included.
pub const MAX_SOCKET_PATH_BYTES: usize = 107;

/// `[control]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// The socket's path; `$XDG_RUNTIME_DIR/parcelgcs-<vehicle_name>.sock` when absent
    /// (`/tmp/parcelgcs-<vehicle_name>.sock` without `XDG_RUNTIME_DIR`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub socket: Option<PathBuf>,
    /// Root of the configurator's per-parcel folders.
    pub output_dir: PathBuf,
    /// The gains database file; the one shipped with parcelgcs when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gains_db: Option<PathBuf>,
    /// Wait for the vehicle's answer to a parameter message before repeating it, milliseconds.
    pub upload_timeout_ms: u64,
    /// Repeats of an unanswered parameter message.
    pub upload_retries: u32,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            socket: None,
            output_dir: PathBuf::from(DEFAULT_OUTPUT_DIR),
            gains_db: None,
            upload_timeout_ms: DEFAULT_UPLOAD_TIMEOUT_MS,
            upload_retries: DEFAULT_UPLOAD_RETRIES,
        }
    }
}

/// The socket a daemon named `vehicle_name` listens on when `[control]` gives no path.
pub fn default_socket_path(vehicle_name: &str) -> PathBuf {
    let dir = std::env::var_os("XDG_RUNTIME_DIR")
        .filter(|d| !d.is_empty())
        .map_or_else(std::env::temp_dir, PathBuf::from);
    dir.join(format!("parcelgcs-{vehicle_name}.sock"))
}

impl ControlConfig {
    /// The socket path, the default filled in.
    pub fn socket_path(&self, vehicle_name: &str) -> PathBuf {
        self.socket
            .clone()
            .unwrap_or_else(|| default_socket_path(vehicle_name))
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        if let Some(s) = &self.socket {
            let len = s.as_os_str().len();
            if len == 0 {
                scope.fail("socket", "must not be empty (leave it out for the default)");
            } else if len > MAX_SOCKET_PATH_BYTES {
                scope.fail(
                    "socket",
                    format!(
                        "is {len} bytes, a Unix socket path holds at most {MAX_SOCKET_PATH_BYTES}"
                    ),
                );
            }
        }
        if self.output_dir.as_os_str().is_empty() {
            scope.fail(
                "output_dir",
                "must not be empty (write \".\" for the working directory)",
            );
        }
        if self
            .gains_db
            .as_ref()
            .is_some_and(|p| p.as_os_str().is_empty())
        {
            scope.fail(
                "gains_db",
                "must not be empty (leave it out for the shipped one)",
            );
        }
        scope.range("upload_timeout_ms", self.upload_timeout_ms, 10..=60_000);
        scope.range("upload_retries", self.upload_retries, 0..=20);
    }
}
