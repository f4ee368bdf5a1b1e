//! Two emulated ODrive axes as the daemon sees them over CANSimple (firmware 0.6): axis state,
//! controller mode, torque set-point, errors, the axis watchdog, the telemetry of the power
//! side and the protections that disarm the axis.

use drivers::{AxisState, ControlMode, Message, NodeId, ProcedureResult};

use crate::power::{AxisPower, PowerModel};

/// `ODrive.Error` bits the emulation raises (firmware 0.6).
pub mod error {
    /// The DC bus voltage fell below `dc_bus_undervoltage_trip_level`.
    pub const DC_BUS_UNDER_VOLTAGE: u32 = 0x0000_0200;
    /// The motor thermistor read above its limit.
    pub const MOTOR_OVER_TEMP: u32 = 0x0000_2000;
    /// The power stage (FET thermistor) read above its limit.
    pub const INVERTER_OVER_TEMP: u32 = 0x0000_4000;
    /// The axis heard nothing within its watchdog timeout and disarmed.
    pub const WATCHDOG_TIMER_EXPIRED: u32 = 0x0100_0000;
    /// An Estop message disarmed the axis.
    pub const ESTOP_REQUESTED: u32 = 0x0200_0000;

    const NAMES: [(u32, &str); 5] = [
        (DC_BUS_UNDER_VOLTAGE, "DC_BUS_UNDER_VOLTAGE"),
        (MOTOR_OVER_TEMP, "MOTOR_OVER_TEMP"),
        (INVERTER_OVER_TEMP, "INVERTER_OVER_TEMP"),
        (WATCHDOG_TIMER_EXPIRED, "WATCHDOG_TIMER_EXPIRED"),
        (ESTOP_REQUESTED, "ESTOP_REQUESTED"),
    ];

    /// The names of the bits of `bits` this emulation raises, `|`-separated, for logs.
    pub fn names(bits: u32) -> String {
        let names: Vec<&str> = NAMES
            .iter()
            .filter(|(bit, _)| bits & bit != 0)
            .map(|(_, name)| *name)
            .collect();
        names.join("|")
    }
}

/// What a 3.6-56V board on firmware 0.6.10 answers to Get_Version: CANSimple protocol 2,
/// hardware 3.6 (major, minor, variant 56 V) and firmware 0.6.10 (major, minor, revision, 0 for
/// a released build).
pub mod version {
    /// CANSimple protocol version.
    pub const PROTOCOL: u8 = 2;
    /// Hardware major, minor, variant.
    pub const HW: [u8; 3] = [3, 6, 56];
    /// Firmware major, minor, revision, unreleased flag.
    pub const FW: [u8; 4] = [0, 6, 10, 0];
}

/// How often a drive sends a cyclic message, in simulator steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence(Option<u64>);

impl Cadence {
    /// Every `interval_ms` at a step of `step_s` (at most once per step); 0 ms: never.
    pub fn new(interval_ms: f64, step_s: f64) -> Self {
        if interval_ms > 0.0 {
            Self(Some(((interval_ms * 1e-3) / step_s).round().max(1.0) as u64))
        } else {
            Self(None)
        }
    }

    /// Whether the message goes out at `step`.
    pub fn due(self, step: u64) -> bool {
        self.0.is_some_and(|every| step.is_multiple_of(every))
    }
}

/// One axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// Its CANSimple node id.
    pub node: NodeId,
    /// Its axis state.
    pub state: AxisState,
    /// The controller mode last set, if any.
    pub control_mode: Option<ControlMode>,
    /// Active error bits (the heartbeat's Axis_Error).
    pub error: u32,
    /// Motor torque set-point, N·m (motor side).
    pub torque_setpoint: f32,
    /// Last frame addressed to this axis: what feeds the watchdog.
    last_heard_ns: u64,
    /// Its power side as of the last step.
    power: AxisPower,
}

impl Axis {
    /// An idle axis without errors, before its first power-side update.
    pub fn new(node: NodeId) -> Self {
        Self {
            node,
            state: AxisState::Idle,
            control_mode: None,
            error: 0,
            torque_setpoint: 0.0,
            last_heard_ns: 0,
            power: AxisPower::default(),
        }
    }

    /// Handles a message addressed to this axis. Returns an answer for requests.
    pub fn on_message(&mut self, m: &Message, now_ns: u64) -> Option<Message> {
        if m.node() != Some(self.node) {
            return None;
        }
        self.last_heard_ns = now_ns;
        match *m {
            Message::SetAxisState { state, .. } => match state {
                AxisState::ClosedLoopControl if self.error == 0 => {
                    self.state = AxisState::ClosedLoopControl;
                    // A drive that enters closed loop starts from zero torque.
                    self.torque_setpoint = 0.0;
                }
                AxisState::ClosedLoopControl => {}
                other => {
                    self.state = other;
                    if other == AxisState::Idle {
                        self.torque_setpoint = 0.0;
                    }
                }
            },
            Message::SetControllerMode { control_mode, .. } => {
                self.control_mode = Some(control_mode)
            }
            Message::SetInputTorque { torque_nm, .. } => self.torque_setpoint = torque_nm,
            Message::Estop { .. } => self.disarm(error::ESTOP_REQUESTED),
            Message::ClearErrors { .. } => self.error = 0,
            Message::GetError { node } => {
                return Some(Message::Error {
                    node,
                    active_errors: self.error,
                    disarm_reason: self.error,
                })
            }
            Message::GetVersion { node } => {
                return Some(Message::Version {
                    node,
                    protocol: version::PROTOCOL,
                    hw: version::HW,
                    fw: version::FW,
                })
            }
            Message::GetBusVoltageCurrent { .. } => return Some(self.bus_voltage_current()),
            Message::GetTemperature { .. } => return Some(self.temperature()),
            Message::GetIq { .. } => return Some(self.iq()),
            Message::GetTorques { .. } => return Some(self.torques()),
            _ => {}
        }
        None
    }

    /// Goes idle with `bits` added to the active errors.
    fn disarm(&mut self, bits: u32) {
        self.state = AxisState::Idle;
        self.error |= bits;
        self.torque_setpoint = 0.0;
    }

    /// Takes the power side's state after a step. A protection condition not yet among the
    /// active errors disarms the axis with its bit, as the drive does (a condition that
    /// persists after Clear_Errors trips again); returns the bits newly raised.
    pub fn update_power(&mut self, power: AxisPower) -> u32 {
        self.power = power;
        let raised = power.trips & !self.error;
        if raised != 0 {
            self.disarm(raised);
        }
        raised
    }

    /// Its power side as of the last step.
    pub fn power(&self) -> &AxisPower {
        &self.power
    }

    /// The cyclic telemetry, in the order a drive sends it.
    pub fn telemetry(&self) -> [Message; 4] {
        [
            self.bus_voltage_current(),
            self.temperature(),
            self.iq(),
            self.torques(),
        ]
    }

    fn bus_voltage_current(&self) -> Message {
        Message::BusVoltageCurrent {
            node: self.node,
            voltage_v: self.power.bus_voltage_v as f32,
            current_a: self.power.bus_current_a as f32,
        }
    }

    fn temperature(&self) -> Message {
        Message::Temperature {
            node: self.node,
            fet_c: self.power.fet_c as f32,
            motor_c: self.power.motor_c as f32,
        }
    }

    fn iq(&self) -> Message {
        Message::Iq {
            node: self.node,
            setpoint_a: self.power.iq_setpoint_a as f32,
            measured_a: self.power.iq_measured_a as f32,
        }
    }

    /// The target is the set-point as commanded; the estimate is what the motor produced.
    fn torques(&self) -> Message {
        Message::Torques {
            node: self.node,
            target_nm: self.torque_setpoint,
            estimate_nm: self.power.torque_estimate_nm as f32,
        }
    }

    /// The watchdog: an axis in closed-loop control that has heard nothing for `timeout_ns`
    /// disarms with WATCHDOG_TIMER_EXPIRED.
    pub fn tick(&mut self, now_ns: u64, timeout_ns: u64) {
        if self.state == AxisState::ClosedLoopControl
            && now_ns.saturating_sub(self.last_heard_ns) > timeout_ns
        {
            self.disarm(error::WATCHDOG_TIMER_EXPIRED);
        }
    }

    /// The motor torque the axis produces: its set-point in closed-loop torque control, else 0.
    pub fn applied_motor_torque(&self, limit_nm: f32) -> f32 {
        if self.state == AxisState::ClosedLoopControl
            && self.control_mode == Some(ControlMode::TorqueControl)
        {
            self.torque_setpoint.clamp(-limit_nm, limit_nm)
        } else {
            0.0
        }
    }

    /// The cyclic heartbeat: state and active errors.
    pub fn heartbeat(&self) -> Message {
        Message::Heartbeat {
            node: self.node,
            axis_error: self.error,
            axis_state: self.state,
            procedure_result: ProcedureResult::Success,
            trajectory_done: false,
        }
    }
}

/// Gives each axis (0 right, 1 left) its power side's state after a step, and logs each
/// protection that disarms one.
pub fn update_from_power(axes: &mut [Axis; 2], power: &PowerModel, t_sim: f64) {
    for (i, axis) in axes.iter_mut().enumerate() {
        let raised = axis.update_power(power.axis(i));
        if raised != 0 {
            let p = axis.power;
            tracing::warn!(node = ?axis.node, error = error::names(raised), bus_v = p.bus_voltage_v, motor_c = p.motor_c, fet_c = p.fet_c, t_sim, "emulated drive tripped: axis idle");
        }
    }
}

#[cfg(test)]
mod tests;
