//! MAVLink helpers that the `mavlink` crate does not provide: a counted, resyncing frame decoder
//! for datagrams and byte streams (with optional MAVLink 2 signature checks), PX4's flight modes
//! as `custom_mode` encodes them, and the TIMESYNC offset estimator.
//!
//! Message payloads are the `mavlink` crate's (common dialect); what is ours is the framing, so a
//! malformed frame is counted by kind and dropped instead of surfacing as an opaque I/O error.

pub mod framer;
pub mod px4_mode;
pub mod timesync;

pub use framer::{Encoder, Frame, FrameError, FrameStats, Framer, SigningKey};
pub use px4_mode::Px4Mode;
pub use timesync::{TimesyncEstimator, TimesyncUpdate};

/// The common dialect, as every module here uses it.
pub use mavlink::dialects::common;

/// A message's MAVLink id.
pub fn message_id(msg: &common::MavMessage) -> u32 {
    use mavlink::Message as _;
    msg.message_id()
}

/// A message's MAVLink name ("HEARTBEAT").
pub fn message_name(msg: &common::MavMessage) -> &'static str {
    use mavlink::Message as _;
    msg.message_name()
}
