//! The 29-bit DroneCAN identifier: priority, transfer kind and node ids.
//!
//! Layout (DroneCAN specification, "CAN bus transport layer"; the same as pydronecan's
//! `Transfer.message_id`):
//!
//! ```text
//! bits 28..24  priority (0 highest, 31 lowest)
//! bit  7       service, not message
//! bits 6..0    source node id (0 = anonymous)
//! message:     bits 23..8  data type id (16 bits)
//! anonymous:   bits 23..10 discriminator (14 bits), bits 9..8 data type id low 2 bits
//! service:     bits 23..16 data type id (8 bits), bit 15 request, bits 14..8 destination
//! ```

/// Largest node id (7 bits; 0 is reserved for anonymous nodes).
pub const MAX_NODE_ID: u8 = 127;
/// Largest priority (5 bits).
pub const MAX_PRIORITY: u8 = 31;
/// Largest anonymous-message discriminator (14 bits).
pub const MAX_DISCRIMINATOR: u16 = 0x3FFF;

/// What a transfer is, as its identifier says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransferKind {
    /// A broadcast message from a node with an id.
    Message { data_type_id: u16 },
    /// A message from a node without an id (dynamic node-id allocation); single-frame only.
    Anonymous {
        /// Bits that keep different anonymous senders from colliding on the bus.
        discriminator: u16,
        /// Only the low 2 bits of the data type id travel.
        data_type_id_low: u8,
    },
    /// A service request or response addressed to one node.
    Service {
        data_type_id: u8,
        request: bool,
        destination: u8,
    },
}

/// A parsed DroneCAN identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DroneCanId {
    pub priority: u8,
    pub source_node_id: u8,
    pub kind: TransferKind,
}

/// Why an identifier is not a DroneCAN one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IdError {
    /// More than 29 bits.
    #[error("identifier {raw:#x} has more than 29 bits")]
    TooWide { raw: u32 },
    /// A service frame must come from a node with an id.
    #[error("service frame from anonymous source")]
    AnonymousService,
    /// A service frame must go to a node with an id.
    #[error("service frame to destination 0")]
    ServiceToNodeZero,
    /// A field does not fit its bits (only when building an identifier).
    #[error("{field} = {value} exceeds its maximum {max}")]
    FieldOutOfRange {
        field: &'static str,
        value: u32,
        max: u32,
    },
}

fn check(field: &'static str, value: u32, max: u32) -> Result<(), IdError> {
    if value > max {
        return Err(IdError::FieldOutOfRange { field, value, max });
    }
    Ok(())
}

impl DroneCanId {
    /// A message identifier.
    pub fn message(priority: u8, data_type_id: u16, source_node_id: u8) -> Self {
        Self {
            priority,
            source_node_id,
            kind: TransferKind::Message { data_type_id },
        }
    }

    /// Parses a 29-bit identifier.
    pub fn from_raw(raw: u32) -> Result<Self, IdError> {
        if raw > super::frame::EXTENDED_ID_MAX {
            return Err(IdError::TooWide { raw });
        }
        let priority = ((raw >> 24) & 0x1F) as u8;
        let source_node_id = (raw & 0x7F) as u8;
        let kind = if raw & 0x80 != 0 {
            let destination = ((raw >> 8) & 0x7F) as u8;
            if source_node_id == 0 {
                return Err(IdError::AnonymousService);
            }
            if destination == 0 {
                return Err(IdError::ServiceToNodeZero);
            }
            TransferKind::Service {
                data_type_id: ((raw >> 16) & 0xFF) as u8,
                request: raw & 0x8000 != 0,
                destination,
            }
        } else if source_node_id == 0 {
            TransferKind::Anonymous {
                discriminator: ((raw >> 10) & 0x3FFF) as u16,
                data_type_id_low: ((raw >> 8) & 0x3) as u8,
            }
        } else {
            TransferKind::Message {
                data_type_id: ((raw >> 8) & 0xFFFF) as u16,
            }
        };
        Ok(Self {
            priority,
            source_node_id,
            kind,
        })
    }

    /// Builds the 29-bit identifier, refusing fields that do not fit.
    pub fn to_raw(&self) -> Result<u32, IdError> {
        check("priority", self.priority.into(), MAX_PRIORITY.into())?;
        check(
            "source_node_id",
            self.source_node_id.into(),
            MAX_NODE_ID.into(),
        )?;
        let mut raw = (u32::from(self.priority) << 24) | u32::from(self.source_node_id);
        match self.kind {
            TransferKind::Message { data_type_id } => {
                if self.source_node_id == 0 {
                    // Source 0 on the wire means anonymous: a message from it would be misread.
                    return Err(IdError::FieldOutOfRange {
                        field: "source_node_id",
                        value: 0,
                        max: MAX_NODE_ID.into(),
                    });
                }
                raw |= u32::from(data_type_id) << 8;
            }
            TransferKind::Anonymous {
                discriminator,
                data_type_id_low,
            } => {
                check("source_node_id", self.source_node_id.into(), 0)?;
                check(
                    "discriminator",
                    discriminator.into(),
                    MAX_DISCRIMINATOR.into(),
                )?;
                check("data_type_id_low", data_type_id_low.into(), 3)?;
                raw |= (u32::from(discriminator) << 10) | (u32::from(data_type_id_low) << 8);
            }
            TransferKind::Service {
                data_type_id,
                request,
                destination,
            } => {
                if self.source_node_id == 0 {
                    return Err(IdError::AnonymousService);
                }
                if destination == 0 {
                    return Err(IdError::ServiceToNodeZero);
                }
                check("destination", destination.into(), MAX_NODE_ID.into())?;
                raw |= 0x80
                    | (u32::from(data_type_id) << 16)
                    | (u32::from(request) << 15)
                    | (u32::from(destination) << 8);
            }
        }
        Ok(raw)
    }
}
