//! The Zenoh session's config from `[zenoh]`: the pass-through JSON5 file (authentication, TLS,
//! ACL, timeouts — Zenoh's own format, read and checked by Zenoh), then `mode`, `connect` and
//! `listen` from the section on top.

use parcelgcs_config::ZenohConfig;

/// A Zenoh config that cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SessionConfigError {
    #[error("zenoh config file {path}: {detail}")]
    File { path: String, detail: String },
    #[error("zenoh config key `{key}`: {detail}")]
    Key { key: &'static str, detail: String },
}

/// The Zenoh config a `[zenoh]` section asks for.
pub fn session_config(cfg: &ZenohConfig) -> Result<zenoh::Config, SessionConfigError> {
    let mut z = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| SessionConfigError::File {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &'static str, value: serde_json::Value| {
        z.insert_json5(key, &value.to_string())
            .map_err(|e| SessionConfigError::Key {
                key,
                detail: e.to_string(),
            })
    };
    if let Some(mode) = cfg.mode {
        set("mode", serde_json::json!(mode.as_str()))?;
    }
    if !cfg.connect.is_empty() {
        set("connect/endpoints", serde_json::json!(cfg.connect))?;
    }
    if !cfg.listen.is_empty() {
        set("listen/endpoints", serde_json::json!(cfg.listen))?;
    }
    Ok(z)
}
