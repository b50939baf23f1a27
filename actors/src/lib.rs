//! Every actor of the daemon, the typed bus they talk over and the supervisor that runs them.
//!
//! The actor contract (ARCHITECTURE.md): each actor owns its state and runs `async fn run`; the
//! only ways in are its bounded mailbox and bus subscriptions, the only way out is the bus or a
//! handle. Decision logic lives in sans-IO `step(input, now)` structs beside each actor.

pub mod analyze;
pub mod battery;
pub mod bus;
pub mod clock;
pub mod configurator;
pub mod experiment;
pub mod iox;
pub mod log_layer;
pub mod logdl;
pub mod mcap_log;
pub mod mission;
pub mod mocap;
pub mod offboard;
pub mod rerun_log;
pub mod rtk;
pub mod supervisor;
pub mod vehicle;
pub mod zenoh_bridge;

pub use bus::{AnyMessage, Bus, BusCapacity, Stamped, Topic};
pub use clock::{Clock, MonoNs};
