//! What the machine is told about the bus in one period: the drives' status, which sensor is
//! silent, and the command frames of another controller, with the one sentence that refuses an
//! arm while such a controller is heard.

use core::fmt::Write;

use drivers::{AxisState, ControlMode, InputMode, Message, NodeId};
use ipc_types::Text;

use super::ms;

/// What one drive last told us.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveStatus {
    /// CLOCK_MONOTONIC of the last heartbeat, ns.
    pub last_heartbeat_ns: Option<u64>,
    /// The heartbeat's axis state is CLOSED_LOOP_CONTROL.
    pub closed_loop: bool,
    /// The heartbeat's axis error bits.
    pub axis_error: u32,
}

/// The sensors whose freshness is watched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensor {
    ImuPitch,
    ImuYaw,
    EncoderRight,
    EncoderLeft,
}

impl Sensor {
    pub const ALL: [Sensor; 4] = [
        Sensor::ImuPitch,
        Sensor::ImuYaw,
        Sensor::EncoderRight,
        Sensor::EncoderLeft,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Sensor::ImuPitch => "IMU pitch frame",
            Sensor::ImuYaw => "IMU yaw frame",
            Sensor::EncoderRight => "right encoder",
            Sensor::EncoderLeft => "left encoder",
        }
    }
}

/// A command frame for the drives: only a controller sends these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandFrame {
    Estop,
    SetAxisState,
    SetControllerMode,
    SetInputTorque,
    ClearErrors,
}

impl CommandFrame {
    /// The kind of `m`, if it is a command frame for a drive.
    pub fn of(m: &Message) -> Option<Self> {
        Some(match m {
            Message::Estop { .. } => CommandFrame::Estop,
            Message::SetAxisState { .. } => CommandFrame::SetAxisState,
            Message::SetControllerMode { .. } => CommandFrame::SetControllerMode,
            Message::SetInputTorque { .. } => CommandFrame::SetInputTorque,
            Message::ClearErrors { .. } => CommandFrame::ClearErrors,
            _ => return None,
        })
    }

    /// The CANSimple name.
    pub fn name(self) -> &'static str {
        match self {
            CommandFrame::Estop => "Estop",
            CommandFrame::SetAxisState => "Set_Axis_State",
            CommandFrame::SetControllerMode => "Set_Controller_Mode",
            CommandFrame::SetInputTorque => "Set_Input_Torque",
            CommandFrame::ClearErrors => "Clear_Errors",
        }
    }

    pub(super) const ALL: [CommandFrame; 5] = [
        CommandFrame::Estop,
        CommandFrame::SetAxisState,
        CommandFrame::SetControllerMode,
        CommandFrame::SetInputTorque,
        CommandFrame::ClearErrors,
    ];
}

/// What arms one drive, in this order: Clear_Errors, Set_Controller_Mode (torque control,
/// passthrough), a zero Set_Input_Torque, Set_Axis_State CLOSED_LOOP_CONTROL. The control
/// loop's arming and `balanced commission`'s both send these.
pub fn arm_messages(node: NodeId) -> [Message; 4] {
    [
        Message::ClearErrors {
            node,
            identify: false,
        },
        Message::SetControllerMode {
            node,
            control_mode: ControlMode::TorqueControl,
            input_mode: InputMode::Passthrough,
        },
        Message::SetInputTorque {
            node,
            torque_nm: 0.0,
        },
        Message::SetAxisState {
            node,
            state: AxisState::ClosedLoopControl,
        },
    ]
}

/// A command frame for one of our drives that this daemon did not send (the bus never hands an
/// endpoint its own frames).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForeignFrame {
    pub kind: CommandFrame,
    /// The 11-bit CAN identifier.
    pub can_id: u16,
    /// The drive's node id.
    pub node: u8,
}

impl ForeignFrame {
    /// `m`, received with `can_id`, if it is a command to one of our drives (decoding keeps
    /// only our nodes' frames): another controller's, since the bus never hands an endpoint
    /// the frames it sent itself.
    pub fn of(m: &Message, can_id: u16) -> Option<Self> {
        Some(ForeignFrame {
            kind: CommandFrame::of(m)?,
            can_id,
            node: m.node()?.get(),
        })
    }

    /// The frame's name, its CAN id and its node: "Set_Input_Torque (0x02e) to node 1".
    pub fn describe(&self, out: &mut impl Write) {
        let _ = write!(
            out,
            "{} ({:#05x}) to node {}",
            self.kind.name(),
            self.can_id,
            self.node
        );
    }

    /// Packed into 32 bits, for handing across threads in one atomic word.
    pub fn pack(&self) -> u32 {
        (self.kind as u32) << 24 | (self.node as u32) << 16 | self.can_id as u32
    }

    /// The inverse of [`ForeignFrame::pack`].
    pub fn unpack(word: u32) -> Option<Self> {
        let kind = *CommandFrame::ALL.get((word >> 24) as usize)?;
        Some(ForeignFrame {
            kind,
            node: (word >> 16) as u8,
            can_id: word as u16,
        })
    }
}

/// The last foreign frame heard, and when.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForeignHeard {
    pub frame: ForeignFrame,
    pub at_ns: u64,
}

/// Why an arm is refused at `now_ns`, if it is: another controller was heard within
/// `quiet_ns`. One sentence for the loop's event and the command's answer.
pub fn foreign_refusal(heard: Option<ForeignHeard>, now_ns: u64, quiet_ns: u64) -> Option<Text> {
    let heard = heard?;
    let age = now_ns.saturating_sub(heard.at_ns);
    if age >= quiet_ns {
        return None;
    }
    let mut text = Text::empty();
    let _ = write!(text, "arm refused: another controller on the bus: ");
    heard.frame.describe(&mut text);
    let _ = write!(text, " {:.0} ms ago", ms(age));
    Some(text)
}
