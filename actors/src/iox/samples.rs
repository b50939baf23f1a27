//! The fixed-size `#[repr(C)]` samples published over iceoryx2, and how bus messages become
//! them. Pure: no iceoryx2 calls here, only the layouts and the conversions.
//!
//! A reader in another language declares the same fields in the same order (C: a plain struct;
//! Python: a `ctypes.Structure`, see `tests/python/iox_subscriber.py`) and opens the service
//! with the same type name, size and alignment, which iceoryx2 checks on open. Every layout
//! below has its size, alignment and each field's offset asserted at compile time, so a change
//! that would break readers does not build. Padding is explicit (`_reserved`), so there are no
//! uninitialised bytes in shared memory and the offsets are the same for every compiler.
//!
//! Conventions: integers little-endian (the machine's; iceoryx2 is local), times as `u64`
//! nanoseconds (wall: since the Unix epoch, UTC; mono: the daemon's monotonic clock, since its
//! start), positions in metres in the arena's NED frame (x north, y east, z down), quaternions
//! `[x, y, z, w]`, booleans as `u8` 0/1, unknown floats NaN, unknown small integers `0xFF`.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use crate::bus::{BatteryModule, MocapPose, VehicleState};
use crate::clock::Clock;

/// Type names as iceoryx2 stores them with each service: a reader must use the same string.
pub const POSE_TYPE_NAME: &str = "parcelgcs::iox::PoseSample";
pub const STATE_TYPE_NAME: &str = "parcelgcs::iox::VehicleStateSample";
pub const BATTERY_TYPE_NAME: &str = "parcelgcs::iox::BatterySample";

/// One motion-capture pose of a rigid body, stamped with its capture time. 96 bytes, align 8.
///
/// | offset | field | type | unit |
/// | --- | --- | --- | --- |
/// | 0 | `capture_wall_ns` | u64 | ns since the Unix epoch (UTC): camera mid-exposure |
/// | 8 | `capture_mono_ns` | u64 | ns, daemon monotonic clock |
/// | 16 | `latency_ns` | u64 | ns, arrival at the daemon minus capture |
/// | 24 | `position_ned_m` | f64 × 3 | m, NED |
/// | 48 | `orientation_xyzw` | f64 × 4 | unit quaternion, body FRD in NED |
/// | 80 | `mean_error_m` | f64 | m, Motive's mean marker error |
/// | 88 | `frame_number` | i32 | Motive's frame counter |
/// | 92 | `body_id` | i32 | Motive's rigid body id |
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("parcelgcs::iox::PoseSample")]
#[repr(C)]
pub struct PoseSample {
    pub capture_wall_ns: u64,
    pub capture_mono_ns: u64,
    pub latency_ns: u64,
    pub position_ned_m: [f64; 3],
    pub orientation_xyzw: [f64; 4],
    pub mean_error_m: f64,
    pub frame_number: i32,
    pub body_id: i32,
}

const _: () = {
    assert!(size_of::<PoseSample>() == 96);
    assert!(align_of::<PoseSample>() == 8);
    assert!(offset_of!(PoseSample, capture_wall_ns) == 0);
    assert!(offset_of!(PoseSample, capture_mono_ns) == 8);
    assert!(offset_of!(PoseSample, latency_ns) == 16);
    assert!(offset_of!(PoseSample, position_ned_m) == 24);
    assert!(offset_of!(PoseSample, orientation_xyzw) == 48);
    assert!(offset_of!(PoseSample, mean_error_m) == 80);
    assert!(offset_of!(PoseSample, frame_number) == 88);
    assert!(offset_of!(PoseSample, body_id) == 92);
};

/// Bytes of [`VehicleStateSample::mode`]: the longest PX4 mode name ("AUTO.FOLLOW_TARGET", 18)
/// with room, NUL-padded, the last byte always NUL so C reads it as a string.
pub const MODE_LEN: usize = 24;

/// The vehicle's state from its HEARTBEAT. 56 bytes, align 8.
///
/// | offset | field | type | unit |
/// | --- | --- | --- | --- |
/// | 0 | `stamp_wall_ns` | u64 | ns since the Unix epoch: heartbeat arrival |
/// | 8 | `stamp_mono_ns` | u64 | ns, daemon monotonic clock |
/// | 16 | `custom_mode` | u32 | PX4 custom mode, as on the wire |
/// | 20 | `system_id` | u8 | MAVLink system id |
/// | 21 | `component_id` | u8 | MAVLink component id |
/// | 22 | `armed` | u8 | 0/1 |
/// | 23 | `base_mode` | u8 | MAV_MODE_FLAG bits |
/// | 24 | `system_status` | u8 | MAV_STATE (3 standby, 4 active, ...) |
/// | 25 | `autopilot` | u8 | MAV_AUTOPILOT (12 PX4) |
/// | 26 | `vehicle_type` | u8 | MAV_TYPE |
/// | 27 | `_reserved0` | u8 | 0 |
/// | 28 | `mode` | u8 × 24 | PX4 mode name, ASCII, NUL-padded ("OFFBOARD") |
/// | 52 | `_reserved1` | u8 × 4 | 0 |
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("parcelgcs::iox::VehicleStateSample")]
#[repr(C)]
pub struct VehicleStateSample {
    pub stamp_wall_ns: u64,
    pub stamp_mono_ns: u64,
    pub custom_mode: u32,
    pub system_id: u8,
    pub component_id: u8,
    pub armed: u8,
    pub base_mode: u8,
    pub system_status: u8,
    pub autopilot: u8,
    pub vehicle_type: u8,
    pub _reserved0: u8,
    pub mode: [u8; MODE_LEN],
    pub _reserved1: [u8; 4],
}

const _: () = {
    assert!(size_of::<VehicleStateSample>() == 56);
    assert!(align_of::<VehicleStateSample>() == 8);
    assert!(offset_of!(VehicleStateSample, stamp_wall_ns) == 0);
    assert!(offset_of!(VehicleStateSample, stamp_mono_ns) == 8);
    assert!(offset_of!(VehicleStateSample, custom_mode) == 16);
    assert!(offset_of!(VehicleStateSample, system_id) == 20);
    assert!(offset_of!(VehicleStateSample, component_id) == 21);
    assert!(offset_of!(VehicleStateSample, armed) == 22);
    assert!(offset_of!(VehicleStateSample, base_mode) == 23);
    assert!(offset_of!(VehicleStateSample, system_status) == 24);
    assert!(offset_of!(VehicleStateSample, autopilot) == 25);
    assert!(offset_of!(VehicleStateSample, vehicle_type) == 26);
    assert!(offset_of!(VehicleStateSample, _reserved0) == 27);
    assert!(offset_of!(VehicleStateSample, mode) == 28);
    assert!(offset_of!(VehicleStateSample, _reserved1) == 52);
};

/// [`BatterySample::source`] values.
pub const SOURCE_NONE: u8 = 0;
pub const SOURCE_DRONECAN: u8 = 1;
pub const SOURCE_MAVLINK: u8 = 2;
/// [`BatterySample::health`] values (DroneCAN NodeStatus health + 1; 0 before a NodeStatus).
pub const HEALTH_UNKNOWN: u8 = 0;
pub const HEALTH_OK: u8 = 1;
pub const HEALTH_WARNING: u8 = 2;
pub const HEALTH_ERROR: u8 = 3;
pub const HEALTH_CRITICAL: u8 = 4;
/// An unknown `u8` figure (state of charge).
pub const UNKNOWN_U8: u8 = 0xFF;

/// One propulsion module's battery, as the battery actor last knew it: one sample per report,
/// so a reader keeps the latest per `motor`. 56 bytes, align 8.
///
/// | offset | field | type | unit |
/// | --- | --- | --- | --- |
/// | 0 | `stamp_wall_ns` | u64 | ns since the Unix epoch: when the battery actor published it |
/// | 8 | `last_seen_mono_ns` | u64 | ns, daemon monotonic clock, of the last report; 0 never |
/// | 16 | `voltage_v` | f32 | V, pack under load (NaN unknown) |
/// | 20 | `cell_voltage_v` | f32 | V, pack over cells in series (NaN unknown) |
/// | 24 | `current_a` | f32 | A (NaN unknown) |
/// | 28 | `temperature_c` | f32 | °C (NaN unknown) |
/// | 32 | `used_pct` | f32 | points of charge used since the first report (NaN unknown) |
/// | 36 | `motor` | u32 | motor number in the plan, 1-based |
/// | 40 | `belt` | u32 | belt of its opposite pair |
/// | 44 | `status_flags` | u16 | DroneCAN BatteryInfo status flags |
/// | 46 | `node_id` | u8 | the power board's DroneCAN node id |
/// | 47 | `state_of_charge_pct` | u8 | % (0xFF unknown) |
/// | 48 | `health` | u8 | 0 unknown, 1 ok, 2 warning, 3 error, 4 critical |
/// | 49 | `source` | u8 | 0 none, 1 DroneCAN, 2 MAVLink |
/// | 50 | `discharged` | u8 | 0/1 |
/// | 51 | `lost` | u8 | 0/1 |
/// | 52 | `_reserved` | u8 × 4 | 0 |
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("parcelgcs::iox::BatterySample")]
#[repr(C)]
pub struct BatterySample {
    pub stamp_wall_ns: u64,
    pub last_seen_mono_ns: u64,
    pub voltage_v: f32,
    pub cell_voltage_v: f32,
    pub current_a: f32,
    pub temperature_c: f32,
    pub used_pct: f32,
    pub motor: u32,
    pub belt: u32,
    pub status_flags: u16,
    pub node_id: u8,
    pub state_of_charge_pct: u8,
    pub health: u8,
    pub source: u8,
    pub discharged: u8,
    pub lost: u8,
    pub _reserved: [u8; 4],
}

const _: () = {
    assert!(size_of::<BatterySample>() == 56);
    assert!(align_of::<BatterySample>() == 8);
    assert!(offset_of!(BatterySample, stamp_wall_ns) == 0);
    assert!(offset_of!(BatterySample, last_seen_mono_ns) == 8);
    assert!(offset_of!(BatterySample, voltage_v) == 16);
    assert!(offset_of!(BatterySample, cell_voltage_v) == 20);
    assert!(offset_of!(BatterySample, current_a) == 24);
    assert!(offset_of!(BatterySample, temperature_c) == 28);
    assert!(offset_of!(BatterySample, used_pct) == 32);
    assert!(offset_of!(BatterySample, motor) == 36);
    assert!(offset_of!(BatterySample, belt) == 40);
    assert!(offset_of!(BatterySample, status_flags) == 44);
    assert!(offset_of!(BatterySample, node_id) == 46);
    assert!(offset_of!(BatterySample, state_of_charge_pct) == 47);
    assert!(offset_of!(BatterySample, health) == 48);
    assert!(offset_of!(BatterySample, source) == 49);
    assert!(offset_of!(BatterySample, discharged) == 50);
    assert!(offset_of!(BatterySample, lost) == 51);
    assert!(offset_of!(BatterySample, _reserved) == 52);
};

impl PoseSample {
    pub fn from_pose(p: &MocapPose, clock: &Clock) -> Self {
        PoseSample {
            capture_wall_ns: clock.wall_ns(p.capture_ns),
            capture_mono_ns: p.capture_ns,
            latency_ns: p.latency_ns,
            position_ned_m: p.position_ned_m,
            orientation_xyzw: p.orientation_xyzw,
            mean_error_m: p.mean_error_m,
            frame_number: p.frame_number,
            body_id: p.body_id,
        }
    }
}

impl VehicleStateSample {
    /// `stamp_mono_ns` is the bus stamp of the heartbeat's message.
    pub fn from_state(s: &VehicleState, stamp_mono_ns: u64, clock: &Clock) -> Self {
        let mut mode = [0u8; MODE_LEN];
        // ASCII only (PX4's names are), cut to leave the last byte NUL.
        for (dst, src) in mode
            .iter_mut()
            .take(MODE_LEN - 1)
            .zip(s.mode.bytes().filter(u8::is_ascii))
        {
            *dst = src;
        }
        VehicleStateSample {
            stamp_wall_ns: clock.wall_ns(stamp_mono_ns),
            stamp_mono_ns,
            custom_mode: s.custom_mode,
            system_id: s.system_id,
            component_id: s.component_id,
            armed: u8::from(s.armed),
            base_mode: s.base_mode,
            system_status: s.system_status,
            autopilot: s.autopilot,
            vehicle_type: s.vehicle_type,
            _reserved0: 0,
            mode,
            _reserved1: [0; 4],
        }
    }

    /// The mode name up to its first NUL.
    pub fn mode_str(&self) -> &str {
        let end = self.mode.iter().position(|&b| b == 0).unwrap_or(MODE_LEN);
        self.mode
            .get(..end)
            .and_then(|b| std::str::from_utf8(b).ok())
            .unwrap_or("")
    }
}

impl BatterySample {
    /// `stamp_mono_ns` is the bus stamp of the battery actor's message.
    pub fn from_module(m: &BatteryModule, stamp_mono_ns: u64, clock: &Clock) -> Self {
        let health = match m.health.as_deref() {
            Some("ok") => HEALTH_OK,
            Some("warning") => HEALTH_WARNING,
            Some("error") => HEALTH_ERROR,
            Some("critical") => HEALTH_CRITICAL,
            _ => HEALTH_UNKNOWN,
        };
        let source = match m.source.as_str() {
            "dronecan" => SOURCE_DRONECAN,
            "mavlink" => SOURCE_MAVLINK,
            _ => SOURCE_NONE,
        };
        BatterySample {
            stamp_wall_ns: clock.wall_ns(stamp_mono_ns),
            last_seen_mono_ns: m.last_seen_ns.unwrap_or(0),
            voltage_v: m.voltage_v,
            cell_voltage_v: m.cell_voltage_v,
            current_a: m.current_a,
            temperature_c: m.temperature_c,
            used_pct: m.used_pct.unwrap_or(f32::NAN),
            motor: m.motor,
            belt: m.belt,
            status_flags: m.status_flags,
            node_id: m.node_id,
            state_of_charge_pct: m.state_of_charge_pct.unwrap_or(UNKNOWN_U8),
            health,
            source,
            discharged: u8::from(m.discharged),
            lost: u8::from(m.lost),
            _reserved: [0; 4],
        }
    }
}
