//! The two DroneCAN messages the ground station reads from the modules' power boards:
//! `uavcan.equipment.power.BatteryInfo` (1092) and `uavcan.protocol.NodeStatus` (341).
//!
//! Bit layouts follow the DSDL definitions shipped with pydronecan
//! (`dsdl_specs/uavcan/equipment/power/1092.BatteryInfo.uavcan`,
//! `dsdl_specs/uavcan/protocol/341.NodeStatus.uavcan`); the signatures are the ones pydronecan
//! computes from those files (`get_dronecan_data_type(..).get_data_type_signature()`).
//!
//! BatteryInfo ends in `uint8[<32] model_name`. As the last field of a top-level value, with
//! items of at least 8 bits, it uses DSDL's tail-array optimisation: no length prefix, the name
//! runs to the end of the payload. Known limit: this is the only form we read and write; the
//! prefixed form (BatteryInfo nested in another type, or carried over CAN FD) is not needed here.

use super::bits::{BitReader, BitWriter};
use super::float16::{f16_bits_from_f32, f32_from_f16_bits, saturate_f16};
use super::frame::CanFrame;
use super::id::{DroneCanId, TransferKind};
use super::transfer::{DataTypeKind, EncodeError, Transfer, encode_transfer};

/// `uavcan.equipment.power.BatteryInfo` default data type id.
pub const BATTERY_INFO_DTID: u16 = 1092;
/// Its signature, from pydronecan's DSDL parser.
pub const BATTERY_INFO_SIGNATURE: u64 = 0x249C_2654_8A71_1966;
/// `uavcan.protocol.NodeStatus` default data type id.
pub const NODE_STATUS_DTID: u16 = 341;
/// Its signature, from pydronecan's DSDL parser.
pub const NODE_STATUS_SIGNATURE: u64 = 0x0F08_68D0_C1A7_C6F1;

/// Longest BatteryInfo model name (`uint8[<32]`).
pub const MODEL_NAME_MAX: usize = 31;
/// BatteryInfo bytes before the model name: 7 × float16 + 11 + 3 × 7 + 8 + 32 bits = 184 bits.
pub const BATTERY_INFO_FIXED_LEN: usize = 23;
/// NodeStatus bytes: 32 + 2 + 3 + 3 + 16 bits.
pub const NODE_STATUS_LEN: usize = 7;

/// Why a payload is not a valid value of its type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("payload truncated: needed {needed_bits} bits, have {available_bits}")]
    Truncated {
        needed_bits: usize,
        available_bits: usize,
    },
    #[error("{field} has {len} items, at most {max} allowed")]
    ArrayTooLong {
        field: &'static str,
        len: usize,
        max: usize,
    },
}

/// Why a value could not be serialised.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MessageEncodeError {
    #[error("{field} has {len} items, at most {max} allowed")]
    ArrayTooLong {
        field: &'static str,
        len: usize,
        max: usize,
    },
    #[error(transparent)]
    Transfer(#[from] EncodeError),
}

/// BatteryInfo `status_flags` (`uint11`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct BatteryStatusFlags(u16);

impl BatteryStatusFlags {
    pub const IN_USE: Self = Self(1);
    pub const CHARGING: Self = Self(2);
    pub const CHARGED: Self = Self(4);
    pub const TEMP_HOT: Self = Self(8);
    pub const TEMP_COLD: Self = Self(16);
    pub const OVERLOAD: Self = Self(32);
    pub const BAD_BATTERY: Self = Self(64);
    pub const NEED_SERVICE: Self = Self(128);
    pub const BMS_ERROR: Self = Self(256);
    pub const RESERVED_A: Self = Self(512);
    pub const RESERVED_B: Self = Self(1024);
    /// The 11 bits of the field.
    pub const MASK: u16 = 0x07FF;

    /// Keeps the 11 bits the field has.
    pub const fn from_bits_truncate(bits: u16) -> Self {
        Self(bits & Self::MASK)
    }
    pub const fn bits(self) -> u16 {
        self.0
    }
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

impl std::ops::BitOr for BatteryStatusFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        self.union(rhs)
    }
}

/// BatteryInfo `STATE_OF_HEALTH_UNKNOWN`.
pub const STATE_OF_HEALTH_UNKNOWN: u8 = 127;

/// `uavcan.equipment.power.BatteryInfo`. Floats are what travelled as float16 (about three
/// significant digits); NaN means the board does not know.
#[derive(Debug, Clone, PartialEq)]
pub struct BatteryInfo {
    pub temperature_k: f32,
    pub voltage_v: f32,
    pub current_a: f32,
    pub average_power_10sec_w: f32,
    pub remaining_capacity_wh: f32,
    pub full_charge_capacity_wh: f32,
    pub hours_to_full_charge_h: f32,
    pub status_flags: BatteryStatusFlags,
    /// 0..=100, or [`STATE_OF_HEALTH_UNKNOWN`]; 7 bits on the wire.
    pub state_of_health_pct: u8,
    /// 0..=100; 7 bits on the wire.
    pub state_of_charge_pct: u8,
    /// 7 bits on the wire.
    pub state_of_charge_pct_stdev: u8,
    pub battery_id: u8,
    pub model_instance_id: u32,
    /// Bytes, as DSDL has them (`uint8[<32]`); usually ASCII.
    pub model_name: Vec<u8>,
}

/// DSDL's saturated cast for unsigned fields narrower than their Rust type.
fn saturate_u(value: u64, bits: u32) -> u64 {
    value.min((1u64 << bits) - 1)
}

impl BatteryInfo {
    /// The model name as text, with invalid UTF-8 replaced.
    pub fn model_name_lossy(&self) -> std::borrow::Cow<'_, str> {
        String::from_utf8_lossy(&self.model_name)
    }

    /// Serialises with the tail-array optimisation. Integer fields saturate as DSDL's default
    /// cast mode says; a model name over 31 bytes is refused rather than cut.
    pub fn encode(&self) -> Result<Vec<u8>, MessageEncodeError> {
        if self.model_name.len() > MODEL_NAME_MAX {
            return Err(MessageEncodeError::ArrayTooLong {
                field: "model_name",
                len: self.model_name.len(),
                max: MODEL_NAME_MAX,
            });
        }
        let mut w = BitWriter::with_capacity(BATTERY_INFO_FIXED_LEN + self.model_name.len());
        for f in [
            self.temperature_k,
            self.voltage_v,
            self.current_a,
            self.average_power_10sec_w,
            self.remaining_capacity_wh,
            self.full_charge_capacity_wh,
            self.hours_to_full_charge_h,
        ] {
            w.put_unsigned(f16_bits_from_f32(saturate_f16(f)).into(), 16);
        }
        w.put_unsigned(self.status_flags.bits().into(), 11);
        w.put_unsigned(saturate_u(self.state_of_health_pct.into(), 7), 7);
        w.put_unsigned(saturate_u(self.state_of_charge_pct.into(), 7), 7);
        w.put_unsigned(saturate_u(self.state_of_charge_pct_stdev.into(), 7), 7);
        w.put_unsigned(self.battery_id.into(), 8);
        w.put_unsigned(self.model_instance_id.into(), 32);
        for &b in &self.model_name {
            w.put_unsigned(b.into(), 8);
        }
        Ok(w.into_bytes())
    }

    /// Parses a payload with the tail-array optimisation.
    pub fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let mut r = BitReader::new(payload);
        let mut f16 =
            || -> Result<f32, DecodeError> { Ok(f32_from_f16_bits(r.take_unsigned(16)? as u16)) };
        let temperature_k = f16()?;
        let voltage_v = f16()?;
        let current_a = f16()?;
        let average_power_10sec_w = f16()?;
        let remaining_capacity_wh = f16()?;
        let full_charge_capacity_wh = f16()?;
        let hours_to_full_charge_h = f16()?;
        // The casts below keep values that were read with at most as many bits as the type.
        let status_flags = BatteryStatusFlags::from_bits_truncate(r.take_unsigned(11)? as u16);
        let state_of_health_pct = r.take_unsigned(7)? as u8;
        let state_of_charge_pct = r.take_unsigned(7)? as u8;
        let state_of_charge_pct_stdev = r.take_unsigned(7)? as u8;
        let battery_id = r.take_unsigned(8)? as u8;
        let model_instance_id = r.take_unsigned(32)? as u32;
        // Tail array: every whole byte left is a name byte (the fixed part is byte-aligned, so
        // there are no padding bits to skip).
        let name_len = r.remaining_bits() / 8;
        if name_len > MODEL_NAME_MAX {
            return Err(DecodeError::ArrayTooLong {
                field: "model_name",
                len: name_len,
                max: MODEL_NAME_MAX,
            });
        }
        let mut model_name = Vec::with_capacity(name_len);
        for _ in 0..name_len {
            model_name.push(r.take_unsigned(8)? as u8);
        }
        Ok(Self {
            temperature_k,
            voltage_v,
            current_a,
            average_power_10sec_w,
            remaining_capacity_wh,
            full_charge_capacity_wh,
            hours_to_full_charge_h,
            status_flags,
            state_of_health_pct,
            state_of_charge_pct,
            state_of_charge_pct_stdev,
            battery_id,
            model_instance_id,
            model_name,
        })
    }
}

/// NodeStatus `health` (`uint2`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Health {
    Ok,
    Warning,
    Error,
    Critical,
}

impl Health {
    pub fn from_bits(bits: u8) -> Self {
        match bits & 0x3 {
            0 => Self::Ok,
            1 => Self::Warning,
            2 => Self::Error,
            _ => Self::Critical,
        }
    }
    pub fn bits(self) -> u8 {
        match self {
            Self::Ok => 0,
            Self::Warning => 1,
            Self::Error => 2,
            Self::Critical => 3,
        }
    }
}

/// NodeStatus `mode` (`uint3`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    Operational,
    Initialization,
    Maintenance,
    SoftwareUpdate,
    Offline,
    /// 4, 5 or 6: reserved by the DSDL for future modes.
    Reserved(u8),
}

impl Mode {
    pub fn from_bits(bits: u8) -> Self {
        match bits & 0x7 {
            0 => Self::Operational,
            1 => Self::Initialization,
            2 => Self::Maintenance,
            3 => Self::SoftwareUpdate,
            7 => Self::Offline,
            other => Self::Reserved(other),
        }
    }
    /// The 3 wire bits (a `Reserved` value is masked to them).
    pub fn bits(self) -> u8 {
        match self {
            Self::Operational => 0,
            Self::Initialization => 1,
            Self::Maintenance => 2,
            Self::SoftwareUpdate => 3,
            Self::Offline => 7,
            Self::Reserved(v) => v & 0x7,
        }
    }
}

/// NodeStatus `OFFLINE_TIMEOUT_MS`: a node silent this long is offline (DSDL constant).
pub const NODE_STATUS_OFFLINE_TIMEOUT_MS: u64 = 3000;

/// `uavcan.protocol.NodeStatus`, which every node publishes at 1–500 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NodeStatus {
    pub uptime_sec: u32,
    pub health: Health,
    pub mode: Mode,
    /// 3 bits; "keep zero".
    pub sub_mode: u8,
    pub vendor_specific_status_code: u16,
}

impl NodeStatus {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = BitWriter::with_capacity(NODE_STATUS_LEN);
        w.put_unsigned(self.uptime_sec.into(), 32);
        w.put_unsigned(self.health.bits().into(), 2);
        w.put_unsigned(self.mode.bits().into(), 3);
        w.put_unsigned(saturate_u(self.sub_mode.into(), 3), 3);
        w.put_unsigned(self.vendor_specific_status_code.into(), 16);
        w.into_bytes()
    }

    /// Parses a payload; bytes past the 7 of the definition are ignored, as libuavcan and
    /// pydronecan do, so a longer future revision still reads.
    pub fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let mut r = BitReader::new(payload);
        Ok(Self {
            uptime_sec: r.take_unsigned(32)? as u32,
            health: Health::from_bits(r.take_unsigned(2)? as u8),
            mode: Mode::from_bits(r.take_unsigned(3)? as u8),
            sub_mode: r.take_unsigned(3)? as u8,
            vendor_specific_status_code: r.take_unsigned(16)? as u16,
        })
    }
}

/// A message this crate understands.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    BatteryInfo(BatteryInfo),
    NodeStatus(NodeStatus),
}

impl Message {
    pub fn data_type_id(&self) -> u16 {
        match self {
            Self::BatteryInfo(_) => BATTERY_INFO_DTID,
            Self::NodeStatus(_) => NODE_STATUS_DTID,
        }
    }

    pub fn signature(&self) -> u64 {
        match self {
            Self::BatteryInfo(_) => BATTERY_INFO_SIGNATURE,
            Self::NodeStatus(_) => NODE_STATUS_SIGNATURE,
        }
    }

    pub fn encode_payload(&self) -> Result<Vec<u8>, MessageEncodeError> {
        match self {
            Self::BatteryInfo(m) => m.encode(),
            Self::NodeStatus(m) => Ok(m.encode()),
        }
    }

    /// The frames of one broadcast of this message from `source_node_id`.
    pub fn to_frames(
        &self,
        priority: u8,
        source_node_id: u8,
        transfer_id: u8,
    ) -> Result<Vec<CanFrame>, MessageEncodeError> {
        let id = DroneCanId::message(priority, self.data_type_id(), source_node_id);
        Ok(encode_transfer(
            &id,
            transfer_id,
            self.signature(),
            &self.encode_payload()?,
        )?)
    }

    /// Decodes a transfer: `Ok(None)` for a type this crate does not know (service transfers
    /// and anonymous messages included), an error for a known type with a bad payload.
    pub fn decode(transfer: &Transfer) -> Result<Option<Self>, DecodeError> {
        match transfer.id.kind {
            TransferKind::Message {
                data_type_id: BATTERY_INFO_DTID,
            } => Ok(Some(Self::BatteryInfo(BatteryInfo::decode(
                &transfer.payload,
            )?))),
            TransferKind::Message {
                data_type_id: NODE_STATUS_DTID,
            } => Ok(Some(Self::NodeStatus(NodeStatus::decode(
                &transfer.payload,
            )?))),
            _ => Ok(None),
        }
    }
}

/// Signatures of the types this crate decodes, for [`super::Reassembler::new`].
pub fn known_signature(kind: DataTypeKind, data_type_id: u16) -> Option<u64> {
    match (kind, data_type_id) {
        (DataTypeKind::Message, BATTERY_INFO_DTID) => Some(BATTERY_INFO_SIGNATURE),
        (DataTypeKind::Message, NODE_STATUS_DTID) => Some(NODE_STATUS_SIGNATURE),
        _ => None,
    }
}
