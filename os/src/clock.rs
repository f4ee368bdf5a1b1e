//! CLOCK_MONOTONIC in nanoseconds, and sleeping until an absolute time on it.
//!
//! Every process of the system stamps its samples on this clock, so that a daemon's, a
//! simulator's and a monitor's times compare directly.

use std::sync::atomic::{AtomicU64, Ordering::SeqCst};
use std::sync::Arc;

use nix::sys::time::TimeSpec;
use nix::time::{clock_nanosleep, ClockId, ClockNanosleepFlags};

/// CLOCK_MONOTONIC now, in nanoseconds.
pub fn monotonic_ns() -> u64 {
    // CLOCK_MONOTONIC always exists on Linux: the call cannot fail.
    ClockId::CLOCK_MONOTONIC.now().map_or(0, |ts| {
        (ts.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(ts.tv_nsec() as u64)
    })
}

/// Returns no earlier than `deadline_ns` on CLOCK_MONOTONIC (`clock_nanosleep(TIMER_ABSTIME)`).
/// A signal does not end the sleep early: an absolute deadline makes resuming exact.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = TimeSpec::new(
        (deadline_ns / 1_000_000_000) as libc::time_t,
        (deadline_ns % 1_000_000_000) as libc::c_long,
    );
    while let Err(nix::errno::Errno::EINTR) = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &ts,
    ) {}
}

/// A monotonic clock in nanoseconds that can also sleep until an absolute time on itself, so
/// that whatever a timer drives can run on the real clock or on a [`FakeClock`].
pub trait Clock {
    /// Now, in nanoseconds of this clock (CLOCK_MONOTONIC for the real one).
    fn now(&self) -> u64;
    /// Return no earlier than `deadline_ns` on this clock.
    fn sleep_until(&self, deadline_ns: u64);
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> u64 {
        (**self).now()
    }
    fn sleep_until(&self, deadline_ns: u64) {
        (**self).sleep_until(deadline_ns)
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now(&self) -> u64 {
        (**self).now()
    }
    fn sleep_until(&self, deadline_ns: u64) {
        (**self).sleep_until(deadline_ns)
    }
}

/// CLOCK_MONOTONIC, sleeping with `clock_nanosleep(TIMER_ABSTIME)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&self) -> u64 {
        monotonic_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        sleep_until_ns(deadline_ns)
    }
}

/// A clock whose time moves only when told to, for deterministic tests of anything driven by a
/// [`PeriodicTimer`](crate::timer::PeriodicTimer). Sleeping jumps to the deadline and then adds
/// the configured wake-up latency. Thread-safe, so a test can move time while another thread
/// runs a loop.
#[derive(Debug, Default)]
pub struct FakeClock {
    now: AtomicU64,
    wake_latency: AtomicU64,
    sleeps: AtomicU64,
}

impl FakeClock {
    pub fn new(start_ns: u64) -> Self {
        let clock = Self::default();
        clock.set(start_ns);
        clock
    }
    pub fn set(&self, ns: u64) {
        self.now.store(ns, SeqCst);
    }
    /// Move time forward, e.g. by the compute time of a simulated cycle.
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, SeqCst);
    }
    /// Latency added to every later wake-up.
    pub fn set_wake_latency(&self, ns: u64) {
        self.wake_latency.store(ns, SeqCst);
    }
    /// How many times `sleep_until` was called.
    pub fn sleeps(&self) -> u64 {
        self.sleeps.load(SeqCst)
    }
}

impl Clock for FakeClock {
    fn now(&self) -> u64 {
        self.now.load(SeqCst)
    }
    fn sleep_until(&self, deadline_ns: u64) {
        self.sleeps.fetch_add(1, SeqCst);
        let latency = self.wake_latency.load(SeqCst);
        self.now.fetch_max(deadline_ns, SeqCst);
        self.now.fetch_add(latency, SeqCst);
    }
}
