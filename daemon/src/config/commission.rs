//! The checks of the optional `[commission]` section: every field within its bound
//! ([`super::bounds`]), the pulse inside the torque the daemon may ask for, the stand's pitch
//! far enough from upright that a flipped IMU shows.

use control::ControlConfig;
use settings::daemon::CommissionConfig;
use settings::ConfigError;

use super::bounds;
use super::checks::{invalid, within};

/// Every field of `[commission]`.
pub(super) fn validate(c: &CommissionConfig, control: &ControlConfig) -> Result<(), ConfigError> {
    within(
        "commission.observe_ms",
        c.observe_ms,
        bounds::COMMISSION_OBSERVE_MS,
        "ms",
    )?;
    within(
        "commission.imu_rate_hz",
        c.imu_rate_hz,
        bounds::COMMISSION_IMU_RATE_HZ,
        "Hz",
    )?;
    within(
        "commission.imu_rate_tolerance",
        c.imu_rate_tolerance,
        bounds::COMMISSION_IMU_RATE_TOLERANCE,
        "",
    )?;
    within(
        "commission.stand_pitch_rad",
        c.stand_pitch_rad,
        bounds::COMMISSION_STAND_PITCH_RAD,
        "rad",
    )?;
    within(
        "commission.stand_pitch_tolerance_rad",
        c.stand_pitch_tolerance_rad,
        bounds::COMMISSION_STAND_PITCH_TOLERANCE_RAD,
        "rad",
    )?;
    if c.stand_pitch_rad.abs() <= c.stand_pitch_tolerance_rad {
        return Err(invalid(
            "commission.stand_pitch_rad",
            format!(
                "|{}| must exceed commission.stand_pitch_tolerance_rad = {}: on a stand that \
                 holds the body upright a flipped IMU reads the same (lean it on the stand)",
                c.stand_pitch_rad, c.stand_pitch_tolerance_rad
            ),
        ));
    }
    within(
        "commission.rest_rate_tolerance_rad_s",
        c.rest_rate_tolerance_rad_s,
        bounds::COMMISSION_REST_RATE_RAD_S,
        "rad/s",
    )?;
    within(
        "commission.hand_timeout_s",
        c.hand_timeout_s,
        bounds::COMMISSION_HAND_TIMEOUT_S,
        "s",
    )?;
    within(
        "commission.hand_min_rad",
        c.hand_min_rad,
        bounds::COMMISSION_HAND_MIN_RAD,
        "rad",
    )?;
    let torque_max = bounds::COMMISSION_PULSE_TORQUE_NM_MAX.min(control.limits.torque_per_wheel_nm);
    if !c.pulse_torque_nm.is_finite() || c.pulse_torque_nm <= 0.0 || c.pulse_torque_nm > torque_max
    {
        return Err(invalid(
            "commission.pulse_torque_nm",
            format!(
                "must be > 0 and at most {torque_max} N·m (at most {} N·m and at most \
                 limits.torque_per_wheel_nm; got {}; docs/daemon.md, Bounds)",
                bounds::COMMISSION_PULSE_TORQUE_NM_MAX,
                c.pulse_torque_nm
            ),
        ));
    }
    within(
        "commission.pulse_ms",
        c.pulse_ms,
        bounds::COMMISSION_PULSE_MS,
        "ms",
    )?;
    let period_ms = 1e3 / control.rate_hz;
    if c.pulse_ms < bounds::COMMISSION_PULSE_PERIODS_MIN * period_ms {
        return Err(invalid(
            "commission.pulse_ms",
            format!(
                "= {} must span at least {} control periods ({} ms at rate_hz = {})",
                c.pulse_ms,
                bounds::COMMISSION_PULSE_PERIODS_MIN,
                bounds::COMMISSION_PULSE_PERIODS_MIN * period_ms,
                control.rate_hz
            ),
        ));
    }
    within(
        "commission.pulse_speed_limit_rad_s",
        c.pulse_speed_limit_rad_s,
        bounds::COMMISSION_PULSE_SPEED_RAD_S,
        "rad/s",
    )?;
    within(
        "commission.jr_tolerance",
        c.jr_tolerance,
        bounds::COMMISSION_JR_TOLERANCE,
        "",
    )?;
    Ok(())
}
