//! The robot's health in its other shapes: the JSON record of a [`HealthSample`] (MCAP,
//! Foxglove, `balanced-monitor --once --json`) and the rows its figures plot.

use ipc_types::{DriveHealth, HealthLevel, HealthSample};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::message::lenient;

/// `DriveHealth` as JSON: one wheel drive's telemetry as last received, and what the daemon
/// made of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DriveHealthRecord {
    /// Bus voltage the drive measures, V (0 until received)
    #[serde(deserialize_with = "lenient")]
    pub bus_voltage_v: f32,
    /// Bus current the drive draws, A
    #[serde(deserialize_with = "lenient")]
    pub bus_current_a: f32,
    /// Power stage (FET) temperature, °C
    #[serde(deserialize_with = "lenient")]
    pub fet_temp_c: f32,
    /// Motor temperature, °C
    #[serde(deserialize_with = "lenient")]
    pub motor_temp_c: f32,
    /// Iq set-point, A
    #[serde(deserialize_with = "lenient")]
    pub iq_setpoint_a: f32,
    /// Iq measured, A
    #[serde(deserialize_with = "lenient")]
    pub iq_measured_a: f32,
    /// Torque target the drive reports, motor side, N·m
    #[serde(deserialize_with = "lenient")]
    pub torque_target_nm: f32,
    /// Torque the drive estimates it produces, motor side, N·m
    #[serde(deserialize_with = "lenient")]
    pub torque_estimate_nm: f32,
    /// Torque set-point the daemon sent last, motor side, N·m
    #[serde(deserialize_with = "lenient")]
    pub torque_command_nm: f32,
    /// Factor the temperature derating applies to this wheel's torque limit, 0–1
    #[serde(deserialize_with = "lenient")]
    pub derate: f32,
    /// Age of the oldest of the four telemetry messages, ms, saturating (4294967295: one was never received)
    #[schemars(range(max = u32::MAX))]
    pub oldest_ms: u32,
    /// Firmware major, minor, revision, unreleased flag (zeros until the drive answered)
    pub fw: [u8; 4],
}

/// `HealthSample` as JSON: battery, drive temperatures and telemetry, a few tens of times a
/// second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.HealthSample.v1")]
pub struct HealthRecord {
    /// Publication counter
    pub seq: u64,
    /// CLOCK_MONOTONIC of the control period the sample was taken in, ns
    pub t_ns: u64,
    /// Right drive, then left drive
    pub drives: [DriveHealthRecord; 2],
    /// Battery voltage the protections judge (the drives' bus voltages, low-pass filtered), V
    #[serde(deserialize_with = "lenient")]
    pub battery_v: f32,
    /// Current drawn from the battery (the drives' bus currents summed), A
    #[serde(deserialize_with = "lenient")]
    pub battery_current_a: f32,
    /// State of charge estimated from voltage and current, 0–1
    #[serde(deserialize_with = "lenient")]
    pub soc: f32,
    /// Battery health level code (0 Ok, 1 Warn, 2 Limp, 3 Stop)
    pub battery_level: u8,
    /// Battery health level name
    pub battery_level_name: String,
    /// Temperature health level code (0 Ok, 1 Warn, 2 Limp, 3 Stop)
    pub thermal_level: u8,
    /// Temperature health level name
    pub thermal_level_name: String,
    /// Overall health level code: the worst, stale telemetry counted as Limp
    pub level: u8,
    /// Overall health level name
    pub level_name: String,
}

/// The name of a health level code, or `unknown(N)`.
pub fn health_level_name(code: u8) -> String {
    HealthLevel::try_from(code)
        .map(|l| l.name().to_string())
        .unwrap_or_else(|_| format!("unknown({code})"))
}

impl From<&DriveHealth> for DriveHealthRecord {
    fn from(d: &DriveHealth) -> Self {
        Self {
            bus_voltage_v: d.bus_voltage_v,
            bus_current_a: d.bus_current_a,
            fet_temp_c: d.fet_temp_c,
            motor_temp_c: d.motor_temp_c,
            iq_setpoint_a: d.iq_setpoint_a,
            iq_measured_a: d.iq_measured_a,
            torque_target_nm: d.torque_target_nm,
            torque_estimate_nm: d.torque_estimate_nm,
            torque_command_nm: d.torque_command_nm,
            derate: d.derate,
            oldest_ms: d.oldest_ms,
            fw: d.fw,
        }
    }
}

/// A recorded drive read back into its payload.
impl From<&DriveHealthRecord> for DriveHealth {
    fn from(r: &DriveHealthRecord) -> Self {
        Self {
            bus_voltage_v: r.bus_voltage_v,
            bus_current_a: r.bus_current_a,
            fet_temp_c: r.fet_temp_c,
            motor_temp_c: r.motor_temp_c,
            iq_setpoint_a: r.iq_setpoint_a,
            iq_measured_a: r.iq_measured_a,
            torque_target_nm: r.torque_target_nm,
            torque_estimate_nm: r.torque_estimate_nm,
            torque_command_nm: r.torque_command_nm,
            derate: r.derate,
            oldest_ms: r.oldest_ms,
            fw: r.fw,
        }
    }
}

impl From<&HealthSample> for HealthRecord {
    fn from(s: &HealthSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            drives: s.drives.each_ref().map(DriveHealthRecord::from),
            battery_v: s.battery_v,
            battery_current_a: s.battery_current_a,
            soc: s.soc,
            battery_level: s.battery_level,
            battery_level_name: health_level_name(s.battery_level),
            thermal_level: s.thermal_level,
            thermal_level_name: health_level_name(s.thermal_level),
            level: s.level,
            level_name: health_level_name(s.level),
        }
    }
}

/// A recorded health sample read back into its payload (the names are dropped: the codes
/// carry them).
impl From<&HealthRecord> for HealthSample {
    fn from(r: &HealthRecord) -> Self {
        Self {
            seq: r.seq,
            t_ns: r.t_ns,
            drives: r.drives.each_ref().map(DriveHealth::from),
            battery_v: r.battery_v,
            battery_current_a: r.battery_current_a,
            soc: r.soc,
            battery_level: r.battery_level,
            thermal_level: r.thermal_level,
            level: r.level,
            reserved: [0; 1],
        }
    }
}

impl DriveHealthRecord {
    /// The firmware version as `major.minor.revision` (`-dev` when unreleased), `None` until
    /// the drive answered.
    pub fn firmware(&self) -> Option<String> {
        let [major, minor, revision, unreleased] = self.fw;
        if self.fw == [0; 4] {
            return None;
        }
        let dev = if unreleased != 0 { "-dev" } else { "" };
        Some(format!("{major}.{minor}.{revision}{dev}"))
    }

    /// True once each of the drive's four telemetry messages has arrived at least once.
    pub fn telemetry_known(&self) -> bool {
        self.oldest_ms != u32::MAX
    }
}

/// One health sample as its figures plot it, the right wheel first in each pair.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct HealthRow {
    /// Seconds since the first health sample.
    pub t: f64,
    /// V, A, %.
    pub battery_v: f64,
    pub battery_current_a: f64,
    pub soc_pct: f64,
    /// [`HealthLevel`] codes.
    pub battery_level: u8,
    pub thermal_level: u8,
    pub level: u8,
    /// °C.
    pub fet_temp_c: [f64; 2],
    pub motor_temp_c: [f64; 2],
    /// The derating factor, %.
    pub derate_pct: [f64; 2],
    /// Motor side, N·m.
    pub torque_command_nm: [f64; 2],
    pub torque_estimate_nm: [f64; 2],
}

/// Health rows for the figures, in time order. A drive whose telemetry has not all arrived
/// yet reports zeros, which would plot as a fall to 0 °C or 0 N·m: its measured values are NaN
/// (left out) instead, and so are the battery's while neither drive's telemetry is complete.
/// What the daemon itself decides (torque command, derating, levels) is always plotted.
pub fn health_rows(records: &[HealthRecord]) -> Vec<HealthRow> {
    let mut records: Vec<&HealthRecord> = records.iter().collect();
    records.sort_by_key(|h| (h.t_ns, h.seq));
    let t0 = records.first().map_or(0, |h| h.t_ns);
    let known = |d: &DriveHealthRecord, v: f32| {
        if d.telemetry_known() {
            f64::from(v)
        } else {
            f64::NAN
        }
    };
    records
        .into_iter()
        .map(|h| {
            let battery = |v: f32| {
                if h.drives.iter().any(DriveHealthRecord::telemetry_known) {
                    f64::from(v)
                } else {
                    f64::NAN
                }
            };
            HealthRow {
                t: h.t_ns.saturating_sub(t0) as f64 * 1e-9,
                battery_v: battery(h.battery_v),
                battery_current_a: battery(h.battery_current_a),
                soc_pct: battery(h.soc) * 100.0,
                battery_level: h.battery_level,
                thermal_level: h.thermal_level,
                level: h.level,
                fet_temp_c: h.drives.each_ref().map(|d| known(d, d.fet_temp_c)),
                motor_temp_c: h.drives.each_ref().map(|d| known(d, d.motor_temp_c)),
                derate_pct: h.drives.each_ref().map(|d| f64::from(d.derate) * 100.0),
                torque_command_nm: h.drives.each_ref().map(|d| f64::from(d.torque_command_nm)),
                torque_estimate_nm: h.drives.each_ref().map(|d| known(d, d.torque_estimate_nm)),
            }
        })
        .collect()
}
