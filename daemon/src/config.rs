//! The daemon's configuration: the controller's sections (read by `control`) plus the daemon's
//! own, all typed, refused on any unknown key, and checked once, by [`DaemonConfig::load`], for
//! both `check-config` and `run`: every field and its bound, the gain check, the bus load, the
//! firmware and the reference profile. What it returns, `run` can run.

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use control::config::{ConfigError, ControlConfig, Gains, Limits, SYSTEM_SECTIONS};
use control::gaincheck::{self, GainReport};
use control::{Model, Profile, VelocityTable};
use drivers::{Direction, NodeMap, OdriveFirmware, WheelDrive};
use serde::Deserialize;
use thiserror::Error;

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

/// Bounds on what a configuration may ask for, each with its reason in docs/daemon.md
/// ("Bounds"). They hold whatever the file says: no value outside them is ever run.
pub mod bounds {
    use std::ops::RangeInclusive;

    /// Control rate, Hz: at least 50 (the pitch dynamics' time constant √(L/g) is about 0.1 s
    /// and wants a handful of samples in it), at most 10 kHz (a 100 µs period is what the timer
    /// and the cycle's compute time leave room for); the bus load check comes on top.
    pub const RATE_HZ: RangeInclusive<f64> = 50.0..=10_000.0;
    /// Longest a sensor may be silent before the robot stops, ms: the fault comes within this
    /// plus two periods, while a robot leaning at a few degrees can still be caught.
    pub const SENSOR_STALE_MS_MAX: f64 = 100.0;
    /// Longest a drive's heartbeat may be silent, ms (ODrive sends one every 100 ms by default).
    pub const HEARTBEAT_TIMEOUT_MS_MAX: f64 = 500.0;
    /// How long the drives may take to reach closed-loop control after an arm command, ms: at
    /// least two of ODrive's default 100 ms heartbeats after the arm's Clear_Errors has settled
    /// (a shorter timeout could never arm), at most 10 s.
    pub const ARMING_TIMEOUT_MS: RangeInclusive<f64> = 200.0..=10_000.0;
    /// Largest motor torque a drive may be said to deliver, N·m: above any motor an
    /// ODrive-class drive runs.
    pub const MOTOR_TORQUE_MAX_NM: f64 = 100.0;
    /// Largest gear ratio, motor turns per wheel turn.
    pub const GEAR_RATIO_MAX: f32 = 100.0;
    /// CAN bit rates: classic CAN runs at most 1 Mbit/s.
    pub const BITRATE: RangeInclusive<u32> = 10_000..=1_000_000;
    /// Fastest reference, configured or commanded, m/s.
    pub const MAX_SPEED_M_S: f64 = 3.0;
    /// Fastest reference yaw rate, rad/s.
    pub const MAX_YAW_RATE_RAD_S: f64 = 6.0;
    /// Loop statistics interval, ms.
    pub const STATS_INTERVAL_MS: RangeInclusive<f64> = 10.0..=10_000.0;

    /// The longest period any accepted configuration has, ms.
    pub const PERIOD_MS_MAX: f64 = 1e3 / *RATE_HZ.start();
    /// What follows for every accepted configuration: from a sensor's last frame to zero torque
    /// takes at most the staleness limit and two periods…
    pub const SENSOR_SILENCE_TO_ZERO_TORQUE_MS_MAX: f64 = SENSOR_STALE_MS_MAX + 2.0 * PERIOD_MS_MAX;
    /// …and from a drive's last heartbeat, the heartbeat timeout and two periods.
    pub const DRIVE_SILENCE_TO_ZERO_TORQUE_MS_MAX: f64 =
        HEARTBEAT_TIMEOUT_MS_MAX + 2.0 * PERIOD_MS_MAX;
}

/// A loaded configuration that passed every check.
#[derive(Debug, Clone)]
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
    /// The drives' node ids and firmware, as the codec speaks them.
    pub nodes: NodeMap,
    /// Right and left wheel: direction and gear.
    pub wheels: [WheelDrive; 2],
    /// What the robot tracks once armed (the profile file already read and parsed).
    pub profile: Profile,
    /// The gain check's report (stable: `load` refuses anything else).
    pub gain_report: GainReport,
    pub bus_load: BusLoad,
}

/// Why a configuration may not be run. `check-config` and `run` exit 2 on each.
#[derive(Debug, Error)]
pub enum LoadError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The gains fail the gain check (the report says which and why).
    #[error("{}", unstable_text(.report))]
    Unstable { report: Box<GainReport> },
    #[error("rate_hz = {rate_hz} needs {:.0} % of a {bitrate} bit/s bus: lower rate_hz", .load.load * 100.0)]
    BusOverload {
        rate_hz: f64,
        bitrate: u32,
        load: BusLoad,
    },
}

fn unstable_text(report: &GainReport) -> String {
    report
        .faults
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

fn invalid(key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// A value as the owner would recognise it: `1e300`, not three hundred digits.
fn show(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A finite number in `(0, max]`.
fn positive_at_most(key: &str, value: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
    if !value.is_finite() || value <= 0.0 {
        return Err(invalid(
            key,
            format!("must be a finite number > 0 (got {})", show(value)),
        ));
    }
    if value > max {
        return Err(invalid(
            key,
            format!(
                "must be at most {max} {unit} (got {}; docs/daemon.md, Bounds)",
                show(value)
            ),
        ));
    }
    Ok(())
}

/// A finite number in `range`.
fn within(
    key: &str,
    value: f64,
    range: RangeInclusive<f64>,
    unit: &str,
) -> Result<(), ConfigError> {
    if !value.is_finite() || !range.contains(&value) {
        return Err(invalid(
            key,
            format!(
                "must be between {} and {} {unit} (got {}; docs/daemon.md, Bounds)",
                range.start(),
                range.end(),
                show(value)
            ),
        ));
    }
    Ok(())
}

impl DaemonConfig {
    /// Reads `path` (and the robot parameter and profile files it names) and runs every check
    /// the daemon has, so that what `check-config` accepts `run` runs, and what one refuses the
    /// other refuses with the same words.
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        let text = control::config::read(path)?;
        let control = ControlConfig::parse(path, &text, control::config::read)?;
        let file: DaemonFile = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        within("rate_hz", control.rate_hz, bounds::RATE_HZ, "Hz")?;
        validate_fields(&file, &control)?;
        let nodes = node_map(&file.drives)?;
        let wheels = [
            wheel(
                "drives.right_direction",
                file.drives.right_direction,
                &file.drives,
            )?,
            wheel(
                "drives.left_direction",
                file.drives.left_direction,
                &file.drives,
            )?,
        ];
        let profile = profile(path, &file.reference)?;
        let gain_report =
            gaincheck::check(&Model::new(control.robot), &control.gains, control.period());
        if !gain_report.is_stable() {
            return Err(LoadError::Unstable {
                report: Box::new(gain_report),
            });
        }
        let bus_load = BusLoad::estimate(control.rate_hz, file.bus.bitrate);
        if bus_load.load > 1.0 {
            return Err(LoadError::BusOverload {
                rate_hz: control.rate_hz,
                bitrate: file.bus.bitrate,
                load: bus_load,
            });
        }
        Ok(Self {
            control,
            rt: file.rt,
            bus: file.bus,
            drives: file.drives,
            safety: file.safety,
            reference: file.reference,
            ipc: file.ipc,
            path: path.to_path_buf(),
            nodes,
            wheels,
            profile,
            gain_report,
            bus_load,
        })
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

    /// A drive whose heartbeat is older than this is a fault, ns.
    pub fn heartbeat_timeout_ns(&self) -> u64 {
        (self.drives.heartbeat_timeout_ms * 1e6) as u64
    }

    /// The longest a silent sensor can keep the robot under control, ns: the fault is seen in
    /// the first period whose wake-up is past the limit, and the last frame may have waited up
    /// to a period to be taken off the bus.
    pub fn worst_sensor_silence_to_zero_torque_ns(&self) -> u64 {
        self.sensor_stale_ns() + 2 * self.period_ns()
    }

    /// The same for a silent drive (its heartbeat).
    pub fn worst_drive_silence_to_zero_torque_ns(&self) -> u64 {
        self.heartbeat_timeout_ns() + 2 * self.period_ns()
    }
}

/// Every field of the daemon's sections against its type's rules and its bound.
fn validate_fields(file: &DaemonFile, control: &ControlConfig) -> Result<(), ConfigError> {
    let rt = &file.rt;
    if !(1..=99).contains(&rt.priority) {
        return Err(invalid(
            "rt.priority",
            format!("must be 1..=99 (got {})", rt.priority),
        ));
    }
    if let Some(cpu) = rt.cpu {
        // CPU_SETSIZE: whether the CPU exists is for the affinity call to say.
        if cpu >= 1024 {
            return Err(invalid(
                "rt.cpu",
                format!("must be a CPU index below 1024 (got {cpu})"),
            ));
        }
    }
    drivers::BusSpec::parse(&file.bus.default)
        .map_err(|e| invalid("bus.default", e.to_string()))?;
    if !bounds::BITRATE.contains(&file.bus.bitrate) {
        return Err(invalid(
            "bus.bitrate",
            format!(
                "must be between {} and {} bit/s (got {})",
                bounds::BITRATE.start(),
                bounds::BITRATE.end(),
                file.bus.bitrate
            ),
        ));
    }
    let d = &file.drives;
    if !d.gear_ratio.is_finite() || d.gear_ratio <= 0.0 || d.gear_ratio > bounds::GEAR_RATIO_MAX {
        return Err(invalid(
            "drives.gear_ratio",
            format!(
                "must be a finite number > 0 and at most {} (got {})",
                bounds::GEAR_RATIO_MAX,
                d.gear_ratio
            ),
        ));
    }
    positive_at_most(
        "drives.motor_torque_max_nm",
        d.motor_torque_max_nm,
        bounds::MOTOR_TORQUE_MAX_NM,
        "N·m",
    )?;
    let wheel_max = d.motor_torque_max_nm * d.gear_ratio as f64;
    if control.limits.torque_per_wheel_nm > wheel_max {
        return Err(invalid(
            "limits.torque_per_wheel_nm",
            format!(
                "= {} exceeds what the drives deliver at the wheel: drives.motor_torque_max_nm \
                 × drives.gear_ratio = {wheel_max}",
                show(control.limits.torque_per_wheel_nm)
            ),
        ));
    }
    positive_at_most(
        "drives.heartbeat_timeout_ms",
        d.heartbeat_timeout_ms,
        bounds::HEARTBEAT_TIMEOUT_MS_MAX,
        "ms",
    )?;
    within(
        "drives.arming_timeout_ms",
        d.arming_timeout_ms,
        bounds::ARMING_TIMEOUT_MS,
        "ms",
    )?;
    let s = &file.safety;
    if s.sensor_stale_periods == 0 {
        return Err(invalid("safety.sensor_stale_periods", "must be ≥ 1"));
    }
    let stale_periods_ms = s.sensor_stale_periods as f64 * 1e3 / control.rate_hz;
    if stale_periods_ms > bounds::SENSOR_STALE_MS_MAX {
        return Err(invalid(
            "safety.sensor_stale_periods",
            format!(
                "= {} periods at rate_hz = {} is {stale_periods_ms} ms: must be at most {} ms \
                 (docs/daemon.md, Bounds)",
                s.sensor_stale_periods,
                control.rate_hz,
                bounds::SENSOR_STALE_MS_MAX
            ),
        ));
    }
    positive_at_most(
        "safety.sensor_stale_min_ms",
        s.sensor_stale_min_ms,
        bounds::SENSOR_STALE_MS_MAX,
        "ms",
    )?;
    let r = &file.reference;
    positive_at_most(
        "reference.max_speed_m_s",
        r.max_speed_m_s,
        bounds::MAX_SPEED_M_S,
        "m/s",
    )?;
    positive_at_most(
        "reference.max_yaw_rate_rad_s",
        r.max_yaw_rate_rad_s,
        bounds::MAX_YAW_RATE_RAD_S,
        "rad/s",
    )?;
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
    ipc_types::ServiceNames::new(&file.ipc.prefix)
        .map_err(|e| invalid("ipc.prefix", e.to_string()))?;
    within(
        "ipc.stats_interval_ms",
        file.ipc.stats_interval_ms,
        bounds::STATS_INTERVAL_MS,
        "ms",
    )?;
    Ok(())
}

/// The codec's node map: node ids in range, distinct, clear of the IMU's ids, and a firmware
/// the codec speaks.
fn node_map(d: &DrivesConfig) -> Result<NodeMap, ConfigError> {
    let firmware = match d.firmware {
        Firmware::V0_6 => OdriveFirmware::V0_6,
        Firmware::V0_5 => OdriveFirmware::V0_5,
    };
    NodeMap::new(d.right_node, d.left_node, firmware).map_err(|e| {
        use drivers::CodecConfigError as E;
        let key = match e {
            E::UnsupportedFirmware(_) => "drives.firmware",
            E::NodeIdOutOfRange(n) if n == d.right_node => "drives.right_node",
            E::NodeIdOutOfRange(_) | E::DuplicateNode(_) => "drives.left_node",
            E::CollidesWithImu { node, .. } if node == d.right_node => "drives.right_node",
            E::CollidesWithImu { .. } => "drives.left_node",
        };
        invalid(key, e.to_string())
    })
}

fn wheel(key: &str, sign: i8, d: &DrivesConfig) -> Result<WheelDrive, ConfigError> {
    let direction = Direction::from_sign(sign)
        .ok_or_else(|| invalid(key, format!("must be 1 or -1 (got {sign})")))?;
    WheelDrive::new(direction, d.gear_ratio)
        .map_err(|e| invalid("drives.gear_ratio", e.to_string()))
}

/// The reference profile, with a profile file read and parsed here rather than at arming.
fn profile(path: &Path, r: &ReferenceConfig) -> Result<Profile, ConfigError> {
    Ok(match r.kind {
        ReferenceKind::Line | ReferenceKind::Circle => Profile::Constant {
            v: r.v,
            omega: r.omega,
        },
        ReferenceKind::Commands => Profile::Constant { v: 0.0, omega: 0.0 },
        ReferenceKind::Profile => {
            let rel = r
                .profile
                .as_deref()
                .ok_or_else(|| invalid("reference.profile", "is required"))?;
            let file = path.parent().unwrap_or(Path::new(".")).join(rel);
            let text = control::config::read(&file)?;
            let table = VelocityTable::from_csv(&text)
                .map_err(|e| invalid("reference.profile", format!("{}: {e}", file.display())))?;
            // A profile is a reference like any other: within the same bounds.
            if let Some((t, v, omega)) = table.rows().find(|(_, v, omega)| {
                v.abs() > r.max_speed_m_s || omega.abs() > r.max_yaw_rate_rad_s
            }) {
                return Err(invalid(
                    "reference.profile",
                    format!(
                        "{}: at t = {t} s, v = {v} m/s / omega = {omega} rad/s exceed \
                         reference.max_speed_m_s = {} / max_yaw_rate_rad_s = {}",
                        file.display(),
                        r.max_speed_m_s,
                        r.max_yaw_rate_rad_s
                    ),
                ));
            }
            Profile::Table(table)
        }
    })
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
