//! Each message as `deploy/can/balanced.dbc` names it: the message name (without the DBC's
//! `Right_` / `Left_` node prefix) and its signals in physical units, what a log viewer shows
//! for a frame. `tests/dbc.rs` checks every name and value against the DBC's layouts.

use super::message::{DecodeError, Message};
use super::node_map::{NodeMap, OdriveFirmware};
use crate::{CanFrame, CanId};

/// The most signals one message carries.
pub const MAX_SIGNALS: usize = 8;

/// A message's signals: DBC signal name and physical value, in the DBC's order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Signals {
    items: [(&'static str, f64); MAX_SIGNALS],
    len: usize,
}

impl Signals {
    fn of(list: &[(&'static str, f64)]) -> Self {
        let mut items = [("", 0.0); MAX_SIGNALS];
        let len = list.len().min(MAX_SIGNALS);
        items[..len].copy_from_slice(&list[..len]);
        Self { items, len }
    }

    /// The signals, in order.
    pub fn as_slice(&self) -> &[(&'static str, f64)] {
        &self.items[..self.len]
    }
}

impl Message {
    /// The DBC's name of the message: `Heartbeat`, `Set_Input_Torque`, `IMU_Pitch`, …; a
    /// request has the name of the message that answers it (`Get_Encoder_Estimates`).
    pub const fn dbc_name(&self) -> &'static str {
        use Message::*;
        match self {
            GetVersion { .. } | Version { .. } => "Get_Version",
            GetIq { .. } | Iq { .. } => "Get_Iq",
            GetTemperature { .. } | Temperature { .. } => "Get_Temperature",
            GetBusVoltageCurrent { .. } | BusVoltageCurrent { .. } => "Get_Bus_Voltage_Current",
            Heartbeat { .. } => "Heartbeat",
            Estop { .. } => "Estop",
            GetError { .. } | Error { .. } => "Get_Error",
            SetAxisState { .. } => "Set_Axis_State",
            GetEncoderEstimates { .. } | EncoderEstimates { .. } => "Get_Encoder_Estimates",
            SetControllerMode { .. } => "Set_Controller_Mode",
            SetInputTorque { .. } => "Set_Input_Torque",
            ClearErrors { .. } => "Clear_Errors",
            GetTorques { .. } | Torques { .. } => "Get_Torques",
            ImuPitch { .. } => "IMU_Pitch",
            ImuYaw { .. } => "IMU_Yaw",
        }
    }

    /// The message's signals with the DBC's names, in the drive's units; none for a request.
    pub fn signals(&self) -> Signals {
        use Message::*;
        match *self {
            Version {
                protocol, hw, fw, ..
            } => Signals::of(&[
                ("Protocol_Version", f64::from(protocol)),
                ("Hw_Version_Major", f64::from(hw[0])),
                ("Hw_Version_Minor", f64::from(hw[1])),
                ("Hw_Version_Variant", f64::from(hw[2])),
                ("Fw_Version_Major", f64::from(fw[0])),
                ("Fw_Version_Minor", f64::from(fw[1])),
                ("Fw_Version_Revision", f64::from(fw[2])),
                ("Fw_Version_Unreleased", f64::from(fw[3])),
            ]),
            Iq {
                setpoint_a,
                measured_a,
                ..
            } => Signals::of(&[
                ("Iq_Setpoint", f64::from(setpoint_a)),
                ("Iq_Measured", f64::from(measured_a)),
            ]),
            Temperature { fet_c, motor_c, .. } => Signals::of(&[
                ("FET_Temperature", f64::from(fet_c)),
                ("Motor_Temperature", f64::from(motor_c)),
            ]),
            BusVoltageCurrent {
                voltage_v,
                current_a,
                ..
            } => Signals::of(&[
                ("Bus_Voltage", f64::from(voltage_v)),
                ("Bus_Current", f64::from(current_a)),
            ]),
            Heartbeat {
                axis_error,
                axis_state,
                procedure_result,
                trajectory_done,
                ..
            } => Signals::of(&[
                ("Axis_Error", f64::from(axis_error)),
                ("Axis_State", f64::from(axis_state.raw())),
                ("Procedure_Result", f64::from(procedure_result.raw())),
                ("Trajectory_Done_Flag", f64::from(u8::from(trajectory_done))),
            ]),
            Error {
                active_errors,
                disarm_reason,
                ..
            } => Signals::of(&[
                ("Active_Errors", f64::from(active_errors)),
                ("Disarm_Reason", f64::from(disarm_reason)),
            ]),
            SetAxisState { state, .. } => {
                Signals::of(&[("Axis_Requested_State", f64::from(state.raw()))])
            }
            EncoderEstimates {
                pos_turns,
                vel_turns_s,
                ..
            } => Signals::of(&[
                ("Pos_Estimate", f64::from(pos_turns)),
                ("Vel_Estimate", f64::from(vel_turns_s)),
            ]),
            SetControllerMode {
                control_mode,
                input_mode,
                ..
            } => Signals::of(&[
                ("Control_Mode", f64::from(control_mode.raw())),
                ("Input_Mode", f64::from(input_mode.raw())),
            ]),
            SetInputTorque { torque_nm, .. } => {
                Signals::of(&[("Input_Torque", f64::from(torque_nm))])
            }
            ClearErrors { identify, .. } => {
                Signals::of(&[("Identify", f64::from(u8::from(identify)))])
            }
            Torques {
                target_nm,
                estimate_nm,
                ..
            } => Signals::of(&[
                ("Torque_Target", f64::from(target_nm)),
                ("Torque_Estimate", f64::from(estimate_nm)),
            ]),
            ImuPitch {
                pitch_rad,
                pitch_rate_rad_s,
            } => Signals::of(&[
                ("Pitch", f64::from(pitch_rad)),
                ("Pitch_Rate", f64::from(pitch_rate_rad_s)),
            ]),
            ImuYaw {
                yaw_rad,
                yaw_rate_rad_s,
            } => Signals::of(&[
                ("Yaw", f64::from(yaw_rad)),
                ("Yaw_Rate", f64::from(yaw_rate_rad_s)),
            ]),
            Estop { .. }
            | GetError { .. }
            | GetEncoderEstimates { .. }
            | GetTorques { .. }
            | GetVersion { .. }
            | GetIq { .. }
            | GetTemperature { .. }
            | GetBusVoltageCurrent { .. } => Signals::of(&[]),
        }
    }

    /// Decodes a frame of any drive node (0–63, firmware 0.6) or of the IMU, for a viewer of
    /// the bus that does not know which nodes are the robot's wheels.
    pub fn decode_any_node(frame: &CanFrame) -> Result<Message, DecodeError> {
        let node = match frame.id() {
            CanId::Standard(id) => ((id >> 5) & 0x3F) as u8,
            ext @ CanId::Extended(_) => return Err(DecodeError::UnknownId(ext)),
        };
        let other = if node == 0 { 1 } else { 0 };
        match NodeMap::new(node, other, OdriveFirmware::V0_6) {
            Ok(map) => Message::decode(frame, &map),
            // A node id the node map refuses (its frames would collide with the IMU's).
            Err(_) => Message::decode(frame, &NodeMap::default()),
        }
    }
}
