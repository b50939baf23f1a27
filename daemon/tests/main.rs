//! The daemon binary as a process: config check, a run against a pymavlink vehicle, SIGTERM and
//! SIGKILL, and the recordings it leaves behind checked by third-party readers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod configure;
mod experiment;
mod process;
