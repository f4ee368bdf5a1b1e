//! The `[commission]` section: what `balanced commission` expects of a robot on its stand,
//! wheels free, before its first balance (docs/daemon.md, "Commissioning"). Optional in the
//! file: `run` and `check-config` never need it, `commission` refuses to start without it.
//! Bounds and cross-checks are the daemon's (`daemon::config`).

use serde::Deserialize;

/// The whole section. Every key is required.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommissionConfig {
    /// How long the tool listens before it drives anything, ms: heartbeats, Get_Version's
    /// answer, the IMU's frame rate and its figures at rest are measured over this window, and
    /// another controller commanding the drives is heard in it.
    pub observe_ms: f64,
    /// The rate the IMU sends each of its frames (0x100 pitch, 0x101 yaw) at, Hz.
    pub imu_rate_hz: f64,
    /// Allowed relative deviation of the measured IMU frame rates from `imu_rate_hz`
    /// (0.2: ±20 %).
    pub imu_rate_tolerance: f64,
    /// The pitch the stand holds the body at, rad, as the model counts it (positive leaning
    /// forward). Its magnitude must exceed the tolerance, so that a flipped IMU shows.
    pub stand_pitch_rad: f64,
    /// Allowed |measured mean pitch − `stand_pitch_rad`|, rad.
    pub stand_pitch_tolerance_rad: f64,
    /// Allowed |mean| of the pitch rate and of the yaw rate at rest (their bias), rad/s.
    pub rest_rate_tolerance_rad_s: f64,
    /// How long the operator has to turn a wheel by hand once asked, s.
    pub hand_timeout_s: f64,
    /// The wheel angle a hand's turn must exceed to count, rad at the wheel.
    pub hand_min_rad: f64,
    /// The torque of the pulse that drives each wheel, N·m at the wheel.
    pub pulse_torque_nm: f64,
    /// The longest the pulse lasts, ms.
    pub pulse_ms: f64,
    /// The pulse ends early once the wheel turns this fast, rad/s at the wheel.
    pub pulse_speed_limit_rad_s: f64,
    /// The measured initial wheel acceleration must be within [1/x, x] times
    /// pulse_torque_nm / robot.jr (2: a factor of two either way).
    pub jr_tolerance: f64,
}
