//! The daemon's configuration: one TOML file with a section per actor.
//!
//! Owns the serde structs (every one `deny_unknown_fields`, units in key names, durations as
//! integers such as `link_timeout_ms`), the typed values that strings become when loaded
//! ([`MavAddress`]), and [`Config::validate`], the typed checks (ranges, names, cross-section
//! rules, two actors claiming one port or device) kept apart from the serde structs as dora
//! keeps `validate.rs` apart from its descriptor.
//!
//! [`parse`] and [`load`] refuse a bad file with *every* error they can find, each placed by its
//! key path and line (`sitl.toml:12: route[0].address: invalid address: ...`): all TOML syntax
//! errors; then all serde errors (unknown key, wrong type, invalid address, missing required
//! key; see `source.rs` for how serde is made to go on past the first); then all violations of
//! `validate`. Nothing starts on a refused file.
//!
//! Example files live in `config/examples/`; the reference of every key is `docs/config.md`,
//! kept in sync with these structs by `tests/reference.rs`.
//!
//! Known limits: after a TOML syntax error only syntax errors are reported (a tree recovered
//! from broken text gives misleading follow-on errors). A missing required key is stood in for
//! (see `STAND_INS`) so the rest of its table is still validated; one without a stand-in hides
//! the validate errors of the rest of its table, whose typed value cannot be built.

mod address;
mod check;
mod error;
pub mod sections;
mod source;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use address::{AddressError, MavAddress, Protocol, Resource};
pub use check::Claim;
pub use error::{ConfigError, ConfigErrors, Violation};
pub use sections::Iceoryx2Config;
pub use sections::{
    BatteryAction, BatteryConfig, BatteryModuleConfig, BodySelector, CanAddress, CanAddressError,
    Compression, DaemonConfig, McapConfig, MocapConfig, MocapMode, OdometryFrame, RerunConfig,
    RouteConfig, RtkConfig, RtkSource, RtkSourceError, SigningConfig, SigningKeyError, Stamping,
    SupervisorConfig, UpAxis, VehicleConfig,
};
pub use sections::{ControlConfig, control::default_socket_path};
pub use sections::{OffboardAbort, OffboardConfig, OffboardEngage};
pub use sections::{ZenohConfig, ZenohMode};

use check::Scope;
use source::Source;

/// The whole config file. Every section is optional; an empty file is a valid config that runs
/// the loggers and no vehicle link.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `[daemon]`.
    pub daemon: DaemonConfig,
    /// `[supervisor]`.
    pub supervisor: SupervisorConfig,
    /// `[vehicle]`: no vehicle link when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<VehicleConfig>,
    /// `[[route]]`: GCS endpoints sharing the vehicle link.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub route: Vec<RouteConfig>,
    /// `[mcap]`.
    pub mcap: McapConfig,
    /// `[rerun]`.
    pub rerun: RerunConfig,
    /// `[battery]`: no battery actor when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub battery: Option<BatteryConfig>,
    /// `[mocap]`: no mocap actor when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mocap: Option<MocapConfig>,
    /// `[rtk]`: no RTK correction relay when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtk: Option<RtkConfig>,
    /// `[offboard]`: no offboard actor when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offboard: Option<OffboardConfig>,
    /// `[zenoh]`: no Zenoh bridge when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zenoh: Option<ZenohConfig>,
    /// `[iceoryx2]`: no shared-memory publishing when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iceoryx2: Option<Iceoryx2Config>,
    /// `[control]`: no local control endpoint (`parcelgcs configure`) when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlConfig>,
}

/// Values put in for required keys that are missing, only so that the rest of their section
/// can still be built and validated (the file is refused all the same, for the missing key).
/// They claim no resource and collide with no real value: an address that only sends, a name
/// that no valid name equals. A required key without a stand-in here costs its whole table's
/// validation instead, which is the fallback for new sections.
const STAND_INS: &[(&str, &str)] = &[
    ("vehicle.address", "udpout:127.0.0.1:9"),
    (
        "vehicle.signing.key_hex",
        "1111111111111111111111111111111111111111111111111111111111111111",
    ),
    ("route[].name", "<missing>"),
    ("route[].address", "udpout:127.0.0.1:9"),
];

/// Reads, parses and validates a config file; the origin in errors is the path as given.
pub fn load(path: &Path) -> Result<Config, ConfigErrors> {
    let origin = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => parse(&text, &origin),
        Err(e) => Err(ConfigErrors(vec![ConfigError {
            origin,
            key: String::new(),
            line: None,
            message: format!("cannot read the config file: {e}"),
        }])),
    }
}

/// Parses and validates config text; `origin` names it in errors (a path, or `<stdin>`).
pub fn parse(text: &str, origin: &str) -> Result<Config, ConfigErrors> {
    let source = Source::parse(text, origin).map_err(ConfigErrors)?;
    let recovered = source.deserialize::<Config>(STAND_INS);
    let (config, mut errors) = (recovered.value, recovered.errors);
    if let Some(config) = &config {
        for violation in config.validate() {
            // A stand-in's own violations say nothing about the file.
            if recovered.stood_in.contains(&violation.key) {
                continue;
            }
            errors.push(ConfigError {
                origin: source.origin().to_owned(),
                line: source.line_of(&violation.key),
                key: violation.key,
                message: violation.message,
            });
        }
    }
    match config {
        Some(config) if errors.is_empty() => Ok(config),
        _ => {
            // In the order of the text; errors that cannot be placed last.
            errors.sort_by(|a, b| {
                (a.line.is_none(), a.line, &a.key).cmp(&(b.line.is_none(), b.line, &b.key))
            });
            Err(ConfigErrors(errors))
        }
    }
}

impl Config {
    /// Every rule the typed config breaks, by key path. Adding a section adds one line here.
    pub fn validate(&self) -> Vec<Violation> {
        let mut out = Vec::new();
        self.daemon.validate(&mut Scope::new("daemon", &mut out));
        self.supervisor
            .validate(&mut Scope::new("supervisor", &mut out));
        if let Some(vehicle) = &self.vehicle {
            vehicle.validate(&mut Scope::new("vehicle", &mut out));
        }
        self.validate_routes(&mut Scope::new("", &mut out));
        self.mcap.validate(&mut Scope::new("mcap", &mut out));
        self.rerun.validate(&mut Scope::new("rerun", &mut out));
        if let Some(battery) = &self.battery {
            battery.validate(&mut Scope::new("battery", &mut out));
        }
        if let Some(mocap) = &self.mocap {
            mocap.validate(&mut Scope::new("mocap", &mut out));
        }
        if let Some(rtk) = &self.rtk {
            rtk.validate(&mut Scope::new("rtk", &mut out));
        }
        if let Some(offboard) = &self.offboard {
            offboard.validate(&mut Scope::new("offboard", &mut out));
        }
        if let Some(zenoh) = &self.zenoh {
            zenoh.validate(&mut Scope::new("zenoh", &mut out));
        }
        if let Some(iox) = &self.iceoryx2 {
            iox.validate(&mut Scope::new("iceoryx2", &mut out));
        }
        if let Some(control) = &self.control {
            control.validate(&mut Scope::new("control", &mut out));
        }
        self.validate_claims(&mut out);
        out
    }

    fn validate_routes(&self, scope: &mut Scope<'_>) {
        for (i, route) in self.route.iter().enumerate() {
            let mut at = scope.element("route", i);
            route.validate(&mut at);
            if self.vehicle.is_none() {
                at.fail(
                    "",
                    "a route forwards the vehicle's traffic, but no valid [vehicle] section \
                     is configured",
                );
            }
            if let Some(first) = self.route[..i].iter().position(|r| r.name == route.name) {
                at.fail(
                    "name",
                    format!(
                        "route name `{}` is already used by route[{first}]",
                        route.name
                    ),
                );
            }
        }
    }

    /// Every exclusive resource the config claims, by the key that claims it. Adding a section
    /// that listens on a port or opens a device adds its addresses here.
    pub fn claims(&self) -> Vec<Claim> {
        let mut addresses: Vec<(String, &MavAddress)> = Vec::new();
        if let Some(vehicle) = &self.vehicle {
            addresses.push(("vehicle.address".to_owned(), &vehicle.address));
        }
        for (i, route) in self.route.iter().enumerate() {
            addresses.push((format!("route[{i}].address"), &route.address));
        }
        let mut claims: Vec<Claim> = addresses
            .into_iter()
            .flat_map(|(key, address)| {
                address.resources().into_iter().map(move |resource| Claim {
                    key: key.clone(),
                    value: address.to_string(),
                    resource,
                })
            })
            .collect();
        if let Some(battery) = &self.battery {
            claims.extend(battery.can.resources().into_iter().map(|resource| Claim {
                key: "battery.can".to_owned(),
                value: battery.can.to_string(),
                resource,
            }));
        }
        if let Some(mocap) = &self.mocap {
            claims.extend(mocap.resources().into_iter().map(|resource| Claim {
                key: "mocap.data_port".to_owned(),
                value: mocap.data_port.to_string(),
                resource,
            }));
        }
        if let Some(rtk) = &self.rtk {
            claims.extend(rtk.source.resources().into_iter().map(|resource| Claim {
                key: "rtk.source".to_owned(),
                value: rtk.source.to_string(),
                resource,
            }));
        }
        claims
    }

    /// Two claims on one resource: the later key in the file is the one reported.
    fn validate_claims(&self, out: &mut Vec<Violation>) {
        let claims = self.claims();
        for (i, later) in claims.iter().enumerate() {
            if let Some(first) = claims[..i]
                .iter()
                .find(|c| c.resource.conflicts_with(&later.resource))
            {
                out.push(Violation {
                    key: later.key.clone(),
                    message: format!(
                        "`{}` claims {}, which {} already claims (`{}`)",
                        later.value, later.resource, first.key, first.value
                    ),
                });
            }
        }
    }

    /// The resolved config as TOML, every default filled in, for `parcelgcs config check`.
    ///
    /// The signing key is replaced by `<redacted>`, since this text goes to terminals and logs;
    /// the output therefore parses again only without `[vehicle.signing]`.
    pub fn to_toml_string(&self) -> String {
        let mut shown = self.clone();
        if let Some(signing) = shown.vehicle.as_mut().and_then(|v| v.signing.as_mut()) {
            signing.key_hex = "<redacted>".to_owned();
        }
        match toml::to_string(&shown) {
            Ok(text) => text,
            // Only reachable for a hand-built config: a parsed one holds nothing TOML cannot
            // write (TOML integers are i64 and every path came from a TOML string).
            Err(e) => format!("# this config cannot be written as toml: {e}\n"),
        }
    }
}

/// The reference of every key, as `docs/config.md` has it (for `parcelgcs config reference`).
pub fn reference_markdown() -> String {
    include_str!("../../docs/config.md").to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stand_in_is_a_well_formed_value_that_claims_nothing() {
        let value = |key: &str| {
            STAND_INS
                .iter()
                .find(|(k, _)| *k == key)
                .map(|(_, v)| *v)
                .unwrap()
        };
        let text = format!(
            "[vehicle]\naddress = \"{}\"\n[vehicle.signing]\nkey_hex = \"{}\"\n\
             [[route]]\nname = \"{}\"\naddress = \"{}\"\n",
            value("vehicle.address"),
            value("vehicle.signing.key_hex"),
            value("route[].name"),
            value("route[].address"),
        );
        let errors = parse(&text, "stand-ins").unwrap_err();
        let keys: Vec<&str> = errors.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            ["route[0].name"],
            "only the name is refused, which keeps it from equalling a real one: {errors}"
        );
        assert_eq!(STAND_INS.len(), 4, "each stand-in is checked above");
        let config = Config {
            vehicle: Some(VehicleConfig::new(
                value("vehicle.address").parse().unwrap(),
            )),
            ..Config::default()
        };
        assert!(
            config.claims().is_empty(),
            "a stand-in address claims nothing"
        );
    }
}
