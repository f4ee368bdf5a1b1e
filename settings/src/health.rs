//! The `[health]` section: what the daemon reads from the drives besides the encoders and
//! heartbeats (bus voltage and current, temperatures, Iq, torques) and the limits that protect
//! a balancer from its battery and its motors. Bounds and cross-checks are the daemon's
//! (`daemon::config`); docs/reliability.md ("Drive and battery health") gives the reasons.

use serde::Deserialize;

/// The whole section.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthConfig {
    /// The rate each drive sends its telemetry at, ms: what `axis0.config.can.*_msg_rate_ms`
    /// is set to on the drives. A message older than three of these is stale, and the daemon
    /// asks for it with an RTR request once per this period.
    pub telemetry_period_ms: f64,
    /// How often the health sample is published, ms.
    pub publish_interval_ms: f64,
    /// Deceleration of the reference when tracking stops, m/s² and rad/s².
    pub stop_decel_m_s2: f64,
    pub stop_yaw_decel_rad_s2: f64,
    /// A controlled stop idles the drives once the reference has stopped and the robot is
    /// nearly still, or after this long at the latest, ms.
    pub stop_timeout_ms: f64,
    pub battery: BatteryConfig,
    pub temperature: TemperatureConfig,
    pub stall: StallConfig,
}

/// The battery, as the drives' DC bus sees it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatteryConfig {
    /// Li-ion cells in series.
    pub cells: u32,
    /// The pack's internal resistance, Ω: the state of charge is estimated from the voltage
    /// the pack would show without current (V + I·R).
    pub internal_resistance_ohm: f64,
    /// Time constant of the low-pass filter on the bus voltage the thresholds judge, ms: a
    /// torque peak's sag must not stop the robot.
    pub filter_ms: f64,
    /// Per-cell thresholds on the filtered voltage, V: warn, stop tracking, controlled stop.
    pub cell_warn_v: f64,
    pub cell_limp_v: f64,
    pub cell_stop_v: f64,
    /// A level is left only once the voltage is this much (per cell) above its threshold.
    pub cell_hysteresis_v: f64,
}

/// FET and motor temperatures, °C.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureConfig {
    /// The torque limit derates linearly from `*_warn_c` (full torque) to `*_max_c`
    /// (`derate_floor` of it); above `*_max_c` tracking stops.
    pub fet_warn_c: f64,
    pub fet_max_c: f64,
    pub motor_warn_c: f64,
    pub motor_max_c: f64,
    /// The fraction of the torque limit left at the maximum temperature.
    pub derate_floor: f64,
    /// Tracking resumes being allowed once every temperature is this much below its maximum.
    pub hysteresis_c: f64,
}

/// A motor that does not do what it is told: torque estimate or measured Iq away from the
/// command for longer than `duration_ms` is a fault.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StallConfig {
    /// Allowed |estimate − command|, motor N·m, plus `relative_tolerance` × |command|.
    pub torque_tolerance_nm: f64,
    /// Allowed |measured − set-point| Iq, A, plus `relative_tolerance` × |set-point|.
    pub iq_tolerance_a: f64,
    pub relative_tolerance: f64,
    pub duration_ms: f64,
}
