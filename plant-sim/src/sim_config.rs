//! The simulator's configuration: the plant, its drives and sensors as they are on the robot,
//! configured separately from the daemon (a real drive knows its own node id).

use std::path::{Path, PathBuf};

use control::{Drivetrain, RobotParams};
use serde::Deserialize;
use settings::{parse_robot, ConfigError};

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Parameter mismatch against the daemon's model: the plant's body mass and centre-of-gravity
    /// height are the parameter file's times these factors.
    pub mp_scale: f64,
    pub l_scale: f64,
    /// Factors on the parameter file's body pitch inertia Jp and yaw inertia Jδ; 1 when absent.
    #[serde(default = "one")]
    pub jp_scale: f64,
    #[serde(default = "one")]
    pub j_delta_scale: f64,
    /// Produced over commanded wheel torque [right, left], each in (0, 2]; [1, 1] when absent.
    #[serde(default = "ones")]
    pub torque_scale: [f64; 2],
    /// b: viscous friction per wheel on its rate relative to the body, N·m·s/rad; 0 when absent.
    #[serde(default)]
    pub viscous_friction_nm_s_per_rad: f64,
    /// |θ| at which the body lies on the floor, rad.
    pub fallen_rad: f64,
    /// The pitch at which `run --stand` holds the body, rad (a forward lean); 0.1 when absent.
    #[serde(default = "stand_pitch")]
    pub stand_pitch_rad: f64,
}

fn one() -> f64 {
    1.0
}

fn ones() -> [f64; 2] {
    [1.0, 1.0]
}

fn one_sign() -> i8 {
    1
}

fn stand_pitch() -> f64 {
    0.1
}

impl PlantConfig {
    /// What stands between the drives' torques and the wheels.
    pub fn drivetrain(&self) -> Drivetrain {
        Drivetrain {
            torque_scale: self.torque_scale,
            viscous_nm_s_per_rad: self.viscous_friction_nm_s_per_rad,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("plant.mp_scale", self.mp_scale),
            ("plant.l_scale", self.l_scale),
            ("plant.jp_scale", self.jp_scale),
            ("plant.j_delta_scale", self.j_delta_scale),
            ("plant.fallen_rad", self.fallen_rad),
        ] {
            positive(key, v)?;
        }
        if !self
            .torque_scale
            .iter()
            .all(|k| k.is_finite() && *k > 0.0 && *k <= 2.0)
        {
            return Err(invalid(
                "plant.torque_scale",
                format!("each must be in (0, 2] (got {:?})", self.torque_scale),
            ));
        }
        non_negative(
            "plant.viscous_friction_nm_s_per_rad",
            self.viscous_friction_nm_s_per_rad,
        )?;
        if !(self.stand_pitch_rad.is_finite() && self.stand_pitch_rad.abs() < self.fallen_rad) {
            return Err(invalid(
                "plant.stand_pitch_rad",
                format!(
                    "must be finite with |·| below plant.fallen_rad = {} (got {})",
                    self.fallen_rad, self.stand_pitch_rad
                ),
            ));
        }
        Ok(())
    }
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
    /// ±1: an IMU mounted the other way round (−1) reports the negated pitch and pitch rate,
    /// or yaw and yaw rate; 1 when absent.
    #[serde(default = "one_sign")]
    pub imu_pitch_sign: i8,
    #[serde(default = "one_sign")]
    pub imu_yaw_sign: i8,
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
    /// The plant's drivetrain (`[plant]` torque_scale and viscous friction).
    pub drivetrain: Drivetrain,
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
        let pl = &file.plant;
        pl.validate()?;
        robot.mp *= pl.mp_scale;
        robot.l *= pl.l_scale;
        robot.jp *= pl.jp_scale;
        robot.j_delta *= pl.j_delta_scale;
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
            ("sensors.imu_pitch_sign", s.imu_pitch_sign),
            ("sensors.imu_yaw_sign", s.imu_yaw_sign),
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
            drivetrain: file.plant.drivetrain(),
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
mod tests;
