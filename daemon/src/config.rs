//! The daemon's configuration: the file parsed once by `settings` into the controller's
//! sections (validated by `control`) and the daemon's own, all typed, refused on any unknown
//! key, and checked once, by [`DaemonConfig::load`], for both `check-config` and `run`: every
//! field and its bound, the gain check, the bus load, the firmware and the reference profile.
//! What it returns, `run` can run.

use std::path::{Path, PathBuf};

use control::gaincheck::{self, GainReport};
use control::{ControlConfig, Model, Profile};
use drivers::{ImuMounting, NodeMap, WheelDrive};
use settings::{ConfigError, ConfigFile, DaemonSections, Sources};
use thiserror::Error;

pub mod bounds;
mod checks;
mod commission;
mod health;

pub use settings::daemon::{
    BatteryConfig, BusConfig, CommandsConfig, DrivesConfig, Firmware, HealthConfig, IpcConfig,
    ReferenceConfig, ReferenceKind, RtConfig, SafetyConfig, StallConfig, TemperatureConfig,
};

use checks::{imu_mounting, node_map, profile, validate_fields, wheel, within};

/// A loaded configuration that passed every check.
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    pub control: ControlConfig,
    /// The daemon's sections of the file (rt, bus, drives, safety, reference, ipc), checked.
    pub sections: DaemonSections,
    /// Where the file was read from (relative paths inside it resolve against its folder).
    pub path: PathBuf,
    /// The drives' node ids and firmware, as the codec speaks them.
    pub nodes: NodeMap,
    /// Right and left wheel: direction and gear.
    pub wheels: [WheelDrive; 2],
    /// The IMU's axes against the model's.
    pub imu: ImuMounting,
    /// What the robot tracks once armed (the profile file already read and parsed).
    pub profile: Profile,
    /// The gain check's report (stable: `load` refuses anything else).
    pub gain_report: GainReport,
    pub bus_load: BusLoad,
    /// Every file read, as read: published at start so that a recording can be replayed with
    /// this configuration.
    pub sources: Sources,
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

impl DaemonConfig {
    /// Reads `path` (and the robot parameter and profile files it names) and runs every check
    /// the daemon has, so that what `check-config` accepts `run` runs, and what one refuses the
    /// other refuses with the same words.
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        let recorder = settings::Recorder::default();
        let mut cfg = Self::load_with(path, &|p| recorder.read(p))?;
        cfg.sources = recorder.into_sources();
        Ok(cfg)
    }

    /// The configuration a recording kept (its files as they were read), with every check
    /// [`DaemonConfig::load`] runs.
    pub fn from_sources(sources: &Sources) -> Result<Self, LoadError> {
        let mut cfg = Self::load_with(sources.main(), &|p| sources.read(p))?;
        cfg.sources = sources.clone();
        Ok(cfg)
    }

    fn load_with(
        path: &Path,
        read: &dyn Fn(&Path) -> Result<String, ConfigError>,
    ) -> Result<Self, LoadError> {
        let text = read(path)?;
        let document = ConfigFile::parse(path, &text)?;
        let control = document.control(read)?;
        let file = document.daemon()?;
        within("rate_hz", control.rate_hz, bounds::RATE_HZ, "Hz")?;
        validate_fields(&file, &control)?;
        if let Some(c) = &file.commission {
            commission::validate(c, &control)?;
        }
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
        let imu = imu_mounting(&file.imu)?;
        let profile = profile(path, &file.reference, read)?;
        let gain_report =
            gaincheck::check(&Model::new(control.robot), &control.gains, control.period());
        if !gain_report.is_stable() {
            return Err(LoadError::Unstable {
                report: Box::new(gain_report),
            });
        }
        let bus_load = BusLoad::estimate(
            control.rate_hz,
            file.bus.bitrate,
            file.health.telemetry_period_ms,
        );
        if bus_load.load > 1.0 {
            return Err(LoadError::BusOverload {
                rate_hz: control.rate_hz,
                bitrate: file.bus.bitrate,
                load: bus_load,
            });
        }
        Ok(Self {
            control,
            sections: file,
            path: path.to_path_buf(),
            nodes,
            wheels,
            imu,
            profile,
            gain_report,
            bus_load,
            sources: Sources::default(),
        })
    }

    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.control.rate_hz).round() as u64
    }

    /// The sensor staleness limit: N periods or the minimum in ms, whichever is longer.
    pub fn sensor_stale_ns(&self) -> u64 {
        let periods = self.sections.safety.sensor_stale_periods as u64 * self.period_ns();
        periods.max((self.sections.safety.sensor_stale_min_ms * 1e6) as u64)
    }

    /// A drive whose heartbeat is older than this is a fault, ns.
    pub fn heartbeat_timeout_ns(&self) -> u64 {
        (self.sections.drives.heartbeat_timeout_ms * 1e6) as u64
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

/// Bus load estimate: every period 2 encoder + 2 IMU frames in and 2 torque frames out; besides,
/// each drive's heartbeat (every 100 ms, ODrive's default) and its four telemetry messages once
/// per `health.telemetry_period_ms`, counted twice (a drive that does not send one cyclically
/// is asked with an RTR request, and answers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoad {
    pub frames_per_cycle: u32,
    pub bits_per_cycle: u32,
    pub cycle_time_us: f64,
    /// Heartbeats, telemetry and telemetry requests, frames per second.
    pub background_frames_per_s: f64,
    /// Fraction of the bus all of it occupies.
    pub load: f64,
}

impl BusLoad {
    /// Worst-case bits of a classic 11-bit frame with 8 data bytes: 44 + 64 = 108 bits before
    /// stuffing, up to ⌊(34 + 64 − 1)/4⌋ = 24 stuff bits, plus 3 bits of interframe space.
    pub const BITS_PER_FRAME: u32 = 135;
    /// Frames per control cycle: 2 encoder estimates, 2 IMU frames, 2 torque commands.
    pub const FRAMES_PER_CYCLE: u32 = 6;
    /// Telemetry messages per drive: bus voltage and current, temperatures, Iq, torques.
    pub const TELEMETRY_MESSAGES: u32 = 4;
    /// ODrive's default heartbeat interval, s.
    pub const HEARTBEAT_INTERVAL_S: f64 = 0.1;

    pub fn estimate(rate_hz: f64, bitrate: u32, telemetry_period_ms: f64) -> Self {
        let bits = Self::BITS_PER_FRAME * Self::FRAMES_PER_CYCLE;
        let cycle_time_us = bits as f64 / bitrate as f64 * 1e6;
        let per_drive = 2.0 * Self::TELEMETRY_MESSAGES as f64 / (telemetry_period_ms * 1e-3)
            + 1.0 / Self::HEARTBEAT_INTERVAL_S;
        let background_frames_per_s = 2.0 * per_drive;
        let background_bits_per_s = background_frames_per_s * Self::BITS_PER_FRAME as f64;
        Self {
            frames_per_cycle: Self::FRAMES_PER_CYCLE,
            bits_per_cycle: bits,
            cycle_time_us,
            background_frames_per_s,
            load: cycle_time_us * 1e-6 * rate_hz + background_bits_per_s / bitrate as f64,
        }
    }
}
