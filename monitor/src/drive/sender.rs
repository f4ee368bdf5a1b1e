//! The command stream's logic, on injected time: the commanded velocity ramps toward the target
//! within the acceleration limits, one command per send period while it is not zero, then one
//! zero, then nothing (at rest the daemon's lease needs no renewal).

use std::time::{Duration, Instant};

use super::{Limits, Twist};

/// The send period: 20 Hz, well inside the daemon's shortest lease (100 ms allows one lost
/// command, the shipped 500 ms nine).
pub const SEND_PERIOD: Duration = Duration::from_millis(50);

/// One step of the ramp: each component moves toward `to` by at most its acceleration limit
/// times `dt`, landing on it exactly when it is that close (give or take the rounding of the
/// steps before, so that a ramp down ends on zero, not on 1e-17).
pub fn ramp(from: Twist, to: Twist, limits: &Limits, dt: Duration) -> Twist {
    let step = |x: f64, target: f64, rate: f64| {
        let max = rate * dt.as_secs_f64();
        if (target - x).abs() <= max * (1.0 + 1e-9) {
            target
        } else {
            x + max.copysign(target - x)
        }
    };
    Twist {
        v: step(from.v, to.v, limits.accel),
        omega: step(from.omega, to.omega, limits.yaw_accel),
    }
}

/// The rate-limited, ramped command stream.
#[derive(Debug, Clone)]
pub struct Sender {
    limits: Limits,
    period: Duration,
    commanded: Twist,
    /// A non-zero command went out and its closing zero has not.
    streaming: bool,
    last_sent: Option<Instant>,
    last_step: Option<Instant>,
}

impl Sender {
    pub fn new(limits: Limits, period: Duration) -> Self {
        Self {
            limits,
            period,
            commanded: Twist::ZERO,
            streaming: false,
            last_sent: None,
            last_step: None,
        }
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The velocity last commanded (or about to be: after [`Sender::cut`], zero).
    pub fn commanded(&self) -> Twist {
        self.commanded
    }

    /// True while commands go out: moving, or the closing zero still to send.
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// When the next command may go out: one period after the last.
    pub fn next_due(&self) -> Option<Instant> {
        self.last_sent.map(|t| t + self.period)
    }

    fn due(&self, now: Instant) -> bool {
        self.next_due().is_none_or(|t| now >= t)
    }

    /// A send period's work at `now` toward `target`: the command to send now, if any. Not due
    /// yet (less than a period since the last command): nothing, the ramp waits. From rest the
    /// first command goes out at once, one period's step from zero.
    pub fn tick(&mut self, now: Instant, target: Twist) -> Option<Twist> {
        if !self.due(now) {
            return None;
        }
        let target = target.clamped(&self.limits);
        // A late tick (a stalled machine) ramps no further than two periods' worth.
        let dt = match self.last_step {
            Some(t) if self.streaming => now.saturating_duration_since(t).min(2 * self.period),
            _ => self.period,
        };
        self.last_step = Some(now);
        self.commanded = ramp(self.commanded, target, &self.limits, dt);
        if !self.commanded.is_zero() {
            self.streaming = true;
        } else if self.streaming {
            self.streaming = false;
        } else {
            return None;
        }
        self.last_sent = Some(now);
        Some(self.commanded)
    }

    /// Zero from now on without a ramp (the gamepad's enable released, a refused command): the
    /// next due tick sends the zero.
    pub fn cut(&mut self) {
        self.commanded = Twist::ZERO;
    }

    /// A zero that did not get through (the daemon busy): zero, sent again at the next due
    /// tick.
    pub fn zero_again(&mut self) {
        self.commanded = Twist::ZERO;
        self.streaming = true;
    }

    /// Stop at once (the stop key): zero, to be sent now whatever the rate; the stream ends.
    pub fn stop_now(&mut self, now: Instant) -> Twist {
        self.commanded = Twist::ZERO;
        self.streaming = false;
        self.last_sent = Some(now);
        Twist::ZERO
    }
}
