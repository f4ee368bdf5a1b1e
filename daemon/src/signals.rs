//! The signal part of the daemon: SIGTERM and SIGINT only raise a flag. The control thread reads
//! it every period and turns it into the stop request that idles the drives, so that no signal
//! handler ever touches the bus or the loop's state.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use thiserror::Error;

/// Why the handlers could not be installed.
#[derive(Debug, Error)]
#[error("installing signal handlers")]
pub struct SignalError(#[source] std::io::Error);

/// SIGTERM and SIGINT, as one "stop requested" flag.
pub struct StopSignals {
    flag: Arc<AtomicBool>,
}

impl StopSignals {
    /// Installs the handlers. They stay installed until the process exits: a second signal
    /// during shutdown only raises the flag again.
    pub fn install() -> Result<Self, SignalError> {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(signal, Arc::clone(&flag)).map_err(SignalError)?;
        }
        Ok(Self { flag })
    }

    /// The flag itself, for the control thread to poll.
    pub fn flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.flag)
    }

    /// Whether a stop signal has arrived.
    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }
}
