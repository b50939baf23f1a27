//! The stand-in for PX4 SITL and Gazebo: rigid-body dynamics of an assembled parcel drone, a
//! PX4-like controller cascade and estimator, the one-axis test rig, and a lockstep API that runs
//! them in-process as fast as the CPU allows; in `sitl/` (feature `sitl`, later), the I/O layer
//! that runs the simulated vehicle over MAVLink. The daemon talks to it only over protocols.
//!
//! Map: [`dynamics`] (physics), [`wind`], [`fixtures`] (reference airframes), [`gps`] (the GNSS receiver), [`params`] (the PX4
//! parameter store), [`control`] (the cascade), [`estimator`] (the EKF2 stand-in), [`vehicle`] (the flight
//! controller: commander, navigator, cascade), [`lockstep`] (the in-process simulator), [`math`].

pub mod battery;
pub mod control;
pub mod dynamics;
pub mod estimator;
pub mod fixtures;
pub mod gps;
pub mod lockstep;
pub mod math;
pub mod params;
#[cfg(feature = "sitl")]
pub mod sitl;
pub mod tune;
pub mod ulog;
pub mod vehicle;
pub mod wind;

pub use dynamics::{Airframe, AirframeError, BodyState, Environment, Physics, RigAxis};
pub use lockstep::{MocapConfig, Sim, SimConfig, SimError, Stamping, Truth};
pub use vehicle::{FlightMode, OffboardSetpoint, Vehicle};
