//! DroneCAN (UAVCAN v0) over classic CAN, sans-IO: identifiers, transfers, and the two messages
//! the ground station reads from each propulsion module's power board.
//!
//! Why it exists: PX4 tracks at most four batteries, so with sixteen modules the ground station
//! reads every module's `uavcan.equipment.power.BatteryInfo` and `uavcan.protocol.NodeStatus`
//! itself (issue 9). The simulator uses the encoders to play those boards.
//!
//! What it owns:
//! - [`CanFrame`], the plain classic-CAN frame shared with [`crate::slcan`] and
//!   [`crate::candump`];
//! - [`DroneCanId`]: the 29-bit identifier (priority, message / anonymous / service, node ids);
//! - [`TailByte`], [`transfer_crc`], [`encode_transfer`] and the [`Reassembler`] (sessions per
//!   source, type and transfer id, timeouts with the caller's `now`, counted errors);
//! - [`BatteryInfo`] and [`NodeStatus`] encode and decode, [`Message`] to dispatch by type.
//!
//! Why our own code and not the `dronecan` crate: that crate is written for CAN node firmware
//! (no_std, its hardware side behind `fdcan` / STM32-HAL features), and its message table
//! (NodeStatus, GNSS, AHRS, air data and the like) has no BatteryInfo, which is the one message
//! we need most. What we need is a host-side, sans-IO receiver that takes time as a parameter,
//! bounds its memory against a hostile bus and counts every fault, plus the two DSDL layouts;
//! that is a few hundred lines, checked byte for byte against pydronecan in the interop tests.
//!
//! Known limits: classic CAN only (no CAN FD framing or padding); one interface (no redundant
//! bus deduplication); only the two message types above are decoded, others are reassembled
//! (single-frame always, multi-frame when a [`SignatureLookup`] knows their signature) and handed
//! back as raw [`Transfer`]s.

mod bits;
pub mod float16;
mod frame;
mod id;
mod messages;
mod transfer;

pub use frame::{CanFrame, CanFrameError, EXTENDED_ID_MAX, MAX_DATA_LEN, STANDARD_ID_MAX};
pub use id::{DroneCanId, IdError, MAX_DISCRIMINATOR, MAX_NODE_ID, MAX_PRIORITY, TransferKind};
pub use messages::{
    BATTERY_INFO_DTID, BATTERY_INFO_FIXED_LEN, BATTERY_INFO_SIGNATURE, BatteryInfo,
    BatteryStatusFlags, DecodeError, Health, MODEL_NAME_MAX, Message, MessageEncodeError, Mode,
    NODE_STATUS_DTID, NODE_STATUS_LEN, NODE_STATUS_OFFLINE_TIMEOUT_MS, NODE_STATUS_SIGNATURE,
    NodeStatus, STATE_OF_HEALTH_UNKNOWN, known_signature,
};
pub use transfer::{
    DEFAULT_MAX_PAYLOAD, DEFAULT_MAX_SESSIONS, DEFAULT_TRANSFER_TIMEOUT, DataTypeKind, EncodeError,
    FRAME_PAYLOAD, MAX_TRANSFER_ID, Reassembler, ReassemblerConfig, ReassemblyStats,
    SignatureLookup, TailByte, Transfer, TransferError, encode_transfer, transfer_crc,
};
