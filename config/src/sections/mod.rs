//! One file per section of the config: its serde struct, its defaults (each constant saying where
//! its value comes from) and its `validate` fn.
//!
//! Adding a section is one struct with `#[serde(deny_unknown_fields)]` and a
//! `fn validate(&self, scope: &mut Scope)` here, one field in [`Config`](crate::Config) and one
//! line in `Config::validate`; if it listens on a port or opens a device, one line in
//! `Config::claims` too. The reference test then fails until `docs/config.md` lists its keys.

pub mod battery;
pub mod control;
pub mod daemon;
pub mod iceoryx2;
pub mod mcap;
pub mod mocap;
pub mod offboard;
pub mod rerun;
pub mod route;
pub mod rtk;
pub mod supervisor;
pub mod vehicle;
pub mod zenoh;

pub use battery::{BatteryAction, BatteryConfig, BatteryModuleConfig, CanAddress, CanAddressError};
pub use control::ControlConfig;
pub use daemon::DaemonConfig;
pub use iceoryx2::Iceoryx2Config;
pub use mcap::{Compression, McapConfig};
pub use mocap::{BodySelector, MocapConfig, MocapMode, OdometryFrame, Stamping, UpAxis};
pub use offboard::{OffboardAbort, OffboardConfig, OffboardEngage};
pub use rerun::RerunConfig;
pub use route::RouteConfig;
pub use rtk::{RtkConfig, RtkSource, RtkSourceError};
pub use supervisor::SupervisorConfig;
pub use vehicle::{SigningConfig, SigningKeyError, VehicleConfig};
pub use zenoh::{ZenohConfig, ZenohMode};
