//! The daemon's checks of its sections: every field against its type's rules and its bound
//! ([`super::bounds`]), the drives' node map and wheels, and the reference profile.

use std::ops::RangeInclusive;
use std::path::Path;

use control::{ControlConfig, Excitation, Profile};
use drivers::{Direction, ImuMounting, NodeMap, OdriveFirmware, WheelDrive};
use settings::daemon::{DrivesConfig, Firmware, ImuConfig, ReferenceConfig, ReferenceKind};
use settings::{ConfigError, DaemonSections};

use super::bounds;

pub(super) fn invalid(key: &str, reason: impl Into<String>) -> ConfigError {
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
pub(super) fn within(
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

/// Every field of the daemon's sections against its type's rules and its bound.
pub(super) fn validate_fields(
    file: &DaemonSections,
    control: &ControlConfig,
) -> Result<(), ConfigError> {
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
    within(
        "ipc.recorder_wait_ms",
        file.ipc.recorder_wait_ms,
        bounds::RECORDER_WAIT_MS,
        "ms",
    )?;
    let c = &file.commands;
    within(
        "commands.velocity_lease_ms",
        c.velocity_lease_ms,
        bounds::VELOCITY_LEASE_MS,
        "ms",
    )?;
    within(
        "commands.accel_limit_m_s2",
        c.accel_limit_m_s2,
        bounds::COMMAND_ACCEL_M_S2,
        "m/s²",
    )?;
    within(
        "commands.yaw_accel_limit_rad_s2",
        c.yaw_accel_limit_rad_s2,
        bounds::COMMAND_YAW_ACCEL_RAD_S2,
        "rad/s²",
    )?;
    super::health::validate(&file.health, d.motor_torque_max_nm)?;
    Ok(())
}

/// The codec's node map: node ids in range, distinct, clear of the IMU's ids, and a firmware
/// the codec speaks.
pub(super) fn node_map(d: &DrivesConfig) -> Result<NodeMap, ConfigError> {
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

pub(super) fn wheel(key: &str, sign: i8, d: &DrivesConfig) -> Result<WheelDrive, ConfigError> {
    let direction = Direction::from_sign(sign)
        .ok_or_else(|| invalid(key, format!("must be 1 or -1 (got {sign})")))?;
    WheelDrive::new(direction, d.gear_ratio)
        .map_err(|e| invalid("drives.gear_ratio", e.to_string()))
}

/// The IMU's mounting from `[imu]`.
pub(super) fn imu_mounting(imu: &ImuConfig) -> Result<ImuMounting, ConfigError> {
    let sign = |key: &str, sign: i8| {
        Direction::from_sign(sign)
            .ok_or_else(|| invalid(key, format!("must be 1 or -1 (got {sign})")))
    };
    Ok(ImuMounting {
        pitch: sign("imu.pitch_sign", imu.pitch_sign)?,
        yaw: sign("imu.yaw_sign", imu.yaw_sign)?,
    })
}

/// The reference profile, with a profile file read and parsed here rather than at arming.
pub(super) fn profile(
    path: &Path,
    r: &ReferenceConfig,
    read: &dyn Fn(&Path) -> Result<String, ConfigError>,
) -> Result<Profile, ConfigError> {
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
            let file = settings::resolve(path, rel);
            let text = read(&file)?;
            let table = settings::parse_profile(&text)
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
        ReferenceKind::Excitation => Profile::Excitation(excitation(r)?),
    })
}

/// The sweeps of `kind = "excitation"`, each figure within its bound and the amplitudes within
/// the reference's speed bounds.
fn excitation(r: &ReferenceConfig) -> Result<Excitation, ConfigError> {
    let e = r.excitation.as_ref().ok_or_else(|| {
        invalid(
            "reference.excitation",
            "is required for kind = \"excitation\"",
        )
    })?;
    let key = |name: &str| format!("reference.excitation.{name}");
    positive_at_most(
        &key("v_amplitude_m_s"),
        e.v_amplitude_m_s,
        r.max_speed_m_s,
        "m/s (reference.max_speed_m_s)",
    )?;
    positive_at_most(
        &key("omega_amplitude_rad_s"),
        e.omega_amplitude_rad_s,
        r.max_yaw_rate_rad_s,
        "rad/s (reference.max_yaw_rate_rad_s)",
    )?;
    positive_at_most(
        &key("accel_limit_m_s2"),
        e.accel_limit_m_s2,
        bounds::EXCITATION_ACCEL_M_S2_MAX,
        "m/s²",
    )?;
    positive_at_most(
        &key("yaw_accel_limit_rad_s2"),
        e.yaw_accel_limit_rad_s2,
        bounds::EXCITATION_YAW_ACCEL_RAD_S2_MAX,
        "rad/s²",
    )?;
    within(&key("f_min_hz"), e.f_min_hz, bounds::EXCITATION_HZ, "Hz")?;
    within(&key("f_max_hz"), e.f_max_hz, bounds::EXCITATION_HZ, "Hz")?;
    within(&key("sweep_s"), e.sweep_s, bounds::EXCITATION_SWEEP_S, "s")?;
    within(
        &key("fade_in_s"),
        e.fade_in_s,
        bounds::EXCITATION_FADE_IN_S,
        "s",
    )?;
    Excitation::new(e.spec()).map_err(|err| invalid("reference.excitation", err.to_string()))
}
