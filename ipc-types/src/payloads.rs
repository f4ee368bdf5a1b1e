//! The payloads of every service. `#[repr(C)]`, plain old data, explicit padding, and an
//! explicit iceoryx2 `type_name` with a version suffix, so that processes built separately agree
//! on the layout (pinned by the golden tests in `tests/layout.rs`). Enumerations travel as `u8`
//! and are decoded with `TryFrom`, so a sample from a newer peer is an error, not UB.

use iceoryx2::prelude::ZeroCopySend;

use crate::text::FixedText;

/// Length of the human-readable text in events and command replies.
pub const TEXT_LEN: usize = 96;
pub type Text = FixedText<TEXT_LEN>;

/// A byte on the wire that names no known value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {code}")]
pub struct UnknownCode {
    pub what: &'static str,
    pub code: u8,
}

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident : $what:literal { $($(#[$vm:meta])* $var:ident = $val:literal),* $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $var = $val,)* }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$var,)*];

            pub const fn code(self) -> u8 { self as u8 }

            /// The variant's name, for logs and displays.
            pub const fn name(self) -> &'static str {
                match self { $($name::$var => stringify!($var),)* }
            }
        }

        impl TryFrom<u8> for $name {
            type Error = UnknownCode;
            fn try_from(code: u8) -> Result<Self, UnknownCode> {
                match code {
                    $($val => Ok($name::$var),)*
                    _ => Err(UnknownCode { what: $what, code }),
                }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

wire_enum! {
    /// The daemon's safety state (docs/daemon.md, "Safety state machine").
    Mode: "mode" {
        /// Started, drives not yet commanded.
        Init = 0,
        /// Drives being put into closed-loop torque control.
        Arming = 1,
        /// Balancing and tracking.
        Running = 2,
        /// Stopped by a fault: zero torque, drives idle, until re-armed.
        Fault = 3,
        /// Stopped on request (disarm or e-stop): zero torque, drives idle.
        Disarmed = 4,
        /// Shutting down after SIGTERM/SIGINT: zero torque, drives idle, then exit.
        Stopping = 5,
    }
}

wire_enum! {
    /// Why the daemon left `Running` (or never got there).
    Cause: "cause" {
        None = 0,
        /// A sensor's last frame is older than the staleness limit.
        SensorStale = 1,
        /// |θ| beyond the tilt limit: the robot has fallen.
        Tilt = 2,
        /// A drive reported an error in its heartbeat.
        DriveError = 3,
        /// A drive's heartbeat went silent.
        DriveSilent = 4,
        /// A drive left closed-loop control on its own (e.g. its watchdog fired).
        DriveNotClosedLoop = 5,
        /// A measurement or a computed torque is NaN or infinite.
        NonFinite = 6,
        /// The CAN controller is bus-off.
        BusOff = 7,
        /// Sending or receiving on the bus failed.
        BusError = 8,
        /// The drives did not reach closed-loop control in time.
        ArmingTimeout = 9,
        /// E-stop command.
        EStop = 10,
        /// Disarm command.
        Disarm = 11,
        /// SIGTERM or SIGINT.
        Signal = 12,
        /// Arm command.
        Arm = 13,
        /// Arming finished: both drives in closed-loop control and every sensor fresh.
        Armed = 14,
        /// A command frame for our drives that this daemon did not send: another controller is
        /// on the bus (a fault while armed; arming refused while it is heard).
        ForeignController = 15,
        /// The battery is low: a warning, tracking stopped, or a controlled stop
        /// ([`HealthLevel`]).
        LowBattery = 16,
        /// A drive's FET or motor is hot: torque derated, or tracking stopped.
        OverTemperature = 17,
        /// A drive's torque estimate or measured Iq disagrees with its command: a stalled or
        /// disconnected motor.
        MotorStall = 18,
        /// A drive's telemetry (bus voltage, temperatures, Iq, torques) stopped arriving.
        TelemetryStale = 19,
        /// Battery, temperatures and telemetry are back within their limits.
        HealthRecovered = 20,
        /// No velocity command renewed the commanded motion within `commands.velocity_lease_ms`:
        /// the reference comes to rest.
        LeaseExpired = 21,
    }
}

wire_enum! {
    /// The velocity lease: whether commanded motion is held by an operator's renewals.
    LeaseState: "lease state" {
        /// Nothing commanded holds (at rest, a zero velocity, or an autonomous reference).
        None = 0,
        /// A non-zero velocity command is within its lease.
        Held = 1,
        /// The lease ran out: the reference comes to rest; velocity commands are refused until
        /// it is there.
        Expired = 2,
    }
}

wire_enum! {
    /// How the robot's health (battery, temperatures, telemetry) limits what it may do, the
    /// worst first reached (docs/reliability.md, "Drive and battery health"). Ordered by
    /// severity.
    #[derive(PartialOrd, Ord)]
    HealthLevel: "health level" {
        /// Within every limit.
        Ok = 0,
        /// Past a warning threshold (or torque derated): everything still allowed.
        Warn = 1,
        /// Tracking stopped: the reference ramps to rest, the robot keeps balancing; arm and
        /// velocity commands refused until the level recovers.
        Limp = 2,
        /// A controlled stop: ramp to rest, then idle.
        Stop = 3,
    }
}

wire_enum! {
    /// What a command asks for.
    CommandKind: "command" {
        /// Arm the drives and start balancing (also clears a fault).
        Arm = 1,
        /// Zero torque, drives idle.
        Disarm = 2,
        /// Zero torque, drives e-stopped and idle.
        EStop = 3,
        /// Track (v_r, ω_r) from now on, within the configured bounds.
        SetVelocity = 4,
    }
}

wire_enum! {
    /// What the control loop was handed in a period besides the bus: an accepted command, or
    /// the stop request of SIGTERM/SIGINT (recorded so that a replay hands it again).
    LoopInput: "loop input" {
        None = 0,
        Arm = 1,
        Disarm = 2,
        EStop = 3,
        /// Track ([`StateSample::input_v`], [`StateSample::input_omega`]) from now on.
        SetVelocity = 4,
        /// SIGTERM or SIGINT.
        Stop = 5,
    }
}

wire_enum! {
    /// Which way a CAN frame went, seen from the daemon.
    FrameDirection: "frame direction" {
        /// Taken off the bus by the control loop.
        Rx = 0,
        /// Written to the bus by the control loop.
        Tx = 1,
    }
}

/// Robot state and controller internals, once per control period.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::StateSample.v4")]
pub struct StateSample {
    /// Control period counter since the daemon started.
    pub seq: u64,
    /// CLOCK_MONOTONIC at the start of the period, ns.
    pub t_ns: u64,
    /// [`Mode`] code.
    pub mode: u8,
    /// [`Cause`] code of the last transition.
    pub cause: u8,
    /// 1 when a wheel torque hit its limit this period.
    pub saturated: u8,
    /// [`LoopInput`] code of what the loop was handed this period.
    pub input: u8,
    /// 1 when the CAN controller was bus-off this period.
    pub bus_off: u8,
    /// [`LeaseState`] code of the velocity lease after this period.
    pub lease: u8,
    /// Bus errors counted since the previous period (the bus back-end's and failed sends),
    /// saturating.
    pub bus_errors: u16,
    /// Time since the reference started, s.
    pub t_ref: f64,
    /// Odometry pose and measured velocities.
    pub x_world: f64,
    pub y_world: f64,
    pub delta: f64,
    pub v: f64,
    pub theta: f64,
    pub theta_dot: f64,
    pub omega: f64,
    /// Reference pose and velocity.
    pub x_ref: f64,
    pub y_ref: f64,
    pub delta_ref: f64,
    pub v_ref: f64,
    pub omega_ref: f64,
    /// Pose errors (7).
    pub x_e: f64,
    pub y_e: f64,
    pub delta_e: f64,
    /// Velocity law (17).
    pub v_c: f64,
    pub omega_c: f64,
    pub vc_dot: f64,
    pub omega_c_dot: f64,
    /// Sliding surfaces (31), (37).
    pub sigma: f64,
    pub s: f64,
    /// Applied (Cθ, Cδ) and the per-wheel torques sent, N·m at the wheel.
    pub c_theta: f64,
    pub c_delta: f64,
    pub tau_right: f64,
    pub tau_left: f64,
    /// This period's wake-up latency (wake-up minus deadline), ns, saturating.
    pub wake_latency_ns: u32,
    /// This period's compute time (wake-up to torque frames written), ns, saturating.
    pub compute_ns: u32,
    /// Newest sensor frame taken off the bus to the torque write, ns, saturating;
    /// [`NO_SENSOR_FRAME`] when no sensor frame arrived this period.
    pub sense_to_act_ns: u32,
    /// Deadlines the timer skipped before this period (a stall or an overrun).
    pub missed_periods: u32,
    /// The velocity of a [`LoopInput::SetVelocity`] input this period (v_r m/s, ω_r rad/s);
    /// 0 otherwise.
    pub input_v: f64,
    pub input_omega: f64,
    /// Time since the last accepted velocity command, µs, saturating; [`NO_VELOCITY_COMMAND`]
    /// before the first one since arming.
    pub lease_age_us: u32,
    /// The configured lease (`commands.velocity_lease_ms`), ms.
    pub lease_ms: u32,
}

/// [`StateSample::sense_to_act_ns`] of a period without a sensor frame.
pub const NO_SENSOR_FRAME: u32 = u32::MAX;

/// [`StateSample::lease_age_us`] when no velocity command came since arming.
pub const NO_VELOCITY_COMMAND: u32 = u32::MAX;

/// Observer estimates (23), once per control period.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::ObserverSample.v1")]
pub struct ObserverSample {
    pub seq: u64,
    pub t_ns: u64,
    /// D̂ = (d̂1, d̂2, d̂3).
    pub d_hat: [f64; 3],
    /// Estimate of Ḋ.
    pub d_dot_hat: [f64; 3],
}

pub use crate::histogram::{
    histogram_bucket, histogram_quantile_ns, histogram_rank_bucket, HISTOGRAM_BUCKETS,
    HISTOGRAM_LOWER_NS, HISTOGRAM_UPPER_NS,
};

/// Running min / mean / max of a duration and its histogram ([`HISTOGRAM_UPPER_NS`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct LatencySummary {
    pub count: u64,
    /// 0 while `count` is 0.
    pub min_ns: u64,
    pub mean_ns: u64,
    pub max_ns: u64,
    pub histogram: [u64; HISTOGRAM_BUCKETS],
}

// Arrays this long have no derived `Default`.
impl Default for LatencySummary {
    fn default() -> Self {
        Self {
            count: 0,
            min_ns: 0,
            mean_ns: 0,
            max_ns: 0,
            histogram: [0; HISTOGRAM_BUCKETS],
        }
    }
}

impl LatencySummary {
    /// An upper bound on the `q`-quantile, see [`histogram_quantile_ns`]; `None` while empty.
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        histogram_quantile_ns(&self.histogram, self.max_ns, q)
    }

    /// What was recorded between `earlier` and this later snapshot of the same running summary.
    /// The count and the histogram are exact, the mean to the rounding of the two means;
    /// `max_ns` is the running maximum (an upper bound of the window's, exact when the window
    /// raised it) and `min_ns` the lower edge of the window's lowest non-empty bucket (a lower
    /// bound). `None` when any count went down: not the same summary, or a restart between.
    pub fn since(&self, earlier: &Self) -> Option<Self> {
        let mut histogram = [0u64; HISTOGRAM_BUCKETS];
        for (i, slot) in histogram.iter_mut().enumerate() {
            *slot = self.histogram[i].checked_sub(earlier.histogram[i])?;
        }
        let count = self.count.checked_sub(earlier.count)?;
        let sum =
            self.mean_ns as f64 * self.count as f64 - earlier.mean_ns as f64 * earlier.count as f64;
        Some(Self {
            count,
            min_ns: histogram
                .iter()
                .position(|&n| n > 0)
                .map_or(0, |b| HISTOGRAM_LOWER_NS[b]),
            mean_ns: if count > 0 {
                (sum / count as f64).max(0.0).round() as u64
            } else {
                0
            },
            max_ns: if count > 0 { self.max_ns } else { 0 },
            histogram,
        })
    }
}

/// Loop statistics, published a few times a second.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("balanced::LoopStatsSample.v2")]
pub struct LoopStatsSample {
    pub seq: u64,
    pub t_ns: u64,
    pub period_ns: u64,
    pub cycles: u64,
    /// Periods missed because a cycle (or a stall) ran past its deadline.
    pub overruns: u64,
    /// Wake-up latency: actual wake-up minus deadline.
    pub wakeup: LatencySummary,
    /// Compute time: frames in to torques out.
    pub compute: LatencySummary,
    /// Last sensor frame received to torque frames written.
    pub sense_to_act: LatencySummary,
    pub frames_in: u64,
    pub frames_out: u64,
    pub bus_errors: u64,
    pub drops: u64,
    pub enobufs: u64,
    pub decode_errors: u64,
    pub stale_events: u64,
}

/// A state transition, with its cause in words.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::EventSample.v1")]
pub struct EventSample {
    pub seq: u64,
    pub t_ns: u64,
    pub from: u8,
    pub to: u8,
    pub cause: u8,
    pub reserved: [u8; 5],
    pub detail: Text,
}

/// A request to the daemon's command service.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::CommandRequest.v1")]
pub struct CommandRequest {
    /// [`CommandKind`] code.
    pub kind: u8,
    pub reserved: [u8; 7],
    /// For `SetVelocity`: v_r, m/s.
    pub v: f64,
    /// For `SetVelocity`: ω_r, rad/s.
    pub omega: f64,
}

/// The daemon's answer to a [`CommandRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::CommandResponse.v1")]
pub struct CommandResponse {
    /// 1 when accepted.
    pub accepted: u8,
    /// [`Mode`] code when the answer was given.
    pub mode: u8,
    pub reserved: [u8; 6],
    /// Why it was rejected, or what was done.
    pub reason: Text,
}

/// The simulator's ground truth, once per simulation step published.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::TruthSample.v1")]
pub struct TruthSample {
    pub seq: u64,
    pub t_ns: u64,
    /// Simulated time, s.
    pub t_sim: f64,
    pub x: f64,
    pub v: f64,
    pub theta: f64,
    pub theta_dot: f64,
    pub delta: f64,
    pub omega: f64,
    pub x_world: f64,
    pub y_world: f64,
    /// True disturbance D.
    pub d: [f64; 3],
    /// Wheel torques the plant applies, N·m.
    pub tau_right: f64,
    pub tau_left: f64,
}

/// One wheel drive's telemetry as last received (drive units: V, A, °C, motor-side N·m), and
/// what the daemon made of it. Values never received are 0 with their age at `u32::MAX`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct DriveHealth {
    /// Get_Bus_Voltage_Current.
    pub bus_voltage_v: f32,
    pub bus_current_a: f32,
    /// Get_Temperature.
    pub fet_temp_c: f32,
    pub motor_temp_c: f32,
    /// Get_Iq.
    pub iq_setpoint_a: f32,
    pub iq_measured_a: f32,
    /// Get_Torques.
    pub torque_target_nm: f32,
    pub torque_estimate_nm: f32,
    /// The torque set-point this daemon sent last, motor side, N·m.
    pub torque_command_nm: f32,
    /// The factor the temperature derating applies to this wheel's torque limit, 0–1.
    pub derate: f32,
    /// Age of the oldest of the four telemetry messages, ms, saturating; `u32::MAX` when one
    /// was never received.
    pub oldest_ms: u32,
    /// Get_Version's firmware major, minor, revision, unreleased; zeros until it answered.
    pub fw: [u8; 4],
}

/// The robot's health, a few tens of times a second.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("balanced::HealthSample.v1")]
pub struct HealthSample {
    pub seq: u64,
    /// CLOCK_MONOTONIC of the control period it was taken in, ns.
    pub t_ns: u64,
    /// Right and left drive.
    pub drives: [DriveHealth; 2],
    /// The battery voltage the protections judge: the drives' bus voltages, low-pass
    /// filtered, V.
    pub battery_v: f32,
    /// Current drawn from the battery, the drives' bus currents summed, A.
    pub battery_current_a: f32,
    /// State of charge estimated from voltage and current, 0–1.
    pub soc: f32,
    /// [`HealthLevel`] codes: the battery's, the temperatures', and the overall one (the
    /// worst, with stale telemetry counted as [`HealthLevel::Limp`]).
    pub battery_level: u8,
    pub thermal_level: u8,
    pub level: u8,
    pub reserved: [u8; 1],
}

/// One CAN frame the control loop took off the bus or wrote to it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("balanced::FrameSample.v1")]
pub struct FrameSample {
    /// Frame counter since the daemon started: every frame the loop handled, received or sent,
    /// in order, including those the telemetry ring had to drop (a gap is a loss).
    pub seq: u64,
    /// CLOCK_MONOTONIC when the frame was taken off the bus or written to it, ns.
    pub t_ns: u64,
    /// The control period it belongs to ([`StateSample::seq`]).
    pub period: u64,
    /// The identifier, 11 or 29 bits, without format flags.
    pub id: u32,
    /// [`FrameDirection`] code.
    pub direction: u8,
    /// 1 for a 29-bit identifier.
    pub extended: u8,
    /// 1 for a remote (RTR) frame.
    pub rtr: u8,
    /// Data length code (for RTR frames: the requested length), 0..=8.
    pub dlc: u8,
    /// The payload; bytes past `dlc` (and all of an RTR frame's) are 0.
    pub data: [u8; 8],
}
