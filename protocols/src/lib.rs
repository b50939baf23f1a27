//! Sans-IO codecs for every protocol parcelgcs speaks: bytes in, typed values or typed errors
//! out, no sockets, no clocks, no async runtime.
//!
//! Owns: MAVLink helpers (PX4 custom-mode decoding, TIMESYNC offset math, stream framing with
//! counted errors), NatNet (OptiTrack Motive), RTCM3 framing, GPS_RTCM_DATA fragmenting and the
//! NTRIP handshake, DroneCAN frames, transfers and BatteryInfo/NodeStatus, SLCAN and candump
//! logs. Any byte string into any parser gives a value or an error, never a panic.

pub mod candump;
pub mod dronecan;
pub mod mav;
pub mod natnet;
pub mod ntrip;
pub mod rtcm;
pub mod slcan;
