//! The plain classic-CAN frame that DroneCAN, SLCAN and candump share.
//!
//! Owns the invariants of a CAN 2.0 frame: an 11-bit or 29-bit identifier, at most 8 data bytes,
//! and remote (RTR) frames that carry a length code but no data. A `CanFrame` that exists is
//! valid, so the codecs built on it never re-check. Known limit: CAN FD frames (up to 64 bytes)
//! are not represented; DroneCAN over CAN FD is out of scope.

use std::fmt;

/// Most data bytes in a classic CAN frame (ISO 11898-1).
pub const MAX_DATA_LEN: usize = 8;
/// Largest 11-bit (standard, CAN 2.0A) identifier.
pub const STANDARD_ID_MAX: u32 = 0x7FF;
/// Largest 29-bit (extended, CAN 2.0B) identifier.
pub const EXTENDED_ID_MAX: u32 = 0x1FFF_FFFF;

/// A classic CAN frame.
///
/// Data bytes past the length stay zero, so the derived equality compares only what was sent.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    rtr: bool,
    len: u8,
    data: [u8; MAX_DATA_LEN],
}

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CanFrameError {
    /// The identifier does not fit in 11 (standard) or 29 (extended) bits.
    #[error("can id {id:#x} out of range for an {} frame", if *.extended { "extended" } else { "standard" })]
    IdOutOfRange { id: u32, extended: bool },
    /// More than 8 data bytes.
    #[error("can frame data of {len} bytes exceeds 8")]
    DataTooLong { len: usize },
    /// A remote frame's length code above 8.
    #[error("remote frame length code {dlc} exceeds 8")]
    DlcTooLarge { dlc: u8 },
}

fn check_id(id: u32, extended: bool) -> Result<(), CanFrameError> {
    let max = if extended {
        EXTENDED_ID_MAX
    } else {
        STANDARD_ID_MAX
    };
    if id > max {
        return Err(CanFrameError::IdOutOfRange { id, extended });
    }
    Ok(())
}

impl CanFrame {
    /// A data frame.
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Result<Self, CanFrameError> {
        check_id(id, extended)?;
        if data.len() > MAX_DATA_LEN {
            return Err(CanFrameError::DataTooLong { len: data.len() });
        }
        let mut buf = [0u8; MAX_DATA_LEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            rtr: false,
            // Checked above: at most 8.
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A remote (RTR) frame: it requests `dlc` bytes and carries none.
    pub fn remote(id: u32, extended: bool, dlc: u8) -> Result<Self, CanFrameError> {
        check_id(id, extended)?;
        if usize::from(dlc) > MAX_DATA_LEN {
            return Err(CanFrameError::DlcTooLarge { dlc });
        }
        Ok(Self {
            id,
            extended,
            rtr: true,
            len: dlc,
            data: [0; MAX_DATA_LEN],
        })
    }

    /// The identifier (11 or 29 bits, see [`CanFrame::extended`]).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// True for a 29-bit identifier.
    pub fn extended(&self) -> bool {
        self.extended
    }

    /// True for a remote (RTR) frame.
    pub fn rtr(&self) -> bool {
        self.rtr
    }

    /// The length code: the data length, or for a remote frame the length it requests.
    pub fn dlc(&self) -> u8 {
        self.len
    }

    /// The data bytes; empty for a remote frame.
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // candump-like, which is what a person reading a failed test wants to see.
        if self.extended {
            write!(f, "CanFrame({:08X}#", self.id)?;
        } else {
            write!(f, "CanFrame({:03X}#", self.id)?;
        }
        if self.rtr {
            write!(f, "R{})", self.len)
        } else {
            for b in self.data() {
                write!(f, "{b:02X}")?;
            }
            write!(f, ")")
        }
    }
}
