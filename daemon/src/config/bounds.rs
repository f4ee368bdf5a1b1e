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
