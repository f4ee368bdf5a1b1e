//! Periodic wake-ups on a fixed grid of absolute deadlines.

use thiserror::Error;

use crate::clock::Clock;

/// Why a [`PeriodicTimer`] cannot be made.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum TimerError {
    #[error("the timer period must be at least 1 ns")]
    InvalidPeriod,
}

/// One wake-up of a [`PeriodicTimer`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Index of `deadline_ns` on the timer's grid: the first deadline is 0, and skipped
    /// deadlines advance it, so `seq` grows by `missed + 1` from one tick to the next.
    pub seq: u64,
    /// The absolute deadline this tick serves.
    pub deadline_ns: u64,
    /// When the timer returned.
    pub woke_ns: u64,
    /// `woke_ns - deadline_ns`.
    pub latency_ns: u64,
    /// Deadlines skipped just before this one because the loop was a whole period or more late.
    pub missed: u64,
}

/// Periodic wake-ups on a fixed grid of absolute deadlines `first + k * period`.
///
/// A tick that is late by less than one period runs at once. When a deadline has been passed by
/// one period or more, every deadline up to now is skipped and counted in `missed`, and the
/// timer sleeps until the first deadline after now: a stall never causes a burst of catch-up
/// cycles, and the grid keeps its phase.
#[derive(Debug, Clone)]
pub struct PeriodicTimer<C: Clock> {
    clock: C,
    period_ns: u64,
    next_deadline_ns: u64,
    next_seq: u64,
    missed_total: u64,
}

impl<C: Clock> PeriodicTimer<C> {
    /// A timer whose first deadline is one period from now.
    pub fn new(period_ns: u64, clock: C) -> Result<Self, TimerError> {
        let first = clock.now().saturating_add(period_ns);
        Self::starting_at(period_ns, first, clock)
    }

    /// A timer whose first deadline is `first_deadline_ns`.
    pub fn starting_at(
        period_ns: u64,
        first_deadline_ns: u64,
        clock: C,
    ) -> Result<Self, TimerError> {
        if period_ns == 0 {
            return Err(TimerError::InvalidPeriod);
        }
        Ok(Self {
            clock,
            period_ns,
            next_deadline_ns: first_deadline_ns,
            next_seq: 0,
            missed_total: 0,
        })
    }

    /// Sleep until the next deadline (see the type's documentation for late deadlines).
    /// Allocates nothing: it runs once per control cycle.
    pub fn wait_next(&mut self) -> Tick {
        let period = self.period_ns;
        let now = self.clock.now();
        let mut deadline = self.next_deadline_ns;
        let mut missed = 0;
        if now >= deadline.saturating_add(period) {
            // Deadlines deadline, deadline + p, ..., deadline + (missed - 1) p are all <= now.
            missed = (now - deadline) / period + 1;
            deadline = deadline.saturating_add(missed.saturating_mul(period));
        }
        let woke_ns = if now < deadline {
            self.clock.sleep_until(deadline);
            self.clock.now()
        } else {
            now
        };
        let seq = self.next_seq + missed;
        self.next_seq = seq + 1;
        self.next_deadline_ns = deadline.saturating_add(period);
        self.missed_total += missed;
        Tick {
            seq,
            deadline_ns: deadline,
            woke_ns,
            latency_ns: woke_ns.saturating_sub(deadline),
            missed,
        }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline the next `wait_next` aims at (before any skipping).
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_deadline_ns
    }

    /// Deadlines skipped since the timer was created.
    pub fn missed_total(&self) -> u64 {
        self.missed_total
    }

    pub fn clock(&self) -> &C {
        &self.clock
    }
}
