//! Configuration and tuning on demand through the configurator (`actors/src/configurator`):
//! the queryables `parcelgcs/<vehicle>/config/{plan,gains,autotune,upload}`.
//!
//! | request | query payload (JSON) | reply (JSON) |
//! |---|---|---|
//! | `plan` | a parcel spec (`{"platform": "A"}`, or dimensions, mass, material, CoG) | the planner's drone in brief and `plan.json` |
//! | `gains` | a parcel spec | the gains database's interpolated roll/pitch rate gains and its confidence |
//! | `autotune` | a parcel spec; selector parameter `rule` (`classic`, `some-overshoot`, `no-overshoot`) | a fresh Ziegler–Nichols tune in simulation, validated |
//! | `upload` | `[[name, {"Int": n} or {"Real": x}], ...]` | one verdict per parameter, each read back from the vehicle |
//!
//! A request the configurator refuses (a bad parcel, no vehicle for an upload, gains outside
//! the database's hull) is a Zenoh error reply carrying the configurator's reason.

use parcelgcs_airframe::export::px4::ParamValue;

use crate::configurator::{ConfigError, ConfiguratorHandle, ParcelSpec};

/// A configuration request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigRequest {
    Plan,
    Gains,
    Autotune,
    Upload,
}

impl ConfigRequest {
    pub const ALL: [ConfigRequest; 4] = [
        ConfigRequest::Plan,
        ConfigRequest::Gains,
        ConfigRequest::Autotune,
        ConfigRequest::Upload,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ConfigRequest::Plan => "plan",
            ConfigRequest::Gains => "gains",
            ConfigRequest::Autotune => "autotune",
            ConfigRequest::Upload => "upload",
        }
    }

    pub fn parse(name: &str) -> Option<ConfigRequest> {
        ConfigRequest::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The reply's schema name (the configurator's types).
    pub fn schema(self) -> &'static str {
        match self {
            ConfigRequest::Plan => "parcelgcs.PlanSummary",
            ConfigRequest::Gains | ConfigRequest::Autotune => "parcelgcs.Gains",
            ConfigRequest::Upload => "parcelgcs.UploadReport",
        }
    }
}

/// Why a configuration request got no result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigRequestError {
    #[error("unknown configuration request `{name}`; known are plan, gains, autotune, upload")]
    Unknown { name: String },
    #[error("this daemon runs no configurator")]
    NoConfigurator,
    #[error("`{request}`: the payload is not {expected}: {detail}")]
    BadPayload {
        request: &'static str,
        expected: &'static str,
        detail: String,
    },
    #[error("`{request}`: {error}")]
    Refused {
        request: &'static str,
        error: ConfigError,
    },
}

fn payload<T: serde::de::DeserializeOwned>(
    request: ConfigRequest,
    expected: &'static str,
    body: &[u8],
) -> Result<T, ConfigRequestError> {
    serde_json::from_slice(body).map_err(|e| ConfigRequestError::BadPayload {
        request: request.name(),
        expected,
        detail: e.to_string(),
    })
}

/// Carries out `name` with the query's payload and `rule` parameter; the reply's JSON.
pub async fn execute(
    configurator: Option<&ConfiguratorHandle>,
    name: &str,
    body: &[u8],
    rule: Option<&str>,
) -> Result<(ConfigRequest, serde_json::Value), ConfigRequestError> {
    let request = ConfigRequest::parse(name).ok_or_else(|| ConfigRequestError::Unknown {
        name: name.to_owned(),
    })?;
    let handle = configurator.ok_or(ConfigRequestError::NoConfigurator)?;
    let refused = |error| ConfigRequestError::Refused {
        request: request.name(),
        error,
    };
    const SPEC: &str = "a parcel spec";
    let value = match request {
        ConfigRequest::Plan => {
            let spec: ParcelSpec = payload(request, SPEC, body)?;
            serde_json::to_value(handle.plan(spec).await.map_err(refused)?)
        }
        ConfigRequest::Gains => {
            let spec: ParcelSpec = payload(request, SPEC, body)?;
            serde_json::to_value(handle.lookup_gains(spec).await.map_err(refused)?)
        }
        ConfigRequest::Autotune => {
            let spec: ParcelSpec = payload(request, SPEC, body)?;
            serde_json::to_value(handle.autotune(spec, rule).await.map_err(refused)?)
        }
        ConfigRequest::Upload => {
            let params: Vec<(String, ParamValue)> =
                payload(request, "a list of [name, value] pairs", body)?;
            serde_json::to_value(handle.upload(params).await.map_err(refused)?)
        }
    };
    // Serializing the configurator's plain data types cannot fail; Null if it ever did.
    Ok((request, value.unwrap_or(serde_json::Value::Null)))
}
