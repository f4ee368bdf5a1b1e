//! The simulator's configuration: the plant, its drives and sensors as they are on the robot,
//! configured separately from the daemon (a real drive knows its own node id).

use std::path::{Path, PathBuf};

use control::RobotParams;
use serde::Deserialize;
use settings::{parse_robot, ConfigError};

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Parameter mismatch against the daemon's model: the plant's body mass and centre-of-gravity
    /// height are the parameter file's times these factors.
    pub mp_scale: f64,
    pub l_scale: f64,
    /// |θ| at which the body lies on the floor, rad.
    pub fallen_rad: f64,
}

/// Disturbance profiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DisturbanceProfile {
    /// The paper's §IV sinusoids.
    Paper,
    None,
    /// A constant added from `step_at_s` on.
    Step,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    pub profile: DisturbanceProfile,
    /// Multiplies the paper's profile.
    pub scale: f64,
    /// The step, added to (v̇, θ̈, ω̇).
    pub step: [f64; 3],
    pub step_at_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Standard deviation of white noise on pitch (rad), pitch rate (rad/s), yaw rate (rad/s).
    pub imu_noise_std: [f64; 3],
    /// Constant bias on the same three.
    pub imu_bias: [f64; 3],
    /// Encoder resolution, counts per motor turn; 0 = exact.
    pub encoder_counts_per_turn: u32,
    /// Seed of the noise and frame-loss generator, for reproducible runs.
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimBusConfig {
    /// Every frame, in both directions, is delivered this many periods late.
    pub latency_periods: u32,
    /// Fraction of frames lost, in both directions.
    pub loss: f64,
    /// Fraction of frames delivered twice.
    pub duplicate: f64,
    /// Fraction of frames that overtake the frame sent before them.
    pub reorder: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimDrivesConfig {
    pub right_node: u8,
    pub left_node: u8,
    pub right_direction: i8,
    pub left_direction: i8,
    pub gear_ratio: f32,
    /// An axis in closed-loop control that hears nothing for this long goes idle, ms.
    pub watchdog_timeout_ms: f64,
    pub heartbeat_interval_ms: f64,
    /// The drives' own torque limit at the wheel, N·m.
    pub torque_limit_nm: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimIpcConfig {
    pub prefix: String,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimFile {
    robot_params: PathBuf,
    rate_hz: f64,
    plant: PlantConfig,
    disturbance: DisturbanceConfig,
    sensors: SensorConfig,
    bus: SimBusConfig,
    drives: SimDrivesConfig,
    ipc: SimIpcConfig,
}

/// A loaded, validated simulator configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The plant's parameters, mismatch applied.
    pub robot: RobotParams,
    pub rate_hz: f64,
    pub plant: PlantConfig,
    pub disturbance: DisturbanceConfig,
    pub sensors: SensorConfig,
    pub bus: SimBusConfig,
    pub drives: SimDrivesConfig,
    pub ipc: SimIpcConfig,
}

fn invalid(key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        reason: reason.into(),
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be a finite number > 0 (got {v})"),
        ))
    }
}

fn finite(key: &str, values: &[f64]) -> Result<(), ConfigError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(invalid(key, format!("must be finite (got {v})"))),
        None => Ok(()),
    }
}

impl SimConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let read = settings::read;
        let text = read(path)?;
        let file: SimFile = settings::parse_toml(path, &text)?;
        let robot_path = settings::resolve(path, &file.robot_params);
        let mut robot = parse_robot(&robot_path, &read(&robot_path)?)?;
        positive("rate_hz", file.rate_hz)?;
        positive("plant.mp_scale", file.plant.mp_scale)?;
        positive("plant.l_scale", file.plant.l_scale)?;
        positive("plant.fallen_rad", file.plant.fallen_rad)?;
        robot.mp *= file.plant.mp_scale;
        robot.l *= file.plant.l_scale;
        let d = &file.disturbance;
        finite("disturbance.scale", &[d.scale])?;
        finite("disturbance.step", &d.step)?;
        finite("disturbance.step_at_s", &[d.step_at_s])?;
        let s = &file.sensors;
        finite("sensors.imu_noise_std", &s.imu_noise_std)?;
        finite("sensors.imu_bias", &s.imu_bias)?;
        if s.imu_noise_std.iter().any(|v| *v < 0.0) {
            return Err(invalid("sensors.imu_noise_std", "must be ≥ 0"));
        }
        if !(0.0..1.0).contains(&file.bus.loss) {
            return Err(invalid(
                "bus.loss",
                format!("must be in [0, 1) (got {})", file.bus.loss),
            ));
        }
        let dr = &file.drives;
        for (key, node) in [
            ("drives.right_node", dr.right_node),
            ("drives.left_node", dr.left_node),
        ] {
            if node > 63 {
                return Err(invalid(key, format!("must be 0..=63 (got {node})")));
            }
        }
        for (key, dir) in [
            ("drives.right_direction", dr.right_direction),
            ("drives.left_direction", dr.left_direction),
        ] {
            if dir != 1 && dir != -1 {
                return Err(invalid(key, format!("must be 1 or -1 (got {dir})")));
            }
        }
        if !(dr.gear_ratio.is_finite() && dr.gear_ratio > 0.0) {
            return Err(invalid(
                "drives.gear_ratio",
                format!("must be a finite number > 0 (got {})", dr.gear_ratio),
            ));
        }
        positive("drives.watchdog_timeout_ms", dr.watchdog_timeout_ms)?;
        positive("drives.heartbeat_interval_ms", dr.heartbeat_interval_ms)?;
        positive("drives.torque_limit_nm", dr.torque_limit_nm)?;
        ipc_types::ServiceNames::new(&file.ipc.prefix)
            .map_err(|e| invalid("ipc.prefix", e.to_string()))?;
        Ok(Self {
            robot,
            rate_hz: file.rate_hz,
            plant: file.plant,
            disturbance: file.disturbance,
            sensors: file.sensors,
            bus: file.bus,
            drives: file.drives,
            ipc: file.ipc,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load_with(from: &str, to: &str) -> Result<SimConfig, ConfigError> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config");
        let dir = std::env::temp_dir().join(format!(
            "balanced-sim-config-{}-{}",
            std::process::id(),
            to.len()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let text = std::fs::read_to_string(root.join("sim.toml")).unwrap();
        assert!(text.contains(from));
        std::fs::write(dir.join("sim.toml"), text.replace(from, to)).unwrap();
        std::fs::copy(root.join("robot.toml"), dir.join("robot.toml")).unwrap();
        SimConfig::load(&dir.join("sim.toml"))
    }

    #[test]
    fn the_shipped_file_loads_and_mismatch_scales_the_plant() {
        let cfg = load_with("mp_scale = 1.0", "mp_scale = 1.2").unwrap();
        assert!((cfg.robot.mp - 4.8).abs() < 1e-12);
        assert_eq!(cfg.drives.watchdog_timeout_ms, 100.0);
    }

    #[test]
    fn bad_values_are_named() {
        for (from, to, key) in [
            ("loss = 0.0", "loss = 1.5", "bus.loss"),
            (
                "left_direction = -1",
                "left_direction = 0",
                "drives.left_direction",
            ),
            (
                "watchdog_timeout_ms = 100.0",
                "watchdog_timeout_ms = 0.0",
                "drives.watchdog_timeout_ms",
            ),
            (
                "imu_noise_std = [0.0, 0.0, 0.0]",
                "imu_noise_std = [0.0, -1.0, 0.0]",
                "sensors.imu_noise_std",
            ),
            ("profile = \"paper\"", "profile = \"gusty\"", "gusty"),
            ("seed = 1", "seed = 1\nsalt = 2", "salt"),
        ] {
            let msg = load_with(from, to).unwrap_err().to_string();
            assert!(msg.contains(key), "{to}: {msg}");
        }
    }
}
