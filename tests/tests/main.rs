//! End-to-end and interop tests: one binary, a module per area.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod mavlink_interop;
mod rtk;
mod mocap;
mod battery;
mod offboard;
