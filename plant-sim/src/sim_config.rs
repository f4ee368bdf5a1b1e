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

/// Which motor, if any, is disconnected (open phases): its drive works, the motor does nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeadMotor {
    /// Both motors work.
    None,
    /// The right axis's motor is disconnected.
    Right,
    /// The left axis's motor is disconnected.
    Left,
}

impl DeadMotor {
    /// Whether the motor of axis `i` (0 right, 1 left) is the dead one.
    pub fn is(self, i: usize) -> bool {
        matches!((self, i), (DeadMotor::Right, 0) | (DeadMotor::Left, 1))
    }
}

/// The drives' power side: the battery, the motors' currents and temperatures, and the limits
/// at which an ODrive disarms itself (docs/simulator.md, "Power side").
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowerConfig {
    /// Li-ion cells in series.
    pub cells: u32,
    /// Capacity, Ah.
    pub capacity_ah: f64,
    /// State of charge at start, 0–1.
    pub soc_start: f64,
    /// The pack's internal resistance, Ω.
    pub internal_resistance_ohm: f64,
    /// What the electronics draw whatever the motors do, A.
    pub idle_current_a: f64,
    /// Motor torque per A of Iq, N·m/A.
    pub torque_constant_nm_per_a: f64,
    /// Winding resistance of one motor, Ω: copper loss Iq²·R.
    pub phase_resistance_ohm: f64,
    /// Air temperature, °C: where motors and FETs cool towards.
    pub ambient_c: f64,
    /// Starting temperatures [right, left], °C.
    pub motor_temp_start_c: [f64; 2],
    pub fet_temp_start_c: [f64; 2],
    /// Motor thermal model: C·dT/dt = Iq²·R − (T − T_ambient)/R_th.
    pub motor_thermal_capacity_j_per_k: f64,
    pub motor_thermal_resistance_k_per_w: f64,
    /// FET thermal model: τ·dT/dt = k·Iq² − (T − T_ambient); k is the steady rise per A².
    pub fet_thermal_rise_k_per_a2: f64,
    pub fet_thermal_time_constant_s: f64,
    /// Below this bus voltage an axis disarms with DC_BUS_UNDER_VOLTAGE, V.
    pub undervoltage_trip_v: f64,
    /// Above these an axis disarms with MOTOR_OVER_TEMP or INVERTER_OVER_TEMP, °C.
    pub motor_over_temp_c: f64,
    pub fet_over_temp_c: f64,
    pub dead_motor: DeadMotor,
    /// Each axis sends Get_Bus_Voltage_Current, Get_Temperature, Get_Iq and Get_Torques this
    /// often, ms (`axis0.config.can.*_msg_rate_ms`); 0 = only as answers to RTR requests.
    pub telemetry_interval_ms: f64,
    /// Loads on the battery besides the drives (lights, a computer, a payload), each drawing
    /// its current over a window of the simulator's time: `[[power.accessory_loads]]` tables.
    /// None when absent.
    #[serde(default)]
    pub accessory_loads: Vec<AccessoryLoad>,
}

/// A current drawn from the battery outside the drives, from `from_s` to `to_s` after the
/// simulator starts (so also while the robot is on its stand).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessoryLoad {
    pub from_s: f64,
    pub to_s: f64,
    pub current_a: f64,
}

impl PowerConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=100).contains(&self.cells) {
            return Err(invalid(
                "power.cells",
                format!("must be 1..=100 (got {})", self.cells),
            ));
        }
        if !(0.0..=1.0).contains(&self.soc_start) {
            return Err(invalid(
                "power.soc_start",
                format!("must be in [0, 1] (got {})", self.soc_start),
            ));
        }
        for (key, v) in [
            ("power.capacity_ah", self.capacity_ah),
            (
                "power.torque_constant_nm_per_a",
                self.torque_constant_nm_per_a,
            ),
            (
                "power.motor_thermal_capacity_j_per_k",
                self.motor_thermal_capacity_j_per_k,
            ),
            (
                "power.motor_thermal_resistance_k_per_w",
                self.motor_thermal_resistance_k_per_w,
            ),
            (
                "power.fet_thermal_time_constant_s",
                self.fet_thermal_time_constant_s,
            ),
            ("power.undervoltage_trip_v", self.undervoltage_trip_v),
        ] {
            positive(key, v)?;
        }
        for (key, v) in [
            (
                "power.internal_resistance_ohm",
                self.internal_resistance_ohm,
            ),
            ("power.idle_current_a", self.idle_current_a),
            ("power.phase_resistance_ohm", self.phase_resistance_ohm),
            (
                "power.fet_thermal_rise_k_per_a2",
                self.fet_thermal_rise_k_per_a2,
            ),
            ("power.telemetry_interval_ms", self.telemetry_interval_ms),
        ] {
            non_negative(key, v)?;
        }
        for (k, load) in self.accessory_loads.iter().enumerate() {
            let key = format!("power.accessory_loads[{k}]");
            finite(&key, &[load.from_s, load.to_s, load.current_a])?;
            if !(load.from_s >= 0.0 && load.from_s < load.to_s) {
                return Err(invalid(
                    &key,
                    format!(
                        "from_s = {} must be ≥ 0 and below to_s = {}",
                        load.from_s, load.to_s
                    ),
                ));
            }
            if !(0.0..=100.0).contains(&load.current_a) {
                return Err(invalid(
                    &key,
                    format!("current_a must be 0..=100 A (got {})", load.current_a),
                ));
            }
        }
        finite("power.ambient_c", &[self.ambient_c])?;
        finite("power.motor_temp_start_c", &self.motor_temp_start_c)?;
        finite("power.fet_temp_start_c", &self.fet_temp_start_c)?;
        let full_v = f64::from(self.cells) * crate::power::CELL_FULL_V;
        if self.undervoltage_trip_v >= full_v {
            return Err(invalid(
                "power.undervoltage_trip_v",
                format!(
                    "must be below the full pack's {full_v} V (got {})",
                    self.undervoltage_trip_v
                ),
            ));
        }
        for (key, limit) in [
            ("power.motor_over_temp_c", self.motor_over_temp_c),
            ("power.fet_over_temp_c", self.fet_over_temp_c),
        ] {
            finite(key, &[limit])?;
            if limit <= self.ambient_c {
                return Err(invalid(
                    key,
                    format!("must be above power.ambient_c (got {limit})"),
                ));
            }
        }
        Ok(())
    }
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
    power: PowerConfig,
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
    pub power: PowerConfig,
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

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("must be a finite number ≥ 0 (got {v})"),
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
        file.power.validate()?;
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
            power: file.power,
            ipc: file.ipc,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config")
    }

    fn load_with(from: &str, to: &str) -> Result<SimConfig, ConfigError> {
        static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let root = root();
        let dir = std::env::temp_dir().join(format!(
            "balanced-sim-config-{}-{}",
            std::process::id(),
            RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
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
        assert_eq!(cfg.power, crate::power::tests::healthy());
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
            ("soc_start = 0.9", "soc_start = 1.5", "power.soc_start"),
            ("cells = 6", "cells = 0", "power.cells"),
            (
                "capacity_ah = 5.0",
                "capacity_ah = 0.0",
                "power.capacity_ah",
            ),
            (
                "internal_resistance_ohm = 0.1",
                "internal_resistance_ohm = -0.1",
                "power.internal_resistance_ohm",
            ),
            (
                "motor_temp_start_c = [25.0, 25.0]",
                "motor_temp_start_c = [25.0, nan]",
                "power.motor_temp_start_c",
            ),
            (
                "undervoltage_trip_v = 18.0",
                "undervoltage_trip_v = 25.5",
                "power.undervoltage_trip_v",
            ),
            (
                "motor_over_temp_c = 110.0",
                "motor_over_temp_c = 20.0",
                "power.motor_over_temp_c",
            ),
            (
                "telemetry_interval_ms = 50.0",
                "telemetry_interval_ms = -5.0",
                "power.telemetry_interval_ms",
            ),
            ("dead_motor = \"none\"", "dead_motor = \"both\"", "both"),
            // A missing key is named, and so is one the section does not have.
            ("idle_current_a = 0.3", "", "idle_current_a"),
            ("cells = 6", "cells = 6\nvoltage_v = 24.0", "voltage_v"),
        ] {
            let msg = load_with(from, to).unwrap_err().to_string();
            assert!(msg.contains(key), "{to}: {msg}");
        }
    }

    #[test]
    fn the_power_variants_load_and_differ_only_in_their_power_side() {
        let shipped = SimConfig::load(&root().join("sim.toml")).unwrap();
        let variant = |name: &str| {
            let cfg = SimConfig::load(&root().join(name)).unwrap();
            let same = SimConfig {
                power: shipped.power.clone(),
                ..cfg.clone()
            };
            assert_eq!(same, shipped, "{name}: only [power] differs");
            cfg.power
        };
        let weak = crate::power::PowerModel::new(&variant("sim-weak-battery.toml"));
        let rest_v = weak.axis(0).bus_voltage_v;
        assert!(rest_v > 21.0 && rest_v < 22.0, "at rest {rest_v} V");
        let hot = variant("sim-hot-motor.toml");
        assert!(hot.motor_temp_start_c[0] > 80.0 && hot.motor_temp_start_c[0] < 100.0);
        assert_eq!(hot.motor_temp_start_c[1], hot.ambient_c);
        assert_eq!(variant("sim-dead-motor.toml").dead_motor, DeadMotor::Right);
    }
}
