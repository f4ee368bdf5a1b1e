//! Bounds on what a configuration may ask for, each with its reason in docs/daemon.md
//! ("Bounds"). They hold whatever the file says: no value outside them is ever run.

use std::ops::RangeInclusive;

/// Control rate, Hz: at least 50 (the pitch dynamics' time constant √(L/g) is about 0.1 s
/// and wants a handful of samples in it), at most 10 kHz (a 100 µs period is what the timer
/// and the cycle's compute time leave room for); the bus load check comes on top.
pub const RATE_HZ: RangeInclusive<f64> = 50.0..=10_000.0;
/// Longest a sensor may be silent before the robot stops, ms: the fault comes within this
/// plus two periods, while a robot leaning at a few degrees can still be caught.
pub const SENSOR_STALE_MS_MAX: f64 = 100.0;
/// Longest a drive's heartbeat may be silent, ms (ODrive sends one every 100 ms by default).
pub const HEARTBEAT_TIMEOUT_MS_MAX: f64 = 500.0;
/// How long the drives may take to reach closed-loop control after an arm command, ms: at
/// least two of ODrive's default 100 ms heartbeats after the arm's Clear_Errors has settled
/// (a shorter timeout could never arm), at most 10 s.
pub const ARMING_TIMEOUT_MS: RangeInclusive<f64> = 200.0..=10_000.0;
/// Largest motor torque a drive may be said to deliver, N·m: above any motor an
/// ODrive-class drive runs.
pub const MOTOR_TORQUE_MAX_NM: f64 = 100.0;
/// Largest gear ratio, motor turns per wheel turn.
pub const GEAR_RATIO_MAX: f32 = 100.0;
/// CAN bit rates: classic CAN runs at most 1 Mbit/s.
pub const BITRATE: RangeInclusive<u32> = 10_000..=1_000_000;
/// Fastest reference, configured or commanded, m/s.
pub const MAX_SPEED_M_S: f64 = 3.0;
/// Fastest reference yaw rate, rad/s.
pub const MAX_YAW_RATE_RAD_S: f64 = 6.0;
/// An excitation's peak v̇_r, m/s²: the robot leans about atan(a/g) to follow it (2 m/s²: 12°).
pub const EXCITATION_ACCEL_M_S2_MAX: f64 = 2.0;
/// …and its peak ω̇_r, rad/s².
pub const EXCITATION_YAW_ACCEL_RAD_S2_MAX: f64 = 10.0;
/// The band an excitation may sweep, Hz: above 10 Hz the sweep reaches the loop's own dynamics.
pub const EXCITATION_HZ: RangeInclusive<f64> = 0.01..=10.0;
/// One sweep, s.
pub const EXCITATION_SWEEP_S: RangeInclusive<f64> = 1.0..=600.0;
/// Fade-in, s.
pub const EXCITATION_FADE_IN_S: RangeInclusive<f64> = 0.0..=60.0;
/// `commands.velocity_lease_ms`: at least 100 ms (five renewals of a 20 Hz teleop stream may
/// be lost before the robot stops), at most 2 s (an operator who is gone is noticed before the
/// robot has gone far: 2 s at the fastest reference is 6 m, at the shipped 0.5 m/s 1 m).
pub const VELOCITY_LEASE_MS: RangeInclusive<f64> = 100.0..=2000.0;
/// `commands.accel_limit_m_s2`: the robot leans about atan(a/g) to follow it (2 m/s²: 12°).
pub const COMMAND_ACCEL_M_S2: RangeInclusive<f64> = 0.05..=2.0;
/// `commands.yaw_accel_limit_rad_s2`.
pub const COMMAND_YAW_ACCEL_RAD_S2: RangeInclusive<f64> = 0.1..=10.0;
/// Loop statistics interval, ms.
pub const STATS_INTERVAL_MS: RangeInclusive<f64> = 10.0..=10_000.0;
/// `ipc.recorder_wait_ms`: the daemon reports ready only after it, so it stays well inside
/// systemd's start timeout.
pub const RECORDER_WAIT_MS: RangeInclusive<f64> = 0.0..=10_000.0;

/// The longest period any accepted configuration has, ms.
pub const PERIOD_MS_MAX: f64 = 1e3 / *RATE_HZ.start();
/// What follows for every accepted configuration: from a sensor's last frame to zero torque
/// takes at most the staleness limit and two periods…
pub const SENSOR_SILENCE_TO_ZERO_TORQUE_MS_MAX: f64 = SENSOR_STALE_MS_MAX + 2.0 * PERIOD_MS_MAX;
/// …and from a drive's last heartbeat, the heartbeat timeout and two periods.
pub const DRIVE_SILENCE_TO_ZERO_TORQUE_MS_MAX: f64 = HEARTBEAT_TIMEOUT_MS_MAX + 2.0 * PERIOD_MS_MAX;

/// `health.telemetry_period_ms`: a threshold crossing is acted on within one of these and a
/// control period, so at most 200 ms (a battery sags and a motor heats over seconds); at least
/// 10 ms (8 telemetry frames per period from two drives stay a few % of a 1 Mbit/s bus).
pub const TELEMETRY_PERIOD_MS: RangeInclusive<f64> = 10.0..=200.0;
/// `health.publish_interval_ms`.
pub const HEALTH_PUBLISH_MS: RangeInclusive<f64> = 10.0..=1000.0;
/// Reference deceleration when tracking stops, m/s² (rad/s² for the yaw rate): slow enough to
/// keep balancing, fast enough to stop a 3 m/s reference within 30 s.
pub const STOP_DECEL: RangeInclusive<f64> = 0.1..=5.0;
/// `health.stop_timeout_ms`: a controlled stop idles the drives within this.
pub const STOP_TIMEOUT_MS: RangeInclusive<f64> = 500.0..=30_000.0;
/// Li-ion cells in series: 1 to 24 (a 100 V bus).
pub const CELLS: RangeInclusive<u32> = 1..=24;
/// Per-cell voltage thresholds, V: the range a Li-ion cell is used in.
pub const CELL_V: RangeInclusive<f64> = 2.5..=4.3;
/// `health.battery.cell_hysteresis_v`.
pub const CELL_HYSTERESIS_V: RangeInclusive<f64> = 0.01..=0.5;
/// Pack internal resistance, Ω.
pub const INTERNAL_RESISTANCE_OHM: RangeInclusive<f64> = 0.0..=2.0;
/// `health.battery.filter_ms`: long enough to ride out a torque peak's sag, short enough that
/// a filtered crossing lags the real one by well under a second.
pub const BATTERY_FILTER_MS: RangeInclusive<f64> = 10.0..=2000.0;
/// Temperature thresholds, °C.
pub const TEMPERATURE_C: RangeInclusive<f64> = 0.0..=150.0;
/// `health.temperature.derate_floor`: a floor near zero would be idling by another name, and a
/// balancer that cannot hold itself up falls.
pub const DERATE_FLOOR: RangeInclusive<f64> = 0.25..=1.0;
/// `health.temperature.hysteresis_c`.
pub const TEMPERATURE_HYSTERESIS_C: RangeInclusive<f64> = 1.0..=30.0;
/// `health.stall.duration_ms`: at least a few telemetry messages, at most a second of a motor
/// that does not push.
pub const STALL_MS: RangeInclusive<f64> = 20.0..=1000.0;
/// `health.stall.relative_tolerance`.
pub const STALL_RELATIVE: RangeInclusive<f64> = 0.0..=1.0;
/// `health.stall.iq_tolerance_a`.
pub const STALL_IQ_A: RangeInclusive<f64> = 0.1..=100.0;

/// `commission.observe_ms`: at least the 500 ms in which a controller that holds drives armed
/// is always heard (`safety::FOREIGN_QUIET_NS`), at most 10 s.
pub const COMMISSION_OBSERVE_MS: RangeInclusive<f64> = 500.0..=10_000.0;
/// `commission.imu_rate_hz`.
pub const COMMISSION_IMU_RATE_HZ: RangeInclusive<f64> = 1.0..=10_000.0;
/// `commission.imu_rate_tolerance`: a relative deviation.
pub const COMMISSION_IMU_RATE_TOLERANCE: RangeInclusive<f64> = 0.01..=0.5;
/// `commission.stand_pitch_rad`: a stand holds the body well short of the floor.
pub const COMMISSION_STAND_PITCH_RAD: RangeInclusive<f64> = -1.0..=1.0;
/// `commission.stand_pitch_tolerance_rad`.
pub const COMMISSION_STAND_PITCH_TOLERANCE_RAD: RangeInclusive<f64> = 0.001..=0.3;
/// `commission.rest_rate_tolerance_rad_s`.
pub const COMMISSION_REST_RATE_RAD_S: RangeInclusive<f64> = 0.001..=0.5;
/// `commission.hand_timeout_s`.
pub const COMMISSION_HAND_TIMEOUT_S: RangeInclusive<f64> = 1.0..=120.0;
/// `commission.hand_min_rad`: more than a drive's encoder noise, less than a turn.
pub const COMMISSION_HAND_MIN_RAD: RangeInclusive<f64> = 0.05..=6.0;
/// `commission.pulse_torque_nm`: a pulse on a free wheel needs little; at most 1 N·m (and
/// at most `limits.torque_per_wheel_nm`), so a mistake cannot hurt a hand near the wheel.
pub const COMMISSION_PULSE_TORQUE_NM_MAX: f64 = 1.0;
/// `commission.pulse_ms`: at most a second of torque.
pub const COMMISSION_PULSE_MS: RangeInclusive<f64> = 20.0..=1000.0;
/// Control periods a pulse spans at least: the initial acceleration is fitted to its samples.
pub const COMMISSION_PULSE_PERIODS_MIN: f64 = 10.0;
/// `commission.pulse_speed_limit_rad_s`: the pulse ends before a free wheel spins fast.
pub const COMMISSION_PULSE_SPEED_RAD_S: RangeInclusive<f64> = 0.5..=20.0;
/// `commission.jr_tolerance`: a factor, at least 1.1 (measurement and friction), at most 10.
pub const COMMISSION_JR_TOLERANCE: RangeInclusive<f64> = 1.1..=10.0;
