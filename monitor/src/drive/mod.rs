//! `balanced-monitor drive`: teleoperation of a running daemon from the keyboard or a gamepad
//! (docs/teleop.md).
//!
//! The operator's input becomes a target velocity ([`keyboard`], [`gamepad`]); the [`sender`]
//! ramps the commanded velocity toward it within the acceleration limits and sends it as
//! `SetVelocity` at a fixed rate, only while the operator asks for motion, then one zero and
//! nothing more. The daemon's velocity lease stops the robot should this program die without
//! saying so; every other way out sends a zero first ([`run`]).

pub mod bounds;
pub mod client;
pub mod gamepad;
pub mod keyboard;
pub mod options;
pub mod run;
pub mod sender;
pub mod terminal;
pub mod ui;

/// A velocity set-point: forward speed `v` (m/s) and yaw rate `omega` (rad/s, positive
/// counter-clockwise seen from above, i.e. turning left).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Twist {
    pub v: f64,
    pub omega: f64,
}

impl Twist {
    pub const ZERO: Twist = Twist { v: 0.0, omega: 0.0 };

    pub fn new(v: f64, omega: f64) -> Self {
        Self { v, omega }
    }

    /// Exactly zero: the ramp lands on zero exactly, so this is no float comparison by luck.
    pub fn is_zero(&self) -> bool {
        self.v == 0.0 && self.omega == 0.0
    }

    /// Within ±`limits`' maxima; a non-finite component becomes 0.
    pub fn clamped(self, limits: &Limits) -> Twist {
        let clamp = |x: f64, max: f64| {
            if x.is_finite() {
                x.clamp(-max, max)
            } else {
                0.0
            }
        };
        Twist {
            v: clamp(self.v, limits.max_speed),
            omega: clamp(self.omega, limits.max_yaw_rate),
        }
    }
}

/// What the operator may command: the largest speed and yaw rate, and how fast the commanded
/// values may change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// m/s
    pub max_speed: f64,
    /// rad/s
    pub max_yaw_rate: f64,
    /// m/s²
    pub accel: f64,
    /// rad/s²
    pub yaw_accel: f64,
}

impl Limits {
    /// These limits, none above the daemon's `bounds` where it says what they are.
    pub fn within(self, bounds: &bounds::DaemonBounds) -> Limits {
        let min = |ours: f64, theirs: Option<f64>| theirs.map_or(ours, |t| ours.min(t));
        Limits {
            max_speed: min(self.max_speed, bounds.max_speed),
            max_yaw_rate: min(self.max_yaw_rate, bounds.max_yaw_rate),
            accel: min(self.accel, bounds.accel),
            yaw_accel: min(self.yaw_accel, bounds.yaw_accel),
        }
    }
}
