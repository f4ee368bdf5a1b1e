//! The systemd part of the daemon: READY=1 once the control thread runs, WATCHDOG=1 only while
//! the loop makes progress (so that systemd restarts a stuck loop), STOPPING=1 at shutdown.
//! Outside systemd every notification is a no-op.

use std::time::{Duration, Instant};

use sd_notify::NotifyState;

/// How often the watchdog is fed at most.
const WATCHDOG_EVERY: Duration = Duration::from_millis(500);

/// The notifier, from READY=1 to STOPPING=1.
pub struct Watchdog {
    last_fed: Instant,
    last_cycles: u64,
}

impl Watchdog {
    /// Tells systemd the daemon is ready: called only after the control thread reported that it
    /// runs.
    pub fn start() -> Self {
        let _ = sd_notify::notify(&[NotifyState::Ready]);
        Self {
            last_fed: Instant::now(),
            last_cycles: 0,
        }
    }

    /// Feeds the watchdog if it is due and the loop has run cycles since it was last fed.
    pub fn tick(&mut self, cycles: u64) {
        if self.last_fed.elapsed() >= WATCHDOG_EVERY && cycles > self.last_cycles {
            self.last_fed = Instant::now();
            self.last_cycles = cycles;
            let _ = sd_notify::notify(&[NotifyState::Watchdog]);
        }
    }

    /// Tells systemd the daemon is stopping.
    pub fn stop(self) {
        let _ = sd_notify::notify(&[NotifyState::Stopping]);
    }
}
