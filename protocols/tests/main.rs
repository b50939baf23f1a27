//! Integration tests of the codecs: golden vectors and interop with third-party implementations.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod dronecan;
mod mav;
mod natnet;
mod rtcm;
