//! The ODrive enumerations carried in CANSimple frames, each with its DBC field name so that a
//! value outside the definition is a [`DecodeError::OutOfRange`] naming the field.

use super::DecodeError;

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
