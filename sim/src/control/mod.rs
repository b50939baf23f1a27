//! The PX4-like controller cascade: position ([`position`]) → attitude ([`attitude`]) → rate
//! ([`rate`]) → control allocation ([`allocation`]), each a pure function or a small struct with
//! PX4's parameters, units and behaviour.

pub mod allocation;
pub mod attitude;
pub mod position;
pub mod rate;
