//! `/cmd_vel` → the daemon's velocity command: a pure state machine on injected time, like the
//! daemon's safety machine. Each message is checked (finite, within the daemon's bounds, a fresh
//! stamp); the newest valid one is forwarded at once (new ones at most once a period), and
//! renewed once a period while it holds, so a flood reaches the daemon at `forward_hz` and no
//! faster; when they stop, one zero follows
//! after the timeout, and the daemon's lease stops the robot should the bridge itself stop.

use std::time::{Duration, Instant};

use crate::config::CmdVel;
use crate::msg::{Time, Twist};

/// Why a message was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Refusal {
    /// A NaN or infinite component.
    NotFinite,
    /// |linear.x| or |angular.z| beyond the daemon's bounds.
    OutOfBounds,
    /// A stamp older than `cmd_vel.max_stamp_age_ms` (or zero).
    StaleStamp,
    /// A stamp further ahead than `cmd_vel.max_stamp_future_ms`.
    FutureStamp,
    /// The payload did not decode as the configured type.
    Malformed,
}

impl Refusal {
    pub const ALL: [Refusal; 5] = [
        Refusal::NotFinite,
        Refusal::OutOfBounds,
        Refusal::StaleStamp,
        Refusal::FutureStamp,
        Refusal::Malformed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Refusal::NotFinite => "not finite",
            Refusal::OutOfBounds => "out of bounds",
            Refusal::StaleStamp => "stale stamp",
            Refusal::FutureStamp => "stamp in the future",
            Refusal::Malformed => "malformed",
        }
    }
}

/// The daemon's bounds on (v_r, ω_r), from its configuration; `None` where unknown (the daemon
/// still refuses what is beyond its own).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Bounds {
    pub max_speed: Option<f64>,
    pub max_yaw_rate: Option<f64>,
}

/// What to send the daemon now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Forward {
    /// The newest valid message's (linear.x, angular.z).
    Velocity { v: f64, omega: f64 },
    /// Messages stopped for `cmd_vel.timeout_ms`: a zero, once.
    TimedOut,
}

/// Counts since the start, per outcome.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounts {
    pub received: u64,
    pub accepted: u64,
    pub refused: [u64; 5],
    pub forwarded: u64,
    pub timeouts: u64,
}

impl GateCounts {
    pub fn refused(&self, why: Refusal) -> u64 {
        self.refused[why as usize]
    }
}

#[derive(Debug)]
pub struct Gate {
    timeout: Duration,
    period: Duration,
    max_age_ns: i128,
    max_future_ns: i128,
    bounds: Bounds,
    /// The newest valid (v, ω) and when it was received.
    latest: Option<(f64, f64, Instant)>,
    next_forward: Option<Instant>,
    /// When a message not sent before last went out (renewals are not counted).
    last_new: Option<Instant>,
    /// `latest` has not gone out yet.
    unsent: bool,
    counts: GateCounts,
}

impl Gate {
    pub fn new(config: &CmdVel, bounds: Bounds) -> Self {
        Self {
            timeout: config.timeout(),
            period: config.forward_period(),
            max_age_ns: (config.max_stamp_age_ms * 1e6) as i128,
            max_future_ns: (config.max_stamp_future_ms * 1e6) as i128,
            bounds,
            latest: None,
            next_forward: None,
            last_new: None,
            unsent: false,
            counts: GateCounts::default(),
        }
    }

    pub fn counts(&self) -> GateCounts {
        self.counts
    }

    pub fn set_bounds(&mut self, bounds: Bounds) {
        self.bounds = bounds;
    }

    /// A message that could not be decoded.
    pub fn malformed(&mut self) -> Refusal {
        self.counts.received += 1;
        self.refuse(Refusal::Malformed)
    }

    fn refuse(&mut self, why: Refusal) -> Refusal {
        self.counts.refused[why as usize] += 1;
        why
    }

    /// One message, received at `now` (monotonic) when the real-time clock read `real_now`;
    /// `stamp` for TwistStamped.
    pub fn offer(
        &mut self,
        twist: &Twist,
        stamp: Option<Time>,
        now: Instant,
        real_now: Time,
    ) -> Result<(), Refusal> {
        self.counts.received += 1;
        let all = [
            twist.linear.x,
            twist.linear.y,
            twist.linear.z,
            twist.angular.x,
            twist.angular.y,
            twist.angular.z,
        ];
        if all.iter().any(|c| !c.is_finite()) {
            return Err(self.refuse(Refusal::NotFinite));
        }
        let (v, omega) = (twist.linear.x, twist.angular.z);
        let beyond = |x: f64, bound: Option<f64>| bound.is_some_and(|b| x.abs() > b);
        if beyond(v, self.bounds.max_speed) || beyond(omega, self.bounds.max_yaw_rate) {
            return Err(self.refuse(Refusal::OutOfBounds));
        }
        if let Some(stamp) = stamp {
            let age = real_now.ns() - stamp.ns();
            if stamp == Time::default() || age > self.max_age_ns {
                return Err(self.refuse(Refusal::StaleStamp));
            }
            if -age > self.max_future_ns {
                return Err(self.refuse(Refusal::FutureStamp));
            }
        }
        self.counts.accepted += 1;
        // A new message goes out now, unless a new one went out less than a period ago: then
        // at that period's end (the newest by then). Renewals of a held one do not delay it.
        self.next_forward = Some(match self.last_new {
            Some(t) if t + self.period > now => t + self.period,
            _ => now,
        });
        self.latest = Some((v, omega, now));
        self.unsent = true;
        Ok(())
    }

    /// What to send the daemon at `now`, if anything.
    pub fn due(&mut self, now: Instant) -> Option<Forward> {
        let (v, omega, received) = self.latest?;
        if now.saturating_duration_since(received) > self.timeout {
            self.latest = None;
            self.next_forward = None;
            self.counts.timeouts += 1;
            return Some(Forward::TimedOut);
        }
        if now < self.next_forward.unwrap_or(now) {
            return None;
        }
        // The schedule does not catch up after a stall: one command, then a period.
        if std::mem::take(&mut self.unsent) {
            self.last_new = Some(now);
        }
        self.next_forward = Some(now + self.period);
        self.counts.forwarded += 1;
        Some(Forward::Velocity { v, omega })
    }

    /// When [`Gate::due`] next has something to say (for the caller's sleep).
    pub fn next_deadline(&self) -> Option<Instant> {
        let (_, _, received) = self.latest?;
        let timeout = received + self.timeout + Duration::from_micros(1);
        Some(self.next_forward.map_or(timeout, |n| n.min(timeout)))
    }
}

#[cfg(test)]
mod tests;
