//! Why a frame did not decode.

use thiserror::Error;

use crate::frame::CanId;

/// Why a frame did not decode. Every malformed input maps to one of these; decoding never
/// panics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The identifier belongs to no configured node and no IMU frame (extended ids included).
    #[error("unknown CAN id {0:?}")]
    UnknownId(CanId),
    /// A configured node, but a command this system does not use.
    #[error("unknown command {cmd:#04x} for node {node}")]
    UnknownCommand {
        /// Node id.
        node: u8,
        /// Command id.
        cmd: u8,
    },
    /// The data length does not fit the message.
    #[error("wrong DLC {got} for id {id:#05x} (expected {expected})")]
    WrongDlc {
        /// Identifier.
        id: u16,
        /// Length the layout needs.
        expected: u8,
        /// Length received.
        got: u8,
    },
    /// An RTR frame where the protocol defines no request.
    #[error("unexpected remote frame for id {0:#05x}")]
    UnexpectedRemote(u16),
    /// An enumerated field carries a value outside its definition.
    #[error("{field} value {value} out of range")]
    OutOfRange {
        /// Signal name as in the DBC.
        field: &'static str,
        /// Raw value.
        value: u32,
    },
    /// A float field is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// Signal name as in the DBC.
        field: &'static str,
    },
}
