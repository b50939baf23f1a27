//! The Zenoh key space of parcelgcs, in one place: what the bridge declares and what the remote
//! client asks for are built by the same functions.
//!
//! ```text
//! parcelgcs/<vehicle>/<topic>               telemetry: a bus topic without its leading '/'
//!                                           (parcelgcs/parcel1/vehicle/state, .../mocap/pose)
//! parcelgcs/<vehicle>/cmd/<command>         queryable: arm, disarm, takeoff, hold, land, rtl,
//!                                           abort, start_mission, start_experiment
//! parcelgcs/<vehicle>/config/<request>      queryable: plan, gains, autotune, upload
//! parcelgcs/<vehicle>/alive/daemon          liveliness: the daemon's bridge is up
//! parcelgcs/<vehicle>/alive/link            liveliness: the vehicle's heartbeat is up
//! ```
//! Vehicle names are the config's names (a-z, 0-9, `_`, `-`), so they never hold Zenoh's
//! special characters (`*`, `$`, `?`, `#`, `/`).

/// The first chunk of every key.
pub const ROOT: &str = "parcelgcs";
/// Liveliness chunk under a vehicle.
pub const ALIVE: &str = "alive";
/// The daemon's liveliness token's last chunk.
pub const ALIVE_DAEMON: &str = "daemon";
/// The vehicle link's liveliness token's last chunk.
pub const ALIVE_LINK: &str = "link";

/// `parcelgcs/<vehicle>/<topic>` for a bus topic such as `/vehicle/state`.
pub fn telemetry(vehicle: &str, topic: &str) -> String {
    format!("{ROOT}/{vehicle}/{}", topic.trim_start_matches('/'))
}

/// Every telemetry key of a vehicle (and its commands and tokens): `parcelgcs/<vehicle>/**`.
pub fn vehicle_all(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/**")
}

/// `parcelgcs/<vehicle>/cmd/<command>`.
pub fn command(vehicle: &str, command: &str) -> String {
    format!("{ROOT}/{vehicle}/cmd/{command}")
}

/// The queryable of every command of a vehicle.
pub fn commands(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/cmd/*")
}

/// `parcelgcs/<vehicle>/config/<request>`.
pub fn config(vehicle: &str, request: &str) -> String {
    format!("{ROOT}/{vehicle}/config/{request}")
}

/// The queryable of every configuration request of a vehicle.
pub fn configs(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/config/*")
}

/// `parcelgcs/<vehicle>/alive/daemon`.
pub fn alive_daemon(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/{ALIVE}/{ALIVE_DAEMON}")
}

/// `parcelgcs/<vehicle>/alive/link`.
pub fn alive_link(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/{ALIVE}/{ALIVE_LINK}")
}

/// Every liveliness token of every vehicle.
pub const ALIVE_ALL: &str = "parcelgcs/*/alive/*";

/// A liveliness token's key split into (vehicle, what): `("parcel1", "daemon")`.
pub fn parse_alive(key: &str) -> Option<(&str, &str)> {
    let mut it = key.split('/');
    let (root, vehicle, alive, what) = (it.next()?, it.next()?, it.next()?, it.next()?);
    (root == ROOT && alive == ALIVE && it.next().is_none() && !vehicle.is_empty())
        .then_some((vehicle, what))
}

/// The last chunk of a key: the command or request a query names.
pub fn last_chunk(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or(key)
}

/// The vehicle and topic of a telemetry key: `("parcel1", "/vehicle/state")`.
pub fn parse_telemetry(key: &str) -> Option<(&str, String)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (vehicle, topic) = rest.split_once('/')?;
    (!vehicle.is_empty() && !topic.is_empty()).then(|| (vehicle, format!("/{topic}")))
}
