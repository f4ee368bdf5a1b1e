//! The signal part of the daemon: SIGTERM and SIGINT (and, for `balanced commission`, SIGHUP
//! and SIGQUIT) only raise a flag. The control thread reads
//! it every period and turns it into the stop request that idles the drives, so that no signal
//! handler ever touches the bus or the loop's state.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use thiserror::Error;

/// Why the handlers could not be installed.
#[derive(Debug, Error)]
#[error("installing signal handlers")]
pub struct SignalError(#[source] std::io::Error);

/// What stops `balanced run`: SIGTERM and SIGINT.
pub const RUN_SIGNALS: [i32; 2] = [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT];

/// What stops the interactive `balanced commission`: also SIGHUP (the operator's ssh link
/// dropped) and SIGQUIT (Ctrl-\), whose default actions would end the process with the
/// drives armed.
pub const INTERACTIVE_SIGNALS: [i32; 4] = [
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGHUP,
    signal_hook::consts::SIGQUIT,
];

/// The stop signals, as one "stop requested" flag.
pub struct StopSignals {
    flag: Arc<AtomicBool>,
}

impl StopSignals {
    /// Installs the handlers of [`RUN_SIGNALS`]. They stay installed until the process exits:
    /// a second signal during shutdown only raises the flag again.
    pub fn install() -> Result<Self, SignalError> {
        Self::install_for(&RUN_SIGNALS)
    }

    /// Installs the handlers of [`INTERACTIVE_SIGNALS`], for a tool run from a terminal.
    pub fn install_interactive() -> Result<Self, SignalError> {
        Self::install_for(&INTERACTIVE_SIGNALS)
    }

    fn install_for(signals: &[i32]) -> Result<Self, SignalError> {
        let flag = Arc::new(AtomicBool::new(false));
        for &signal in signals {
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
