//! The checks of the `[health]` section: every field within its bound ([`super::bounds`]) and
//! the thresholds in order, so that no configuration can turn a protection off.

use settings::daemon::HealthConfig;
use settings::ConfigError;

use super::bounds;
use super::checks::{invalid, within};

/// Every field of `[health]`; `motor_torque_max_nm` bounds the stall tolerance.
pub(super) fn validate(h: &HealthConfig, motor_torque_max_nm: f64) -> Result<(), ConfigError> {
    within(
        "health.telemetry_period_ms",
        h.telemetry_period_ms,
        bounds::TELEMETRY_PERIOD_MS,
        "ms",
    )?;
    within(
        "health.publish_interval_ms",
        h.publish_interval_ms,
        bounds::HEALTH_PUBLISH_MS,
        "ms",
    )?;
    within(
        "health.stop_decel_m_s2",
        h.stop_decel_m_s2,
        bounds::STOP_DECEL,
        "m/s²",
    )?;
    within(
        "health.stop_yaw_decel_rad_s2",
        h.stop_yaw_decel_rad_s2,
        bounds::STOP_DECEL,
        "rad/s²",
    )?;
    within(
        "health.stop_timeout_ms",
        h.stop_timeout_ms,
        bounds::STOP_TIMEOUT_MS,
        "ms",
    )?;

    let b = &h.battery;
    if !bounds::CELLS.contains(&b.cells) {
        return Err(invalid(
            "health.battery.cells",
            format!(
                "must be between {} and {} (got {})",
                bounds::CELLS.start(),
                bounds::CELLS.end(),
                b.cells
            ),
        ));
    }
    within(
        "health.battery.internal_resistance_ohm",
        b.internal_resistance_ohm,
        bounds::INTERNAL_RESISTANCE_OHM,
        "Ω",
    )?;
    within(
        "health.battery.filter_ms",
        b.filter_ms,
        bounds::BATTERY_FILTER_MS,
        "ms",
    )?;
    for (key, v) in [
        ("health.battery.cell_warn_v", b.cell_warn_v),
        ("health.battery.cell_limp_v", b.cell_limp_v),
        ("health.battery.cell_stop_v", b.cell_stop_v),
    ] {
        within(key, v, bounds::CELL_V, "V")?;
    }
    within(
        "health.battery.cell_hysteresis_v",
        b.cell_hysteresis_v,
        bounds::CELL_HYSTERESIS_V,
        "V",
    )?;
    ordered(
        ("health.battery.cell_stop_v", b.cell_stop_v),
        ("health.battery.cell_limp_v", b.cell_limp_v),
    )?;
    ordered(
        ("health.battery.cell_limp_v", b.cell_limp_v),
        ("health.battery.cell_warn_v", b.cell_warn_v),
    )?;

    let t = &h.temperature;
    for (key, v) in [
        ("health.temperature.fet_warn_c", t.fet_warn_c),
        ("health.temperature.fet_max_c", t.fet_max_c),
        ("health.temperature.motor_warn_c", t.motor_warn_c),
        ("health.temperature.motor_max_c", t.motor_max_c),
    ] {
        within(key, v, bounds::TEMPERATURE_C, "°C")?;
    }
    ordered(
        ("health.temperature.fet_warn_c", t.fet_warn_c),
        ("health.temperature.fet_max_c", t.fet_max_c),
    )?;
    ordered(
        ("health.temperature.motor_warn_c", t.motor_warn_c),
        ("health.temperature.motor_max_c", t.motor_max_c),
    )?;
    within(
        "health.temperature.derate_floor",
        t.derate_floor,
        bounds::DERATE_FLOOR,
        "",
    )?;
    within(
        "health.temperature.hysteresis_c",
        t.hysteresis_c,
        bounds::TEMPERATURE_HYSTERESIS_C,
        "°C",
    )?;

    let s = &h.stall;
    within(
        "health.stall.torque_tolerance_nm",
        s.torque_tolerance_nm,
        0.01..=motor_torque_max_nm,
        "N·m (at most drives.motor_torque_max_nm)",
    )?;
    within(
        "health.stall.iq_tolerance_a",
        s.iq_tolerance_a,
        bounds::STALL_IQ_A,
        "A",
    )?;
    within(
        "health.stall.relative_tolerance",
        s.relative_tolerance,
        bounds::STALL_RELATIVE,
        "",
    )?;
    within(
        "health.stall.duration_ms",
        s.duration_ms,
        bounds::STALL_MS,
        "ms",
    )?;
    Ok(())
}

/// `low` must be below `high`.
fn ordered(low: (&str, f64), high: (&str, f64)) -> Result<(), ConfigError> {
    if low.1 < high.1 {
        Ok(())
    } else {
        Err(invalid(
            low.0,
            format!("= {} must be below {} = {}", low.1, high.0, high.1),
        ))
    }
}
