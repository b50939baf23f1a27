//! The SITL vehicle: the lockstep [`crate::Sim`] behind MAVLink 2 over UDP, behaving like PX4
//! SITL towards a ground station or the daemon.
//!
//! [`logic`] is sans-IO — MAVLink messages in, MAVLink messages out, simulated time as a
//! parameter — and holds everything PX4-specific: HEARTBEAT mode encoding, telemetry streams,
//! TIMESYNC, COMMAND_LONG/ACK, offboard setpoints with `type_mask`, PARAM and MISSION protocols.
//! [`runner`] moves datagrams between a UDP socket and the logic and paces simulated time against
//! the wall clock (real time or scaled).

pub mod arena;
pub mod gps;
pub mod logic;
pub mod logs;
pub mod natnet;
pub mod power;
pub mod rtk_base;
pub mod runner;
#[cfg(test)]
mod tests;

pub use logic::{SitlConfig, SitlVehicle, VisionSource};
pub use runner::{ServeOptions, SitlError, serve, serve_observed};
