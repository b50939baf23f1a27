//! The operator's side of the bridge, for `parcelgcs remote`: list the vehicles that are up
//! (liveliness), watch their telemetry, send a command, ask for configuration.
//!
//! It opens its own Zenoh session with the operator's Zenoh config (the same JSON5 format, with
//! the operator's user and password and the router's CA), so the router's ACL decides what the
//! operator may do; a refused query ends without a reply and is reported as such.

use std::collections::BTreeMap;
use std::time::Duration;

use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use super::keys;

/// What can go wrong for the operator.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RemoteError {
    #[error("open the zenoh session: {0}")]
    Open(String),
    #[error("zenoh {what}: {detail}")]
    Zenoh { what: &'static str, detail: String },
    #[error(
        "no answer from {key} within {timeout_ms} ms (no such vehicle or command, or refused by the router's access control)"
    )]
    NoReply { key: String, timeout_ms: u64 },
    #[error("{key} answered with an error: {detail}")]
    Refused { key: String, detail: String },
}

/// A vehicle as its liveliness tokens show it.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct VehicleAlive {
    pub name: String,
    /// The daemon's bridge is up.
    pub daemon: bool,
    /// The vehicle's heartbeat is up.
    pub link: bool,
}

/// One telemetry sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Telemetry {
    pub vehicle: String,
    /// The bus topic (`/vehicle/state`).
    pub topic: String,
    /// The declared encoding (`application/json;parcelgcs.VehicleState`).
    pub encoding: String,
    pub json: serde_json::Value,
}

/// An operator's session.
#[derive(Debug)]
pub struct Remote {
    session: zenoh::Session,
}

fn zerr(what: &'static str) -> impl FnOnce(zenoh::Error) -> RemoteError {
    move |e| RemoteError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

impl Remote {
    pub async fn open(config: zenoh::Config) -> Result<Self, RemoteError> {
        let session = zenoh::open(config)
            .await
            .map_err(|e| RemoteError::Open(e.to_string()))?;
        Ok(Self { session })
    }

    /// The vehicles whose daemon or link token is alive now, by name.
    pub async fn vehicles(&self, timeout: Duration) -> Result<Vec<VehicleAlive>, RemoteError> {
        let replies = self
            .session
            .liveliness()
            .get(keys::ALIVE_ALL)
            .timeout(timeout)
            .await
            .map_err(zerr("liveliness query"))?;
        let mut found: BTreeMap<String, VehicleAlive> = BTreeMap::new();
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            let Some((vehicle, what)) = keys::parse_alive(sample.key_expr().as_str()) else {
                continue;
            };
            let entry = found.entry(vehicle.to_owned()).or_insert(VehicleAlive {
                name: vehicle.to_owned(),
                ..VehicleAlive::default()
            });
            match what {
                keys::ALIVE_DAEMON => entry.daemon = true,
                keys::ALIVE_LINK => entry.link = true,
                _ => {}
            }
        }
        Ok(found.into_values().collect())
    }

    /// Waits until the token `parcelgcs/<vehicle>/alive/<what>` (`daemon` or `link`) is alive:
    /// a liveliness subscriber with history, so a token declared before the call counts too.
    pub async fn wait_alive(
        &self,
        vehicle: &str,
        what: &str,
        timeout: Duration,
    ) -> Result<(), RemoteError> {
        let key = format!("{}/{vehicle}/{}/{what}", keys::ROOT, keys::ALIVE);
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .await
            .map_err(zerr("liveliness subscriber"))?;
        let wait = async {
            while let Ok(sample) = sub.recv_async().await {
                if sample.kind() == zenoh::sample::SampleKind::Put {
                    return true;
                }
            }
            false
        };
        match tokio::time::timeout(timeout, wait).await {
            Ok(true) => Ok(()),
            _ => Err(RemoteError::NoReply {
                key,
                timeout_ms: timeout.as_millis() as u64,
            }),
        }
    }

    /// Telemetry of `vehicle` (`*` for every vehicle) on `topic` (a bus topic such as
    /// `/vehicle/state`, or `**` for all).
    pub async fn watch(&self, vehicle: &str, topic: &str) -> Result<Watch, RemoteError> {
        let key = keys::telemetry(vehicle, topic);
        let subscriber = self
            .session
            .declare_subscriber(key)
            .await
            .map_err(zerr("subscribe"))?;
        Ok(Watch { subscriber })
    }

    /// Sends `command` to `vehicle` and returns the reply's JSON (the vehicle's outcome).
    pub async fn command(
        &self,
        vehicle: &str,
        command: &str,
        timeout: Duration,
    ) -> Result<serde_json::Value, RemoteError> {
        self.query(keys::command(vehicle, command), None, timeout)
            .await
    }

    /// A configuration request (`plan`, `gains`, `autotune`, `upload`) with a JSON body.
    pub async fn config(
        &self,
        vehicle: &str,
        request: &str,
        body: &serde_json::Value,
        timeout: Duration,
    ) -> Result<serde_json::Value, RemoteError> {
        self.query(
            keys::config(vehicle, request),
            Some(body.to_string()),
            timeout,
        )
        .await
    }

    async fn query(
        &self,
        key: String,
        body: Option<String>,
        timeout: Duration,
    ) -> Result<serde_json::Value, RemoteError> {
        let mut get = self.session.get(key.clone()).timeout(timeout);
        if let Some(body) = body {
            get = get
                .payload(body)
                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON);
        }
        let replies = get.await.map_err(zerr("query"))?;
        match replies.recv_async().await {
            Ok(reply) => match reply.result() {
                Ok(sample) => Ok(json_of(&sample.payload().to_bytes())),
                Err(e) => Err(RemoteError::Refused {
                    key,
                    detail: String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
                }),
            },
            Err(_) => Err(RemoteError::NoReply {
                key,
                timeout_ms: timeout.as_millis() as u64,
            }),
        }
    }

    pub async fn close(self) -> Result<(), RemoteError> {
        self.session.close().await.map_err(zerr("close"))
    }
}

/// A telemetry subscription.
#[derive(Debug)]
pub struct Watch {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
}

impl Watch {
    /// The next sample; None when the session closed.
    pub async fn next(&mut self) -> Option<Telemetry> {
        loop {
            let sample = self.subscriber.recv_async().await.ok()?;
            let key = sample.key_expr().as_str();
            let Some((vehicle, topic)) = keys::parse_telemetry(key) else {
                continue;
            };
            return Some(Telemetry {
                vehicle: vehicle.to_owned(),
                topic,
                encoding: sample.encoding().to_string(),
                json: json_of(&sample.payload().to_bytes()),
            });
        }
    }
}

/// A payload as JSON; one that is not JSON as a JSON string of its text.
fn json_of(bytes: &[u8]) -> serde_json::Value {
    serde_json::from_slice(bytes)
        .unwrap_or_else(|_| serde_json::Value::String(String::from_utf8_lossy(bytes).into_owned()))
}
