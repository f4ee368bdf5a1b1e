//! The daemon's sections of a configuration file (`[rt]`, `[bus]`, `[drives]`, `[imu]`, `[safety]`,
//! `[reference]`, `[ipc]`, `[health]`) as plain typed values: every key required unless it says otherwise,
//! unknown keys refused. Their bounds and cross-checks are the daemon's (`daemon::config`).

use std::path::PathBuf;

use serde::de::IgnoredAny;
use serde::Deserialize;

pub use crate::commission::CommissionConfig;
pub use crate::health::{BatteryConfig, HealthConfig, StallConfig, TemperatureConfig};

/// Real-time scheduling of the control thread.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtConfig {
    /// SCHED_FIFO priority, 1..=99.
    pub priority: u8,
    /// CPU to pin the control thread to; absent = no pinning.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Refuse to run when SCHED_FIFO or mlockall is not permitted (instead of warning).
    pub require_rt: bool,
    /// Lock all memory (mlockall) so that page faults cannot stall the loop.
    pub lock_memory: bool,
    /// Hold a PM QoS request for at most this idle-exit latency, µs, on /dev/cpu_dma_latency
    /// while running (0: CPUs stay out of deep idle states); absent: leave power management
    /// alone.
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
    /// Keep the daemon's other threads (commands, publishing) off the control thread's CPU.
    #[serde(default = "default_true")]
    pub exclusive_cpu: bool,
}

fn default_true() -> bool {
    true
}

/// Which bus, and how fast it is.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// `can:IFACE` (SocketCAN) or `shm:NAME` (the shared-memory bus); `--bus` overrides it.
    pub default: String,
    /// Bit rate of the CAN link, bit/s, for the bus-load estimate.
    pub bitrate: u32,
}

/// ODrive firmware generation spoken on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Firmware {
    #[serde(rename = "0.6")]
    V0_6,
    #[serde(rename = "0.5")]
    V0_5,
}

/// The two wheel drives.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrivesConfig {
    pub firmware: Firmware,
    pub right_node: u8,
    pub left_node: u8,
    /// +1 or −1: positive motor turns move the wheel forward or backward.
    pub right_direction: i8,
    pub left_direction: i8,
    /// Motor turns per wheel turn.
    pub gear_ratio: f32,
    /// The drive's own torque limit at the motor, N·m (the ODrive's `motor.config.torque_lim`):
    /// `limits.torque_per_wheel_nm` may not ask for more than this × `gear_ratio`.
    pub motor_torque_max_nm: f64,
    /// A drive whose heartbeat is older than this is a fault, ms.
    pub heartbeat_timeout_ms: f64,
    /// Both drives must report closed-loop control within this time of the arm command, ms.
    pub arming_timeout_ms: f64,
}

/// How the IMU is mounted: +1 when its axes agree with the model's (pitch positive leaning
/// forward, yaw positive counter-clockwise seen from above), −1 when it reports the negated
/// angle and rate. Applied where its frames are decoded, before anything reads them. The
/// section is optional, aligned when absent: configurations and recordings from before it
/// described an aligned IMU.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    pub pitch_sign: i8,
    pub yaw_sign: i8,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            pitch_sign: 1,
            yaw_sign: 1,
        }
    }
}

/// Fault thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// A sensor is stale when its last frame is older than this many periods…
    pub sensor_stale_periods: u32,
    /// …and older than this many milliseconds (the larger wins), so that a stall of the machine
    /// is not mistaken for a silent sensor.
    pub sensor_stale_min_ms: f64,
    /// Arm the drives as soon as the daemon is up (otherwise wait for an arm command).
    pub arm_on_start: bool,
}

/// What the robot tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceKind {
    /// Constant v with ω = 0.
    Line,
    /// Constant v and ω.
    Circle,
    /// A CSV velocity profile.
    Profile,
    /// Velocity commands from the command service; at rest until one arrives.
    Commands,
    /// The sweeps of an identification run (`[reference.excitation]`).
    Excitation,
}

/// The sweeps of `kind = "excitation"` (docs/identification.md, "The excitation").
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    /// Peak v_r, m/s (within `max_speed_m_s`).
    pub v_amplitude_m_s: f64,
    /// Peak ω_r, rad/s (within `max_yaw_rate_rad_s`).
    pub omega_amplitude_rad_s: f64,
    /// The band swept, Hz.
    pub f_min_hz: f64,
    pub f_max_hz: f64,
    /// One sweep from f_min to f_max, s; up and down, repeated.
    pub sweep_s: f64,
    /// Peak v̇_r and ω̇_r: above these the amplitudes fall as 1/f.
    pub accel_limit_m_s2: f64,
    pub yaw_accel_limit_rad_s2: f64,
    /// The amplitudes rise from zero over this long after arming, s.
    pub fade_in_s: f64,
}

impl ExcitationConfig {
    /// The controller's description of these sweeps (not yet checked against any bound).
    pub fn spec(&self) -> control::ExcitationSpec {
        control::ExcitationSpec {
            v_amplitude: self.v_amplitude_m_s,
            omega_amplitude: self.omega_amplitude_rad_s,
            f_min_hz: self.f_min_hz,
            f_max_hz: self.f_max_hz,
            sweep_s: self.sweep_s,
            accel_limit: self.accel_limit_m_s2,
            yaw_accel_limit: self.yaw_accel_limit_rad_s2,
            fade_in_s: self.fade_in_s,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    pub kind: ReferenceKind,
    /// v_r, m/s (line and circle).
    pub v: f64,
    /// ω_r, rad/s (circle).
    pub omega: f64,
    /// q_r0 = (x, y, δ) relative to where the robot stands when it is armed.
    pub start: [f64; 3],
    /// CSV (`t,v,omega`) for `kind = "profile"`, relative to this file.
    #[serde(default)]
    pub profile: Option<PathBuf>,
    /// The sweeps for `kind = "excitation"`.
    #[serde(default)]
    pub excitation: Option<ExcitationConfig>,
    /// Bounds on every reference, configured or commanded.
    pub max_speed_m_s: f64,
    pub max_yaw_rate_rad_s: f64,
}

/// Operators' velocity commands (`[commands]`): how long one holds, how fast it is reached.
/// The section is optional so that a configuration without it gets the shipped lease, never an
/// unlimited one; its bounds are the daemon's (`daemon::config`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandsConfig {
    /// A non-zero velocity command stops holding this long after it came unless another one
    /// renews it, ms: the reference then comes to rest.
    pub velocity_lease_ms: f64,
    /// A commanded v_r is reached at no more than this, m/s².
    pub accel_limit_m_s2: f64,
    /// A commanded ω_r is reached at no more than this, rad/s².
    pub yaw_accel_limit_rad_s2: f64,
}

impl Default for CommandsConfig {
    fn default() -> Self {
        Self {
            velocity_lease_ms: 500.0,
            accel_limit_m_s2: 0.5,
            yaw_accel_limit_rad_s2: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Every service name starts with this.
    pub prefix: String,
    /// How often loop statistics are published, ms.
    pub stats_interval_ms: f64,
    /// Before its first period, wait up to this long for a recorder (a subscriber on the
    /// frames service, `balanced-log`) so that the recording holds the run from period 0 and
    /// can be replayed; 0 (the default) starts at once.
    #[serde(default)]
    pub recorder_wait_ms: f64,
}

/// The daemon's sections of one configuration file.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonSections {
    pub rt: RtConfig,
    pub bus: BusConfig,
    pub drives: DrivesConfig,
    pub imu: ImuConfig,
    pub safety: SafetyConfig,
    pub reference: ReferenceConfig,
    pub commands: CommandsConfig,
    pub ipc: IpcConfig,
    pub health: HealthConfig,
    /// `[commission]`: only `balanced commission` needs it.
    pub commission: Option<CommissionConfig>,
}

/// The whole file as the daemon reads it: the controller's keys are accepted (their contents
/// are checked by the controller's part), anything else unknown is refused.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct DaemonFile {
    #[allow(dead_code)]
    robot_params: IgnoredAny,
    #[allow(dead_code)]
    rate_hz: IgnoredAny,
    #[allow(dead_code)]
    controller: IgnoredAny,
    #[allow(dead_code)]
    limits: IgnoredAny,
    rt: RtConfig,
    bus: BusConfig,
    drives: DrivesConfig,
    #[serde(default)]
    imu: ImuConfig,
    safety: SafetyConfig,
    reference: ReferenceConfig,
    #[serde(default)]
    commands: CommandsConfig,
    ipc: IpcConfig,
    health: HealthConfig,
    #[serde(default)]
    commission: Option<CommissionConfig>,
}

impl From<DaemonFile> for DaemonSections {
    fn from(f: DaemonFile) -> Self {
        Self {
            rt: f.rt,
            bus: f.bus,
            drives: f.drives,
            imu: f.imu,
            safety: f.safety,
            reference: f.reference,
            commands: f.commands,
            ipc: f.ipc,
            health: f.health,
            commission: f.commission,
        }
    }
}
