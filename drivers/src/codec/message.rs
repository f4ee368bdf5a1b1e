//! The [`Message`] enum of the system's CAN traffic (ODrive CANSimple and IMU frames) and its
//! encoding to and decoding from frames: one match each, so that every identifier has one
//! layout.

pub use super::error::DecodeError;
use super::{
    cmd, AxisState, ControlMode, InputMode, NodeId, NodeMap, ProcedureResult, IMU_PITCH_ID,
    IMU_YAW_ID,
};
use crate::frame::{CanFrame, CanId, CLASSIC_MAX_LEN};

/// One message of the system's CAN traffic.
///
/// Physical values are the drive's own units (motor turns, turns/s, motor-side Nm); convert
/// to wheel units with [`crate::units::WheelDrive`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Controller → drive, RTR (0x00): ask for [`Message::Version`].
    GetVersion {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x00): answer to [`Message::GetVersion`].
    Version {
        /// Sending node.
        node: NodeId,
        /// CANSimple protocol version (2 for firmware 0.6).
        protocol: u8,
        /// Hardware major, minor, variant.
        hw: [u8; 3],
        /// Firmware major, minor, revision, and 1 for an unreleased build.
        fw: [u8; 4],
    },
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
    /// Controller → drive, RTR (0x14): ask for [`Message::Iq`].
    GetIq {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x14), cyclic or answer: the current controller's Iq.
    Iq {
        /// Sending node.
        node: NodeId,
        /// Iq set-point, A.
        setpoint_a: f32,
        /// Iq measured, A.
        measured_a: f32,
    },
    /// Controller → drive, RTR (0x15): ask for [`Message::Temperature`].
    GetTemperature {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x15), cyclic or answer.
    Temperature {
        /// Sending node.
        node: NodeId,
        /// Power stage (FET) temperature, °C.
        fet_c: f32,
        /// Motor thermistor temperature, °C.
        motor_c: f32,
    },
    /// Controller → drive, RTR (0x17): ask for [`Message::BusVoltageCurrent`].
    GetBusVoltageCurrent {
        /// Target node.
        node: NodeId,
    },
    /// Drive → controller (0x17), cyclic or answer: the drive's DC bus.
    BusVoltageCurrent {
        /// Sending node.
        node: NodeId,
        /// DC bus voltage, V.
        voltage_v: f32,
        /// DC bus current, A (positive drawn from the battery).
        current_a: f32,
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
    /// Drive → controller (0x1C), cyclic or answer.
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
            GetVersion { node }
            | Version { node, .. }
            | GetIq { node }
            | Iq { node, .. }
            | GetTemperature { node }
            | Temperature { node, .. }
            | GetBusVoltageCurrent { node }
            | BusVoltageCurrent { node, .. }
            | Heartbeat { node, .. }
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
            | Iq {
                setpoint_a: a,
                measured_a: b,
                ..
            }
            | Temperature {
                fet_c: a,
                motor_c: b,
                ..
            }
            | BusVoltageCurrent {
                voltage_v: a,
                current_a: b,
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
        let two_floats = |node: NodeId, c: u8, a: f32, b: f32| {
            CanFrame::from_parts(std(node, c), 8, two_words(a.to_bits(), b.to_bits()))
        };
        match *self {
            GetVersion { node } => CanFrame::remote_const(std(node, cmd::GET_VERSION)),
            Version {
                node,
                protocol,
                hw,
                fw,
            } => CanFrame::from_parts(
                std(node, cmd::GET_VERSION),
                8,
                [protocol, hw[0], hw[1], hw[2], fw[0], fw[1], fw[2], fw[3]],
            ),
            GetIq { node } => CanFrame::remote_const(std(node, cmd::GET_IQ)),
            Iq {
                node,
                setpoint_a,
                measured_a,
            } => two_floats(node, cmd::GET_IQ, setpoint_a, measured_a),
            GetTemperature { node } => CanFrame::remote_const(std(node, cmd::GET_TEMPERATURE)),
            Temperature {
                node,
                fet_c,
                motor_c,
            } => two_floats(node, cmd::GET_TEMPERATURE, fet_c, motor_c),
            GetBusVoltageCurrent { node } => {
                CanFrame::remote_const(std(node, cmd::GET_BUS_VOLTAGE_CURRENT))
            }
            BusVoltageCurrent {
                node,
                voltage_v,
                current_a,
            } => two_floats(node, cmd::GET_BUS_VOLTAGE_CURRENT, voltage_v, current_a),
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
            } => two_floats(node, cmd::GET_TORQUES, target_nm, estimate_nm),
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

        let two_floats = |a: &'static str, b: &'static str| -> Result<(f32, f32), DecodeError> {
            need(8)?;
            Ok((f32_at(d, 0, a)?, f32_at(d, 4, b)?))
        };
        match c {
            cmd::GET_VERSION if is_request => Ok(Message::GetVersion { node }),
            cmd::GET_VERSION => {
                need(8)?;
                Ok(Message::Version {
                    node,
                    protocol: d[0],
                    hw: [d[1], d[2], d[3]],
                    fw: [d[4], d[5], d[6], d[7]],
                })
            }
            cmd::GET_IQ if is_request => Ok(Message::GetIq { node }),
            cmd::GET_IQ => {
                let (setpoint_a, measured_a) = two_floats("Iq_Setpoint", "Iq_Measured")?;
                Ok(Message::Iq {
                    node,
                    setpoint_a,
                    measured_a,
                })
            }
            cmd::GET_TEMPERATURE if is_request => Ok(Message::GetTemperature { node }),
            cmd::GET_TEMPERATURE => {
                let (fet_c, motor_c) = two_floats("FET_Temperature", "Motor_Temperature")?;
                Ok(Message::Temperature {
                    node,
                    fet_c,
                    motor_c,
                })
            }
            cmd::GET_BUS_VOLTAGE_CURRENT if is_request => {
                Ok(Message::GetBusVoltageCurrent { node })
            }
            cmd::GET_BUS_VOLTAGE_CURRENT => {
                let (voltage_v, current_a) = two_floats("Bus_Voltage", "Bus_Current")?;
                Ok(Message::BusVoltageCurrent {
                    node,
                    voltage_v,
                    current_a,
                })
            }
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
                let (target_nm, estimate_nm) = two_floats("Torque_Target", "Torque_Estimate")?;
                Ok(Message::Torques {
                    node,
                    target_nm,
                    estimate_nm,
                })
            }
            _ => Err(DecodeError::UnknownCommand {
                node: node_raw,
                cmd: c,
            }),
        }
    }
}
