//! ODrive CANSimple (firmware 0.6.x) and IMU frame codecs.
//!
//! Layouts checked against ODrive's published CANSimple definitions for firmware 0.6
//! (the DBC-generated `can_simple_messages.hpp` and `ODriveEnums.h` in ODrive's `ros_odrive` and
//! `ODriveArduino` repositories) and, for the differences to 0.5.x, the 0.5 `can-protocol.rst`.
//! `deploy/can/balanced.dbc` describes the same frames; `tests/dbc.rs` keeps the two in agreement.
//!
//! All multi-byte fields are little-endian, floats IEEE-754 binary32. The 11-bit identifier is
//! `node_id << 5 | cmd_id`. "Get" requests are RTR frames (zero-length data frames are accepted
//! as requests too); the matching data frame with the same identifier is the answer.
//!
//! The modules: `node_map` (node ids, wheels, firmware generation, the node map the
//! configuration checks), `enums` (the ODrive enumerations carried on the wire) and
//! `message` (the [`Message`] enum with its encoding and decoding, drive and IMU frames alike).

mod enums;
mod error;
mod message;
mod node_map;
mod signals;

pub use enums::{AxisState, ControlMode, InputMode, ProcedureResult};
pub use message::{DecodeError, Message};
pub use node_map::{CodecConfigError, NodeId, NodeMap, OdriveFirmware, Wheel};
pub use signals::{Signals, MAX_SIGNALS};

/// Identifier of the IMU frame carrying pitch and pitch rate.
pub const IMU_PITCH_ID: u16 = 0x100;
/// Identifier of the IMU frame carrying yaw and yaw rate.
pub const IMU_YAW_ID: u16 = 0x101;

/// CANSimple command identifiers used by this system (lower 5 bits of the CAN id).
pub mod cmd {
    /// Request / answer: protocol, hardware and firmware version.
    pub const GET_VERSION: u8 = 0x00;
    /// Cyclic status from the drive.
    pub const HEARTBEAT: u8 = 0x01;
    /// Emergency stop: the axis disarms.
    pub const ESTOP: u8 = 0x02;
    /// Request / answer: active errors and disarm reason.
    pub const GET_ERROR: u8 = 0x03;
    /// Request an axis state.
    pub const SET_AXIS_STATE: u8 = 0x07;
    /// Cyclic (or requested): position and velocity estimate of the motor.
    pub const GET_ENCODER_ESTIMATES: u8 = 0x09;
    /// Control mode and input mode.
    pub const SET_CONTROLLER_MODE: u8 = 0x0B;
    /// Torque set-point in Nm (motor side). Also feeds the axis watchdog.
    pub const SET_INPUT_TORQUE: u8 = 0x0E;
    /// Cyclic (or requested): Iq set-point and measured Iq, A.
    pub const GET_IQ: u8 = 0x14;
    /// Cyclic (or requested): FET and motor temperature, °C.
    pub const GET_TEMPERATURE: u8 = 0x15;
    /// Cyclic (or requested): DC bus voltage, V, and current, A.
    pub const GET_BUS_VOLTAGE_CURRENT: u8 = 0x17;
    /// Clear the axis errors.
    pub const CLEAR_ERRORS: u8 = 0x18;
    /// Cyclic (or requested): torque target and estimate, N·m.
    pub const GET_TORQUES: u8 = 0x1C;
}

/// Highest CANSimple node id (6 bits).
pub const NODE_ID_MAX: u8 = 0x3F;

#[cfg(test)]
mod tests;
