//! The bus-independent CAN frame.
//!
//! Classic CAN only for now (11/29-bit identifier, 0..=8 data bytes, RTR). CAN FD would be a
//! second frame type next to this one; the shm bus payload already reserves 64 data bytes and a
//! flags byte so that its wire layout does not have to change for FD.

use thiserror::Error;

/// Largest 11-bit identifier.
pub const STANDARD_ID_MAX: u16 = 0x7FF;
/// Largest 29-bit identifier.
pub const EXTENDED_ID_MAX: u32 = 0x1FFF_FFFF;
/// Largest classic CAN payload.
pub const CLASSIC_MAX_LEN: usize = 8;

/// A CAN identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// 11-bit base frame format identifier.
    Standard(u16),
    /// 29-bit extended frame format identifier.
    Extended(u32),
}

impl CanId {
    /// An 11-bit identifier, checked.
    pub const fn standard(id: u16) -> Result<Self, FrameError> {
        if id > STANDARD_ID_MAX {
            Err(FrameError::IdOutOfRange(id as u32))
        } else {
            Ok(CanId::Standard(id))
        }
    }

    /// A 29-bit identifier, checked.
    pub const fn extended(id: u32) -> Result<Self, FrameError> {
        if id > EXTENDED_ID_MAX {
            Err(FrameError::IdOutOfRange(id))
        } else {
            Ok(CanId::Extended(id))
        }
    }

    /// The raw identifier value, without any format flag.
    pub const fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id as u32,
            CanId::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit identifier.
    pub const fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// The identifier does not fit its format (11 or 29 bits).
    #[error("CAN identifier {0:#x} out of range for its format")]
    IdOutOfRange(u32),
    /// More than 8 data bytes, or a DLC above 8, for a classic frame.
    #[error("classic CAN frames carry at most 8 bytes, got {0}")]
    TooLong(usize),
}

/// A classic CAN frame. `Copy`, fixed size, never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: CanId,
    rtr: bool,
    len: u8,
    data: [u8; CLASSIC_MAX_LEN],
}

impl CanFrame {
    /// A data frame of identifier 0 and no data: what fills a receive buffer before frames
    /// are written into it.
    pub const EMPTY: CanFrame = CanFrame {
        id: CanId::Standard(0),
        rtr: false,
        len: 0,
        data: [0; CLASSIC_MAX_LEN],
    };

    /// A data frame carrying `data` (0..=8 bytes).
    pub fn new_data(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > CLASSIC_MAX_LEN {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut buf = [0u8; CLASSIC_MAX_LEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            rtr: false,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A remote (RTR) frame with the given DLC (0..=8) and no data.
    pub fn new_remote(id: CanId, dlc: u8) -> Result<Self, FrameError> {
        if dlc as usize > CLASSIC_MAX_LEN {
            return Err(FrameError::TooLong(dlc as usize));
        }
        Ok(CanFrame {
            id,
            rtr: true,
            len: dlc,
            data: [0; CLASSIC_MAX_LEN],
        })
    }

    /// Infallible constructor for codecs that build frames from fixed-size arrays.
    pub(crate) const fn from_parts(id: CanId, len: u8, data: [u8; CLASSIC_MAX_LEN]) -> Self {
        CanFrame {
            id,
            rtr: false,
            len,
            data,
        }
    }

    /// Infallible remote-frame constructor for codecs.
    pub(crate) const fn remote_const(id: CanId) -> Self {
        CanFrame {
            id,
            rtr: true,
            len: 0,
            data: [0; CLASSIC_MAX_LEN],
        }
    }

    /// The identifier.
    pub const fn id(&self) -> CanId {
        self.id
    }

    /// Whether this is a remote (RTR) frame.
    pub const fn is_remote(&self) -> bool {
        self.rtr
    }

    /// The data length code (for RTR frames: the requested length).
    pub const fn dlc(&self) -> u8 {
        self.len
    }

    /// The payload; empty for RTR frames.
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..self.len as usize]
        }
    }
}

impl core::fmt::Display for CanFrame {
    /// candump-like: `123#DEADBEEF`, `12345678#R`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.id {
            CanId::Standard(id) => write!(f, "{id:03X}#")?,
            CanId::Extended(id) => write!(f, "{id:08X}#")?,
        }
        if self.rtr {
            return write!(f, "R{}", self.len);
        }
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(CanId::standard(0x800), Err(FrameError::IdOutOfRange(0x800)));
        assert!(CanId::extended(EXTENDED_ID_MAX).is_ok());
        assert!(CanId::extended(EXTENDED_ID_MAX + 1).is_err());
    }

    #[test]
    fn data_and_remote_frames() {
        let id = CanId::Standard(0x21);
        let f = CanFrame::new_data(id, &[1, 2, 3]).unwrap();
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.dlc(), 3);
        assert!(!f.is_remote());
        assert_eq!(CanFrame::new_data(id, &[0; 9]), Err(FrameError::TooLong(9)));
        let r = CanFrame::new_remote(id, 8).unwrap();
        assert!(r.is_remote());
        assert_eq!(r.dlc(), 8);
        assert!(r.data().is_empty());
        assert!(CanFrame::new_remote(id, 9).is_err());
        assert_eq!(f.to_string(), "021#010203");
        assert_eq!(r.to_string(), "021#R8");
    }
}
