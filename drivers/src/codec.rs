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

use thiserror::Error;

use crate::frame::{CanFrame, CanId, CLASSIC_MAX_LEN};

/// Identifier of the IMU frame carrying pitch and pitch rate.
pub const IMU_PITCH_ID: u16 = 0x100;
/// Identifier of the IMU frame carrying yaw and yaw rate.
pub const IMU_YAW_ID: u16 = 0x101;

/// CANSimple command identifiers used by this system (lower 5 bits of the CAN id).
pub mod cmd {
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
    /// Clear the axis errors.
    pub const CLEAR_ERRORS: u8 = 0x18;
    /// Request / answer: torque target and estimate.
    pub const GET_TORQUES: u8 = 0x1C;
}

/// Highest CANSimple node id (6 bits).
pub const NODE_ID_MAX: u8 = 0x3F;

/// A CANSimple node id, 0..=63.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// A node id, `None` above 63.
    pub const fn new(id: u8) -> Option<Self> {
        if id <= NODE_ID_MAX {
            Some(NodeId(id))
        } else {
            None
        }
    }

    /// The raw value.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// The 11-bit CAN identifier of `cmd` on this node.
    pub const fn can_id(self, cmd: u8) -> u16 {
        ((self.0 as u16) << 5) | (cmd as u16 & 0x1F)
    }
}

/// Which wheel a drive node moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wheel {
    /// Wheel 1 of the model.
    Right,
    /// Wheel 2 of the model.
    Left,
}

/// ODrive firmware generation. CANSimple changed meaning and layout between them
/// (0.5.x: Get_Motor_Error at 0x03, heartbeat with error flags; 0.6.x: Get_Error at 0x03,
/// heartbeat with procedure result, Get_Torques at 0x1C where 0.5.x had Get_ADC_Voltage).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OdriveFirmware {
    /// Firmware 0.5.x (ODrive v3.x). Not supported.
    V0_5,
    /// Firmware 0.6.x (ODrive Pro, S1, Micro).
    V0_6,
}

/// Why a [`NodeMap`] was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CodecConfigError {
    /// Only 0.6.x is implemented; 0.5.x reuses command ids with other meanings.
    #[error("ODrive firmware {0:?} is not supported: only 0.6.x (V0_6) is implemented")]
    UnsupportedFirmware(OdriveFirmware),
    /// Node ids are 6 bits.
    #[error("ODrive node id {0} out of range (0..=63)")]
    NodeIdOutOfRange(u8),
    /// Both wheels on one node.
    #[error("right and left wheel share node id {0}")]
    DuplicateNode(u8),
    /// The node's 32 identifiers include an IMU frame identifier.
    #[error("node id {node} collides with IMU frame id {imu_id:#05x}")]
    CollidesWithImu {
        /// The offending node id.
        node: u8,
        /// The IMU identifier inside its range.
        imu_id: u16,
    },
}

/// Which drive node serves which wheel, and the firmware generation they speak.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeMap {
    right: NodeId,
    left: NodeId,
    firmware: OdriveFirmware,
}

impl Default for NodeMap {
    /// Right wheel on node 0, left wheel on node 1, firmware 0.6.x.
    fn default() -> Self {
        NodeMap {
            right: NodeId(0),
            left: NodeId(1),
            firmware: OdriveFirmware::V0_6,
        }
    }
}

impl NodeMap {
    /// Checks and builds a node map.
    pub fn new(right: u8, left: u8, firmware: OdriveFirmware) -> Result<Self, CodecConfigError> {
        if firmware != OdriveFirmware::V0_6 {
            return Err(CodecConfigError::UnsupportedFirmware(firmware));
        }
        let r = NodeId::new(right).ok_or(CodecConfigError::NodeIdOutOfRange(right))?;
        let l = NodeId::new(left).ok_or(CodecConfigError::NodeIdOutOfRange(left))?;
        if right == left {
            return Err(CodecConfigError::DuplicateNode(right));
        }
        for node in [r, l] {
            for imu_id in [IMU_PITCH_ID, IMU_YAW_ID] {
                if imu_id >> 5 == node.0 as u16 {
                    return Err(CodecConfigError::CollidesWithImu {
                        node: node.0,
                        imu_id,
                    });
                }
            }
        }
        Ok(NodeMap {
            right: r,
            left: l,
            firmware,
        })
    }

    /// The node of a wheel.
    pub const fn node(&self, wheel: Wheel) -> NodeId {
        match wheel {
            Wheel::Right => self.right,
            Wheel::Left => self.left,
        }
    }

    /// The wheel a node serves, if any.
    pub fn wheel(&self, node: NodeId) -> Option<Wheel> {
        if node == self.right {
            Some(Wheel::Right)
        } else if node == self.left {
            Some(Wheel::Left)
        } else {
            None
        }
    }

    /// The firmware generation.
    pub const fn firmware(&self) -> OdriveFirmware {
        self.firmware
    }

    /// The identifiers a node consumes when it is the controller, for kernel receive filters:
    /// drive status and IMU, and the commands to its drives, so that another controller's
    /// frames are heard (a SocketCAN socket never receives its own, an shm endpoint neither).
    pub fn controller_rx_ids(&self) -> [u16; 20] {
        let mut ids = [0u16; 20];
        let mut i = 0;
        for node in [self.right, self.left] {
            for c in [
                cmd::HEARTBEAT,
                cmd::GET_ERROR,
                cmd::GET_ENCODER_ESTIMATES,
                cmd::GET_TORQUES,
                cmd::ESTOP,
                cmd::SET_AXIS_STATE,
                cmd::SET_CONTROLLER_MODE,
                cmd::SET_INPUT_TORQUE,
                cmd::CLEAR_ERRORS,
            ] {
                ids[i] = node.can_id(c);
                i += 1;
            }
        }
        ids[18] = IMU_PITCH_ID;
        ids[19] = IMU_YAW_ID;
        ids
    }

    /// The identifiers a simulated drive pair consumes (commands and requests to both nodes).
    pub fn drives_rx_ids(&self) -> [u16; 16] {
        let mut ids = [0u16; 16];
        let mut i = 0;
        for node in [self.right, self.left] {
            for c in [
                cmd::ESTOP,
                cmd::GET_ERROR,
                cmd::SET_AXIS_STATE,
                cmd::GET_ENCODER_ESTIMATES,
                cmd::SET_CONTROLLER_MODE,
                cmd::SET_INPUT_TORQUE,
                cmd::CLEAR_ERRORS,
                cmd::GET_TORQUES,
            ] {
                ids[i] = node.can_id(c);
                i += 1;
            }
        }
        ids
    }
}

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident : $field:literal { $($(#[$vm:meta])* $var:ident = $val:literal,)* }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $var = $val,)* }

        impl $name {
            /// Name of the field in decode errors.
            pub const FIELD: &'static str = $field;

            /// The wire value.
            pub const fn raw(self) -> u32 { self as u32 }

            /// Parses a wire value.
            pub const fn from_raw(v: u32) -> Result<Self, DecodeError> {
                match v {
                    $($val => Ok($name::$var),)*
                    _ => Err(DecodeError::OutOfRange { field: $field, value: v }),
                }
            }
        }
    };
}

wire_enum! {
    /// `ODrive.Axis.AxisState`.
    AxisState: "Axis_State" {
        /// Undefined.
        Undefined = 0,
        /// Disarmed, no PWM.
        Idle = 1,
        /// Startup sequence.
        StartupSequence = 2,
        /// Full calibration.
        FullCalibrationSequence = 3,
        /// Motor calibration.
        MotorCalibration = 4,
        /// Sensorless control.
        SensorlessControl = 5,
        /// Encoder index search.
        EncoderIndexSearch = 6,
        /// Encoder offset calibration.
        EncoderOffsetCalibration = 7,
        /// Armed, closed-loop control.
        ClosedLoopControl = 8,
        /// Lock-in spin.
        LockinSpin = 9,
        /// Encoder direction find.
        EncoderDirFind = 10,
        /// Homing.
        Homing = 11,
        /// Hall polarity calibration.
        EncoderHallPolarityCalibration = 12,
        /// Hall phase calibration.
        EncoderHallPhaseCalibration = 13,
        /// Anticogging calibration.
        AnticoggingCalibration = 14,
        /// Harmonic calibration.
        HarmonicCalibration = 15,
        /// Harmonic calibration, commutation encoder.
        HarmonicCalibrationCommutation = 16,
    }
}

wire_enum! {
    /// `ODrive.ProcedureResult` as reported in the heartbeat.
    ProcedureResult: "Procedure_Result" {
        /// Success.
        Success = 0,
        /// A procedure is running.
        Busy = 1,
        /// Cancelled.
        Cancelled = 2,
        /// The axis disarmed; `Get_Error` tells why.
        Disarmed = 3,
        /// No response.
        NoResponse = 4,
        /// Pole pairs / CPR mismatch.
        PolePairCprMismatch = 5,
        /// Phase resistance out of range.
        PhaseResistanceOutOfRange = 6,
        /// Phase inductance out of range.
        PhaseInductanceOutOfRange = 7,
        /// Unbalanced phases.
        UnbalancedPhases = 8,
        /// Invalid motor type.
        InvalidMotorType = 9,
        /// Illegal hall state.
        IllegalHallState = 10,
        /// Timeout.
        Timeout = 11,
        /// Homing without endstop.
        HomingWithoutEndstop = 12,
        /// Invalid state.
        InvalidState = 13,
        /// Not calibrated.
        NotCalibrated = 14,
        /// Not converging.
        NotConverging = 15,
    }
}

wire_enum! {
    /// `ODrive.Controller.ControlMode`.
    ControlMode: "Control_Mode" {
        /// Voltage control.
        VoltageControl = 0,
        /// Torque control (what this system uses).
        TorqueControl = 1,
        /// Velocity control.
        VelocityControl = 2,
        /// Position control.
        PositionControl = 3,
    }
}

wire_enum! {
    /// `ODrive.Controller.InputMode`.
    InputMode: "Input_Mode" {
        /// Inactive.
        Inactive = 0,
        /// Set-points pass through unfiltered (what this system uses).
        Passthrough = 1,
        /// Velocity ramp.
        VelRamp = 2,
        /// Position filter.
        PosFilter = 3,
        /// Mix channels.
        MixChannels = 4,
        /// Trapezoidal trajectory.
        TrapTraj = 5,
        /// Torque ramp.
        TorqueRamp = 6,
        /// Mirror.
        Mirror = 7,
        /// Tuning.
        Tuning = 8,
    }
}

/// One message of the system's CAN traffic.
///
/// Physical values are the drive's own units (motor turns, turns/s, motor-side Nm); convert
/// to wheel units with [`crate::units::WheelDrive`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Drive → controller, cyclic (0x01).
    Heartbeat {
        /// Sending node.
        node: NodeId,
        /// `ODrive.Error` bit set currently active.
        axis_error: u32,
        /// Current axis state.
        axis_state: AxisState,
        /// Result of the last procedure.
        procedure_result: ProcedureResult,
        /// Trajectory done flag.
        trajectory_done: bool,
    },
    /// Controller → drive (0x02): disarm now.
    Estop {
        /// Target node.
        node: NodeId,
    },
    /// Controller → drive, RTR (0x03): ask for [`Message::Error`].
    GetError {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x03): answer to [`Message::GetError`].
    Error {
        /// Sending node.
        node: NodeId,
        /// Active `ODrive.Error` bits.
        active_errors: u32,
        /// The errors that disarmed the axis.
        disarm_reason: u32,
    },
    /// Controller → drive (0x07).
    SetAxisState {
        /// Target node.
        node: NodeId,
        /// Requested state (IDLE = 1, CLOSED_LOOP_CONTROL = 8).
        state: AxisState,
    },
    /// Controller → drive, RTR (0x09): ask for [`Message::EncoderEstimates`].
    GetEncoderEstimates {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x09), cyclic.
    EncoderEstimates {
        /// Sending node.
        node: NodeId,
        /// Motor position, turns.
        pos_turns: f32,
        /// Motor velocity, turns/s.
        vel_turns_s: f32,
    },
    /// Controller → drive (0x0B).
    SetControllerMode {
        /// Target node.
        node: NodeId,
        /// Control mode.
        control_mode: ControlMode,
        /// Input mode.
        input_mode: InputMode,
    },
    /// Controller → drive (0x0E): motor torque set-point. Feeds the drive's watchdog.
    SetInputTorque {
        /// Target node.
        node: NodeId,
        /// Motor-side torque, Nm.
        torque_nm: f32,
    },
    /// Controller → drive (0x18).
    ClearErrors {
        /// Target node.
        node: NodeId,
        /// Blink the LED to identify the drive.
        identify: bool,
    },
    /// Controller → drive, RTR (0x1C): ask for [`Message::Torques`].
    GetTorques {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x1C).
    Torques {
        /// Sending node.
        node: NodeId,
        /// Torque target, Nm.
        target_nm: f32,
        /// Torque estimate, Nm.
        estimate_nm: f32,
    },
    /// IMU → controller (0x100).
    ImuPitch {
        /// Pitch θ, rad, positive = forward lean.
        pitch_rad: f32,
        /// θ̇, rad/s.
        pitch_rate_rad_s: f32,
    },
    /// IMU → controller (0x101).
    ImuYaw {
        /// Yaw δ, rad, counter-clockwise seen from above.
        yaw_rad: f32,
        /// ω = δ̇, rad/s.
        yaw_rate_rad_s: f32,
    },
}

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

#[inline]
fn u32_at(d: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&d[at..at + 4]);
    u32::from_le_bytes(b)
}

#[inline]
fn f32_at(d: &[u8], at: usize, field: &'static str) -> Result<f32, DecodeError> {
    let v = f32::from_bits(u32_at(d, at));
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::NonFinite { field })
    }
}

#[inline]
fn two_words(a: u32, b: u32) -> [u8; CLASSIC_MAX_LEN] {
    let mut d = [0u8; CLASSIC_MAX_LEN];
    d[..4].copy_from_slice(&a.to_le_bytes());
    d[4..].copy_from_slice(&b.to_le_bytes());
    d
}

impl Message {
    /// The node a drive message is for or from; `None` for IMU frames.
    pub const fn node(&self) -> Option<NodeId> {
        use Message::*;
        match *self {
            Heartbeat { node, .. }
            | Estop { node }
            | GetError { node }
            | Error { node, .. }
            | SetAxisState { node, .. }
            | GetEncoderEstimates { node }
            | EncoderEstimates { node, .. }
            | SetControllerMode { node, .. }
            | SetInputTorque { node, .. }
            | ClearErrors { node, .. }
            | GetTorques { node }
            | Torques { node, .. } => Some(node),
            ImuPitch { .. } | ImuYaw { .. } => None,
        }
    }

    /// Whether every float field is finite. `encode` sends what it is given, so callers
    /// building messages from computed values check this first (decode enforces it).
    pub fn is_finite(&self) -> bool {
        use Message::*;
        match *self {
            EncoderEstimates {
                pos_turns: a,
                vel_turns_s: b,
                ..
            }
            | Torques {
                target_nm: a,
                estimate_nm: b,
                ..
            }
            | ImuPitch {
                pitch_rad: a,
                pitch_rate_rad_s: b,
            }
            | ImuYaw {
                yaw_rad: a,
                yaw_rate_rad_s: b,
            } => a.is_finite() && b.is_finite(),
            SetInputTorque { torque_nm, .. } => torque_nm.is_finite(),
            _ => true,
        }
    }

    /// The frame for this message. Infallible and allocation-free.
    pub fn encode(&self) -> CanFrame {
        use Message::*;
        let std = |node: NodeId, c: u8| CanId::Standard(node.can_id(c));
        match *self {
            Heartbeat {
                node,
                axis_error,
                axis_state,
                procedure_result,
                trajectory_done,
            } => {
                let mut d = [0u8; 8];
                d[..4].copy_from_slice(&axis_error.to_le_bytes());
                d[4] = axis_state as u8;
                d[5] = procedure_result as u8;
                d[6] = trajectory_done as u8;
                CanFrame::from_parts(std(node, cmd::HEARTBEAT), 8, d)
            }
            Estop { node } => CanFrame::from_parts(std(node, cmd::ESTOP), 0, [0; 8]),
            GetError { node } => CanFrame::remote_const(std(node, cmd::GET_ERROR)),
            Error {
                node,
                active_errors,
                disarm_reason,
            } => CanFrame::from_parts(
                std(node, cmd::GET_ERROR),
                8,
                two_words(active_errors, disarm_reason),
            ),
            SetAxisState { node, state } => {
                CanFrame::from_parts(std(node, cmd::SET_AXIS_STATE), 8, two_words(state.raw(), 0))
            }
            GetEncoderEstimates { node } => {
                CanFrame::remote_const(std(node, cmd::GET_ENCODER_ESTIMATES))
            }
            EncoderEstimates {
                node,
                pos_turns,
                vel_turns_s,
            } => CanFrame::from_parts(
                std(node, cmd::GET_ENCODER_ESTIMATES),
                8,
                two_words(pos_turns.to_bits(), vel_turns_s.to_bits()),
            ),
            SetControllerMode {
                node,
                control_mode,
                input_mode,
            } => CanFrame::from_parts(
                std(node, cmd::SET_CONTROLLER_MODE),
                8,
                two_words(control_mode.raw(), input_mode.raw()),
            ),
            SetInputTorque { node, torque_nm } => CanFrame::from_parts(
                std(node, cmd::SET_INPUT_TORQUE),
                8,
                two_words(torque_nm.to_bits(), 0),
            ),
            ClearErrors { node, identify } => {
                let mut d = [0u8; 8];
                d[0] = identify as u8;
                CanFrame::from_parts(std(node, cmd::CLEAR_ERRORS), 1, d)
            }
            GetTorques { node } => CanFrame::remote_const(std(node, cmd::GET_TORQUES)),
            Torques {
                node,
                target_nm,
                estimate_nm,
            } => CanFrame::from_parts(
                std(node, cmd::GET_TORQUES),
                8,
                two_words(target_nm.to_bits(), estimate_nm.to_bits()),
            ),
            ImuPitch {
                pitch_rad,
                pitch_rate_rad_s,
            } => CanFrame::from_parts(
                CanId::Standard(IMU_PITCH_ID),
                8,
                two_words(pitch_rad.to_bits(), pitch_rate_rad_s.to_bits()),
            ),
            ImuYaw {
                yaw_rad,
                yaw_rate_rad_s,
            } => CanFrame::from_parts(
                CanId::Standard(IMU_YAW_ID),
                8,
                two_words(yaw_rad.to_bits(), yaw_rate_rad_s.to_bits()),
            ),
        }
    }

    /// Decodes a frame addressed to or sent by the nodes of `map`, or an IMU frame.
    ///
    /// Data frames may be longer than the layout needs (padding is ignored, as the drives do);
    /// shorter is [`DecodeError::WrongDlc`]. A zero-length data frame on a "Get" command is a
    /// request, like the RTR frame.
    pub fn decode(frame: &CanFrame, map: &NodeMap) -> Result<Message, DecodeError> {
        let id = match frame.id() {
            CanId::Standard(id) => id,
            ext @ CanId::Extended(_) => return Err(DecodeError::UnknownId(ext)),
        };
        let d = frame.data();
        let len = frame.dlc();
        let rtr = frame.is_remote();
        let need = |n: u8| -> Result<(), DecodeError> {
            if rtr {
                Err(DecodeError::UnexpectedRemote(id))
            } else if len < n {
                Err(DecodeError::WrongDlc {
                    id,
                    expected: n,
                    got: len,
                })
            } else {
                Ok(())
            }
        };

        if id == IMU_PITCH_ID {
            need(8)?;
            return Ok(Message::ImuPitch {
                pitch_rad: f32_at(d, 0, "Pitch")?,
                pitch_rate_rad_s: f32_at(d, 4, "Pitch_Rate")?,
            });
        }
        if id == IMU_YAW_ID {
            need(8)?;
            return Ok(Message::ImuYaw {
                yaw_rad: f32_at(d, 0, "Yaw")?,
                yaw_rate_rad_s: f32_at(d, 4, "Yaw_Rate")?,
            });
        }

        // `id` is at most 0x7FF here only if it came from a valid frame; mask anyway so that
        // no input can produce a node id above 63.
        let node_raw = ((id >> 5) & 0x3F) as u8;
        let node = NodeId(node_raw);
        if id > 0x7FF || map.wheel(node).is_none() {
            return Err(DecodeError::UnknownId(CanId::Standard(id)));
        }
        let c = (id & 0x1F) as u8;
        // Requests: RTR of any DLC, or an empty data frame.
        let is_request = rtr || len == 0;

        match c {
            cmd::HEARTBEAT => {
                need(7)?;
                Ok(Message::Heartbeat {
                    node,
                    axis_error: u32_at(d, 0),
                    axis_state: AxisState::from_raw(d[4] as u32)?,
                    procedure_result: ProcedureResult::from_raw(d[5] as u32)?,
                    trajectory_done: d[6] & 1 != 0,
                })
            }
            cmd::ESTOP => {
                if rtr {
                    return Err(DecodeError::UnexpectedRemote(id));
                }
                Ok(Message::Estop { node })
            }
            cmd::GET_ERROR if is_request => Ok(Message::GetError { node }),
            cmd::GET_ERROR => {
                need(8)?;
                Ok(Message::Error {
                    node,
                    active_errors: u32_at(d, 0),
                    disarm_reason: u32_at(d, 4),
                })
            }
            cmd::SET_AXIS_STATE => {
                need(4)?;
                Ok(Message::SetAxisState {
                    node,
                    state: AxisState::from_raw(u32_at(d, 0))?,
                })
            }
            cmd::GET_ENCODER_ESTIMATES if is_request => Ok(Message::GetEncoderEstimates { node }),
            cmd::GET_ENCODER_ESTIMATES => {
                need(8)?;
                Ok(Message::EncoderEstimates {
                    node,
                    pos_turns: f32_at(d, 0, "Pos_Estimate")?,
                    vel_turns_s: f32_at(d, 4, "Vel_Estimate")?,
                })
            }
            cmd::SET_CONTROLLER_MODE => {
                need(8)?;
                Ok(Message::SetControllerMode {
                    node,
                    control_mode: ControlMode::from_raw(u32_at(d, 0))?,
                    input_mode: InputMode::from_raw(u32_at(d, 4))?,
                })
            }
            cmd::SET_INPUT_TORQUE => {
                need(4)?;
                Ok(Message::SetInputTorque {
                    node,
                    torque_nm: f32_at(d, 0, "Input_Torque")?,
                })
            }
            cmd::CLEAR_ERRORS => {
                if rtr {
                    return Err(DecodeError::UnexpectedRemote(id));
                }
                Ok(Message::ClearErrors {
                    node,
                    identify: d.first().is_some_and(|b| *b != 0),
                })
            }
            cmd::GET_TORQUES if is_request => Ok(Message::GetTorques { node }),
            cmd::GET_TORQUES => {
                need(8)?;
                Ok(Message::Torques {
                    node,
                    target_nm: f32_at(d, 0, "Torque_Target")?,
                    estimate_nm: f32_at(d, 4, "Torque_Estimate")?,
                })
            }
            _ => Err(DecodeError::UnknownCommand {
                node: node_raw,
                cmd: c,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n(i: u8) -> NodeId {
        NodeId::new(i).unwrap()
    }

    #[test]
    fn node_map_validation() {
        assert_eq!(
            NodeMap::new(0, 1, OdriveFirmware::V0_6),
            Ok(NodeMap::default())
        );
        assert_eq!(
            NodeMap::new(0, 1, OdriveFirmware::V0_5),
            Err(CodecConfigError::UnsupportedFirmware(OdriveFirmware::V0_5))
        );
        assert_eq!(
            NodeMap::new(64, 1, OdriveFirmware::V0_6),
            Err(CodecConfigError::NodeIdOutOfRange(64))
        );
        assert_eq!(
            NodeMap::new(3, 3, OdriveFirmware::V0_6),
            Err(CodecConfigError::DuplicateNode(3))
        );
        assert!(matches!(
            NodeMap::new(8, 1, OdriveFirmware::V0_6),
            Err(CodecConfigError::CollidesWithImu { node: 8, .. })
        ));
    }

    #[test]
    fn id_is_node_shifted_or_cmd() {
        // Example from the ODrive documentation: node 1, command 0x0C -> 0x2C.
        assert_eq!(n(1).can_id(0x0C), 0x2C);
        let f = Message::SetInputTorque {
            node: n(1),
            torque_nm: 1.5,
        }
        .encode();
        assert_eq!(f.id(), CanId::Standard(0x2E));
        assert_eq!(f.data(), &[0x00, 0x00, 0xC0, 0x3F, 0, 0, 0, 0]);
    }

    #[test]
    fn heartbeat_layout() {
        let m = Message::Heartbeat {
            node: n(0),
            axis_error: 0x0100_0000,
            axis_state: AxisState::ClosedLoopControl,
            procedure_result: ProcedureResult::Busy,
            trajectory_done: true,
        };
        let f = m.encode();
        assert_eq!(f.id(), CanId::Standard(0x001));
        assert_eq!(f.data(), &[0, 0, 0, 1, 8, 1, 1, 0]);
        assert_eq!(Message::decode(&f, &NodeMap::default()), Ok(m));
    }

    #[test]
    fn requests_are_rtr_and_empty_frames_decode_as_requests() {
        let map = NodeMap::default();
        let r = Message::GetEncoderEstimates { node: n(1) }.encode();
        assert!(r.is_remote());
        assert_eq!(r.id(), CanId::Standard(0x29));
        assert_eq!(
            Message::decode(&r, &map),
            Ok(Message::GetEncoderEstimates { node: n(1) })
        );
        let empty = CanFrame::new_data(CanId::Standard(0x3C), &[]).unwrap();
        assert_eq!(
            Message::decode(&empty, &map),
            Ok(Message::GetTorques { node: n(1) })
        );
        // An 8-byte data frame on a Get id is the answer, not a request.
        let ans = CanFrame::new_data(CanId::Standard(0x3C), &[0; 8]).unwrap();
        assert!(matches!(
            Message::decode(&ans, &map),
            Ok(Message::Torques { .. })
        ));
    }

    #[test]
    fn decode_errors_are_distinct() {
        let map = NodeMap::default();
        let f = |id: u16, d: &[u8]| CanFrame::new_data(CanId::Standard(id), d).unwrap();
        assert_eq!(
            Message::decode(&f(0x009, &[0; 5]), &map),
            Err(DecodeError::WrongDlc {
                id: 0x009,
                expected: 8,
                got: 5
            })
        );
        assert_eq!(
            Message::decode(&f(0x00C, &[0; 8]), &map),
            Err(DecodeError::UnknownCommand { node: 0, cmd: 0x0C })
        );
        assert_eq!(
            Message::decode(&f(0x041, &[0; 8]), &map),
            Err(DecodeError::UnknownId(CanId::Standard(0x041)))
        );
        let ext = CanFrame::new_data(CanId::Extended(0x001), &[0; 8]).unwrap();
        assert_eq!(
            Message::decode(&ext, &map),
            Err(DecodeError::UnknownId(CanId::Extended(0x001)))
        );
        assert_eq!(
            Message::decode(&f(0x007, &[99, 0, 0, 0]), &map),
            Err(DecodeError::OutOfRange {
                field: "Axis_State",
                value: 99
            })
        );
        assert_eq!(
            Message::decode(&f(0x00B, &[1, 0, 0, 0, 9, 0, 0, 0]), &map),
            Err(DecodeError::OutOfRange {
                field: "Input_Mode",
                value: 9
            })
        );
        let nan = f32::NAN.to_le_bytes();
        assert_eq!(
            Message::decode(&f(0x00E, &nan), &map),
            Err(DecodeError::NonFinite {
                field: "Input_Torque"
            })
        );
        let inf = f32::INFINITY.to_le_bytes();
        let mut d = [0u8; 8];
        d[4..].copy_from_slice(&inf);
        assert_eq!(
            Message::decode(&f(IMU_YAW_ID, &d), &map),
            Err(DecodeError::NonFinite { field: "Yaw_Rate" })
        );
        let rtr = CanFrame::new_remote(CanId::Standard(0x001), 8).unwrap();
        assert_eq!(
            Message::decode(&rtr, &map),
            Err(DecodeError::UnexpectedRemote(0x001))
        );
    }

    #[test]
    fn short_torque_command_from_other_tools_is_accepted() {
        // ODrive's own examples send Set_Input_Torque as a bare 4-byte float.
        let f = CanFrame::new_data(CanId::Standard(0x00E), &(-0.25f32).to_le_bytes()).unwrap();
        assert_eq!(
            Message::decode(&f, &NodeMap::default()),
            Ok(Message::SetInputTorque {
                node: n(0),
                torque_nm: -0.25
            })
        );
    }

    #[test]
    fn rx_id_sets() {
        let map = NodeMap::default();
        assert_eq!(
            map.controller_rx_ids(),
            [
                0x001, 0x003, 0x009, 0x01C, 0x002, 0x007, 0x00B, 0x00E, 0x018, 0x021, 0x023, 0x029,
                0x03C, 0x022, 0x027, 0x02B, 0x02E, 0x038, 0x100, 0x101
            ]
        );
        assert!(map.drives_rx_ids().contains(&0x02E));
        assert!(!map.drives_rx_ids().contains(&0x001));
    }
}
