//! `[zenoh]`: the bridge that puts the daemon's bus and commands on a Zenoh network for remote
//! operators (`parcelgcs/<vehicle>/...`).
//!
//! Only what the daemon itself must decide lives here: the session's mode, its endpoints, the
//! name its keys go under, and the path of a Zenoh JSON5 config file that is passed through as it
//! is. Everything else Zenoh offers — user/password authentication, TLS certificates, ACL rules,
//! timeouts, scouting — is written in that file in Zenoh's own format and checked by Zenoh when
//! the session opens, so parcelgcs neither re-implements nor second-guesses it. `mode`,
//! `connect` and `listen` given here override the file's.
//!
//! Known limits: endpoints are checked for their form (`tcp/HOST:PORT` or `tls/HOST:PORT`, the
//! two transports the daemon is built with) but not resolved; the config file is read and
//! checked by Zenoh when the bridge starts, not by `parcelgcs config check`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::{Scope, check_name};

/// The transports the daemon's Zenoh is built with (its `transport_tcp` and `transport_tls`
/// features); an endpoint of any other protocol could never open.
pub const PROTOCOLS: [&str; 2] = ["tcp", "tls"];

/// How the daemon's Zenoh session joins the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// A peer: talks to other peers and routers directly (Zenoh's own default mode).
    #[default]
    Peer,
    /// A client of a router (`zenohd` in the field): all traffic goes through the router, which
    /// is where authentication and ACL are enforced.
    Client,
}

impl ZenohMode {
    /// The mode's name in a Zenoh config (`"peer"`, `"client"`).
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

/// `[zenoh]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// `"peer"` or `"client"`; the config file's mode (else Zenoh's default, peer) when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mode: Option<ZenohMode>,
    /// Endpoints to connect to, e.g. `tls/router.local:7447`.
    pub connect: Vec<String>,
    /// Endpoints to listen on (a peer that others connect to), e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// A Zenoh JSON5 config file passed through (authentication, TLS, ACL, timeouts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config_file: Option<PathBuf>,
    /// The name the keys go under (`parcelgcs/<vehicle_name>/...`); `[daemon].vehicle_name`
    /// when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vehicle_name: Option<String>,
}

impl ZenohConfig {
    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        for (i, endpoint) in self.connect.iter().enumerate() {
            if let Err(e) = check_endpoint(endpoint) {
                scope.element("connect", i).fail("", e);
            }
        }
        for (i, endpoint) in self.listen.iter().enumerate() {
            if let Err(e) = check_endpoint(endpoint) {
                scope.element("listen", i).fail("", e);
            }
        }
        if self.mode == Some(ZenohMode::Client)
            && self.connect.is_empty()
            && self.config_file.is_none()
        {
            scope.fail(
                "connect",
                "a client needs a router to connect to: give `connect` or a `config_file` that \
                 has one",
            );
        }
        if let Some(path) = &self.config_file {
            // Not opened here: `config check` may run on another machine than the daemon.
            if path.as_os_str().is_empty() {
                scope.fail("config_file", "must not be empty");
            }
        }
        if let Some(name) = &self.vehicle_name {
            check_name(scope, "vehicle_name", name);
        }
    }
}

/// An endpoint's form: `PROTO/HOST:PORT` with PROTO one of [`PROTOCOLS`], optionally followed by
/// Zenoh's `?`/`#` metadata and configuration suffixes.
pub fn check_endpoint(endpoint: &str) -> Result<(), String> {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return Err(format!(
            "`{endpoint}` is not an endpoint: write PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447"
        ));
    };
    if !PROTOCOLS.contains(&proto) {
        return Err(format!(
            "`{endpoint}`: protocol `{proto}` is not built in, allowed are `tcp` and `tls`"
        ));
    }
    let address = rest.split(['?', '#']).next().unwrap_or_default();
    let Some((host, port)) = address.rsplit_once(':') else {
        return Err(format!("`{endpoint}` has no port (HOST:PORT)"));
    };
    if host.is_empty() || host == "[]" {
        return Err(format!("`{endpoint}` has no host"));
    }
    if port.parse::<u16>().is_err() {
        return Err(format!("`{endpoint}`: `{port}` is not a port number"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tcp_and_tls_endpoints_with_a_host_and_port_are_accepted() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tls/router.local:7447",
            "tcp/[::1]:0",
            "tls/localhost:7447?iface=lo",
        ] {
            assert_eq!(check_endpoint(e), Ok(()), "{e}");
        }
    }

    #[test]
    fn a_client_without_a_router_and_a_bad_endpoint_are_both_reported_by_key() {
        let text = "[zenoh]\nmode = \"client\"\nlisten = [\"udp/0.0.0.0:7447\"]\n";
        let errors = crate::parse(text, "z.toml").unwrap_err();
        let keys: Vec<&str> = errors.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, ["zenoh.connect", "zenoh.listen[0]"], "{errors}");
        let ok = "[zenoh]\nmode = \"client\"\nconnect = [\"tls/127.0.0.1:7447\"]\n";
        let cfg = crate::parse(ok, "z.toml").unwrap();
        assert_eq!(cfg.zenoh.and_then(|z| z.mode), Some(ZenohMode::Client));
    }

    #[test]
    fn endpoints_of_other_transports_or_without_a_port_are_refused() {
        for e in [
            "udp/127.0.0.1:7447",
            "127.0.0.1:7447",
            "tcp/127.0.0.1",
            "tcp/:7447",
            "tcp/host:http",
        ] {
            assert!(check_endpoint(e).is_err(), "{e}");
        }
    }
}
