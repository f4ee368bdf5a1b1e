//! The daemon's configuration: the controller's sections (read by `control`) plus the daemon's
//! own, all typed, refused on any unknown key, validated once at start-up.

use std::path::{Path, PathBuf};

use control::config::{ConfigError, ControlConfig, Gains, Limits, SYSTEM_SECTIONS};
use serde::Deserialize;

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
    /// A drive whose heartbeat is older than this is a fault, ms.
    pub heartbeat_timeout_ms: f64,
    /// Both drives must report closed-loop control within this time of the arm command, ms.
    pub arming_timeout_ms: f64,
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
    /// Bounds on every reference, configured or commanded.
    pub max_speed_m_s: f64,
    pub max_yaw_rate_rad_s: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Every service name starts with this.
    pub prefix: String,
    /// How often loop statistics are published, ms.
    pub stats_interval_ms: f64,
}

/// The daemon's sections of a configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct DaemonFile {
    robot_params: PathBuf,
    rate_hz: f64,
    controller: Gains,
    limits: Limits,
    rt: RtConfig,
    bus: BusConfig,
    drives: DrivesConfig,
    safety: SafetyConfig,
    reference: ReferenceConfig,
    ipc: IpcConfig,
}

/// A loaded, validated daemon configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonConfig {
    pub control: ControlConfig,
    pub rt: RtConfig,
    pub bus: BusConfig,
    pub drives: DrivesConfig,
    pub safety: SafetyConfig,
    pub reference: ReferenceConfig,
    pub ipc: IpcConfig,
    /// Where the file was read from (relative paths inside it resolve against its folder).
    pub path: PathBuf,
}

fn invalid(key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

fn positive_ms(key: &str, value: f64) -> Result<(), ConfigError> {
    if !value.is_finite() || value <= 0.0 {
        return Err(invalid(
            key,
            format!("must be a finite number > 0 (got {value})"),
        ));
    }
    Ok(())
}

impl DaemonConfig {
    /// Reads, parses and validates `path` and the robot parameter file it names.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let control = ControlConfig::load(path)?;
        let file: DaemonFile = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let cfg = Self {
            control,
            rt: file.rt,
            bus: file.bus,
            drives: file.drives,
            safety: file.safety,
            reference: file.reference,
            ipc: file.ipc,
            path: path.to_path_buf(),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=99).contains(&self.rt.priority) {
            return Err(invalid(
                "rt.priority",
                format!("must be 1..=99 (got {})", self.rt.priority),
            ));
        }
        if let Some(cpu) = self.rt.cpu {
            // CPU_SETSIZE: whether the CPU exists is for the affinity call to say.
            if cpu >= 1024 {
                return Err(invalid(
                    "rt.cpu",
                    format!("must be a CPU index below 1024 (got {cpu})"),
                ));
            }
        }
        drivers::BusSpec::parse(&self.bus.default)
            .map_err(|e| invalid("bus.default", e.to_string()))?;
        if self.bus.bitrate == 0 {
            return Err(invalid("bus.bitrate", "must be > 0"));
        }
        let d = &self.drives;
        for (key, node) in [
            ("drives.right_node", d.right_node),
            ("drives.left_node", d.left_node),
        ] {
            if node > 63 {
                return Err(invalid(
                    key,
                    format!("must be a CANSimple node id 0..=63 (got {node})"),
                ));
            }
        }
        if d.right_node == d.left_node {
            return Err(invalid(
                "drives.left_node",
                format!("equals drives.right_node ({})", d.right_node),
            ));
        }
        for (key, dir) in [
            ("drives.right_direction", d.right_direction),
            ("drives.left_direction", d.left_direction),
        ] {
            if dir != 1 && dir != -1 {
                return Err(invalid(key, format!("must be 1 or -1 (got {dir})")));
            }
        }
        if !d.gear_ratio.is_finite() || d.gear_ratio <= 0.0 {
            return Err(invalid(
                "drives.gear_ratio",
                format!("must be a finite number > 0 (got {})", d.gear_ratio),
            ));
        }
        positive_ms("drives.heartbeat_timeout_ms", d.heartbeat_timeout_ms)?;
        positive_ms("drives.arming_timeout_ms", d.arming_timeout_ms)?;
        if self.safety.sensor_stale_periods == 0 {
            return Err(invalid("safety.sensor_stale_periods", "must be ≥ 1"));
        }
        positive_ms(
            "safety.sensor_stale_min_ms",
            self.safety.sensor_stale_min_ms,
        )?;
        let r = &self.reference;
        positive_ms("reference.max_speed_m_s", r.max_speed_m_s)?;
        positive_ms("reference.max_yaw_rate_rad_s", r.max_yaw_rate_rad_s)?;
        for (key, value) in [("reference.v", r.v), ("reference.omega", r.omega)] {
            if !value.is_finite() {
                return Err(invalid(
                    key,
                    format!("must be a finite number (got {value})"),
                ));
            }
        }
        if r.v.abs() > r.max_speed_m_s {
            return Err(invalid(
                "reference.v",
                format!(
                    "|{}| exceeds reference.max_speed_m_s = {}",
                    r.v, r.max_speed_m_s
                ),
            ));
        }
        if r.omega.abs() > r.max_yaw_rate_rad_s {
            return Err(invalid(
                "reference.omega",
                format!(
                    "|{}| exceeds reference.max_yaw_rate_rad_s = {}",
                    r.omega, r.max_yaw_rate_rad_s
                ),
            ));
        }
        if r.start.iter().any(|v| !v.is_finite()) {
            return Err(invalid("reference.start", "must be three finite numbers"));
        }
        if r.kind == ReferenceKind::Line && r.omega != 0.0 {
            return Err(invalid(
                "reference.omega",
                "must be 0 for kind = \"line\" (use \"circle\")",
            ));
        }
        match (r.kind, &r.profile) {
            (ReferenceKind::Profile, None) => {
                return Err(invalid(
                    "reference.profile",
                    "is required for kind = \"profile\"",
                ))
            }
            (ReferenceKind::Profile, Some(_)) => {}
            (_, Some(_)) => {
                return Err(invalid(
                    "reference.profile",
                    "is only used with kind = \"profile\"",
                ))
            }
            _ => {}
        }
        ipc_types::ServiceNames::new(&self.ipc.prefix)
            .map_err(|e| invalid("ipc.prefix", e.to_string()))?;
        positive_ms("ipc.stats_interval_ms", self.ipc.stats_interval_ms)?;
        Ok(())
    }

    /// The daemon's own section names, which must be the ones the controller's reader skips.
    pub fn system_sections() -> &'static [&'static str] {
        SYSTEM_SECTIONS
    }

    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.control.rate_hz).round() as u64
    }

    /// The sensor staleness limit: N periods or the minimum in ms, whichever is longer.
    pub fn sensor_stale_ns(&self) -> u64 {
        let periods = self.safety.sensor_stale_periods as u64 * self.period_ns();
        periods.max((self.safety.sensor_stale_min_ms * 1e6) as u64)
    }

    /// Bus load of one control cycle at the configured rate and bit rate.
    pub fn bus_load(&self) -> BusLoad {
        BusLoad::estimate(self.control.rate_hz, self.bus.bitrate)
    }
}

/// Bus load estimate for the cyclic traffic: 2 encoder + 2 IMU frames in, 2 torque frames out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoad {
    pub frames_per_cycle: u32,
    pub bits_per_cycle: u32,
    pub cycle_time_us: f64,
    /// Fraction of the bus the cyclic traffic occupies.
    pub load: f64,
}

impl BusLoad {
    /// Worst-case bits of a classic 11-bit frame with 8 data bytes: 44 + 64 = 108 bits before
    /// stuffing, up to ⌊(34 + 64 − 1)/4⌋ = 24 stuff bits, plus 3 bits of interframe space.
    pub const BITS_PER_FRAME: u32 = 135;
    /// Frames per control cycle: 2 encoder estimates, 2 IMU frames, 2 torque commands.
    pub const FRAMES_PER_CYCLE: u32 = 6;

    pub fn estimate(rate_hz: f64, bitrate: u32) -> Self {
        let bits = Self::BITS_PER_FRAME * Self::FRAMES_PER_CYCLE;
        let cycle_time_us = bits as f64 / bitrate as f64 * 1e6;
        Self {
            frames_per_cycle: Self::FRAMES_PER_CYCLE,
            bits_per_cycle: bits,
            cycle_time_us,
            load: cycle_time_us * 1e-6 * rate_hz,
        }
    }
}
