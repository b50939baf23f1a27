//! The running daemon's local control endpoint: a Unix domain socket (path from the config's
//! `[control]` section) speaking JSON lines — one [`ControlRequest`] per line in, one
//! [`ControlResponse`] per line out, in order, on as many connections as clients open. It is how
//! `parcelgcs configure` reaches the configurator of a running `parcelgcs run`.
//!
//! Why a Unix socket: local only by construction (no port to firewall), and the file's
//! permissions say who may reconfigure the vehicle (the socket is made owner-only, 0600).
//!
//! Known limits: a line is at most [`MAX_LINE`] bytes; requests of one connection are served one
//! after the other (and all connections share the one configurator actor).

use std::io;
use std::path::{Path, PathBuf};

use parcelgcs_airframe::export::px4::ParamValue;
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tracing::{debug, info, warn};

use super::{
    ConfigError, ConfiguratorHandle, ConfigureReport, ConfigureRequest, Gains, ParcelSpec,
    PlanSummary, UploadReport,
};

/// 1 MiB per line: a configure report with 16 rotors and every file path is about 40 kB.
pub const MAX_LINE: usize = 1 << 20;

/// A request, tagged by `op`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum ControlRequest {
    /// Is a daemon there? Answered with [`ControlResponse::Pong`].
    Ping,
    Plan {
        parcel: ParcelSpec,
    },
    LookupGains {
        parcel: ParcelSpec,
    },
    Autotune {
        parcel: ParcelSpec,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rule: Option<String>,
    },
    Upload {
        params: Vec<(String, ParamValue)>,
    },
    Configure(ConfigureRequest),
}

/// A response, tagged by `result`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "snake_case")]
pub enum ControlResponse {
    Pong { version: String },
    Plan { plan: PlanSummary },
    Gains { gains: Gains },
    Uploaded { report: UploadReport },
    Configured { report: Box<ConfigureReport> },
    Error { error: String },
}

/// The daemon's version, as `Pong` reports it.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

async fn answer(handle: &ConfiguratorHandle, request: ControlRequest) -> ControlResponse {
    let err = |e: ConfigError| ControlResponse::Error {
        error: e.to_string(),
    };
    match request {
        ControlRequest::Ping => ControlResponse::Pong {
            version: VERSION.into(),
        },
        ControlRequest::Plan { parcel } => handle
            .plan(parcel)
            .await
            .map_or_else(err, |plan| ControlResponse::Plan { plan }),
        ControlRequest::LookupGains { parcel } => handle
            .lookup_gains(parcel)
            .await
            .map_or_else(err, |gains| ControlResponse::Gains { gains }),
        ControlRequest::Autotune { parcel, rule } => handle
            .autotune(parcel, rule.as_deref())
            .await
            .map_or_else(err, |gains| ControlResponse::Gains { gains }),
        ControlRequest::Upload { params } => handle
            .upload(params)
            .await
            .map_or_else(err, |report| ControlResponse::Uploaded { report }),
        ControlRequest::Configure(req) => {
            handle
                .configure(req)
                .await
                .map_or_else(err, |report| ControlResponse::Configured {
                    report: Box::new(report),
                })
        }
    }
}

/// Why the endpoint cannot be bound.
#[derive(Debug, thiserror::Error)]
pub enum BindError {
    #[error("another daemon already listens on {path}")]
    InUse { path: PathBuf },
    #[error("cannot create {dir}: {source}")]
    Dir { dir: PathBuf, source: io::Error },
    #[error("cannot bind {path}: {source}")]
    Bind { path: PathBuf, source: io::Error },
}

/// Binds the socket at `path`. A socket file nobody listens on (left by a killed daemon) is
/// replaced; one a live daemon listens on is not.
pub async fn bind(path: &Path) -> Result<UnixListener, BindError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| BindError::Dir {
            dir: dir.to_path_buf(),
            source,
        })?;
    }
    if path.exists() {
        if UnixStream::connect(path).await.is_ok() {
            return Err(BindError::InUse {
                path: path.to_path_buf(),
            });
        }
        let _ = std::fs::remove_file(path);
    }
    let listener = UnixListener::bind(path).map_err(|source| BindError::Bind {
        path: path.to_path_buf(),
        source,
    })?;
    // Owner-only: whoever can write the socket can reconfigure the vehicle.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600));
    }
    Ok(listener)
}

/// Serves connections on `listener` until `cancel`, then removes the socket file at `path`.
pub async fn serve(
    listener: UnixListener,
    path: PathBuf,
    handle: ConfiguratorHandle,
    cancel: CancellationToken,
) {
    info!(socket = %path.display(), "control endpoint listening");
    let tracker = TaskTracker::new();
    loop {
        tokio::select! {
            _ = cancel.cancelled() => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => {
                    let handle = handle.clone();
                    let cancel = cancel.clone();
                    tracker.spawn(async move {
                        tokio::select! {
                            _ = cancel.cancelled() => {}
                            r = connection(stream, &handle) => if let Err(e) = r {
                                debug!("control connection ended: {e}");
                            },
                        }
                    });
                }
                Err(e) => warn!("control endpoint accept: {e}"),
            },
        }
    }
    tracker.close();
    tracker.wait().await;
    let _ = std::fs::remove_file(&path);
}

async fn connection(stream: UnixStream, handle: &ConfiguratorHandle) -> io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut read = BufReader::new(read);
    let mut line = Vec::new();
    loop {
        line.clear();
        let n = (&mut read)
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', &mut line)
            .await?;
        if n == 0 {
            return Ok(());
        }
        let response = if line.len() > MAX_LINE {
            let r = ControlResponse::Error {
                error: format!("request longer than {MAX_LINE} bytes"),
            };
            write_line(&mut write, &r).await?;
            return Ok(());
        } else {
            match serde_json::from_slice::<ControlRequest>(&line) {
                Ok(request) => answer(handle, request).await,
                Err(e) => ControlResponse::Error {
                    error: format!("bad request: {e}"),
                },
            }
        };
        write_line(&mut write, &response).await?;
    }
}

async fn write_line(
    write: &mut tokio::net::unix::OwnedWriteHalf,
    response: &ControlResponse,
) -> io::Result<()> {
    let mut text = serde_json::to_vec(response).map_err(io::Error::other)?;
    text.push(b'\n');
    write.write_all(&text).await?;
    write.flush().await
}

/// Why a client request failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(
        "no daemon listens at {path}: no such socket (start `parcelgcs run` with a [control] \
         section, or pass --socket)"
    )]
    NoSocket { path: PathBuf },
    #[error("no daemon listens at {path}: connection refused (a stale socket of a stopped daemon)")]
    Refused { path: PathBuf },
    #[error("cannot connect to {path}: {source}")]
    Connect { path: PathBuf, source: io::Error },
    #[error("control connection to {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("the daemon closed the connection without answering")]
    NoAnswer,
    #[error("the daemon's answer is not a response: {0}")]
    BadAnswer(serde_json::Error),
}

/// Sends one request to the daemon at `path` and waits for its response.
pub async fn request(
    path: &Path,
    request: &ControlRequest,
) -> Result<ControlResponse, ClientError> {
    let stream = UnixStream::connect(path)
        .await
        .map_err(|source| match source.kind() {
            io::ErrorKind::NotFound => ClientError::NoSocket {
                path: path.to_path_buf(),
            },
            io::ErrorKind::ConnectionRefused => ClientError::Refused {
                path: path.to_path_buf(),
            },
            _ => ClientError::Connect {
                path: path.to_path_buf(),
                source,
            },
        })?;
    let io_err = |source| ClientError::Io {
        path: path.to_path_buf(),
        source,
    };
    let (read, mut write) = stream.into_split();
    let mut text = serde_json::to_vec(request).map_err(|e| io_err(io::Error::other(e)))?;
    text.push(b'\n');
    write.write_all(&text).await.map_err(io_err)?;
    write.flush().await.map_err(io_err)?;
    let mut read = BufReader::new(read);
    let mut line = Vec::new();
    let n = (&mut read)
        .take(MAX_LINE as u64 * 64)
        .read_until(b'\n', &mut line)
        .await
        .map_err(io_err)?;
    if n == 0 {
        return Err(ClientError::NoAnswer);
    }
    serde_json::from_slice(&line).map_err(ClientError::BadAnswer)
}
