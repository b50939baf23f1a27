//! End-to-end and interop tests: one binary, a module per area.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod battery;
mod faults;
mod iox;
mod logs;
mod mavlink_interop;
mod mocap;
mod offboard;
mod outdoor;
mod params;
mod replay;
mod rtk;
mod zenoh;
