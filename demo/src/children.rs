//! The demo's child processes: each started with its stderr in a log file, stopped with SIGTERM
//! (and killed when it does not stop in time), also when the demo itself ends early.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result};

/// How long a child has to stop after SIGTERM before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(10);

/// A child process of the demo.
pub struct Managed {
    pub name: &'static str,
    /// Its stderr.
    pub log: PathBuf,
    child: Child,
    stopped: bool,
}

impl Managed {
    /// Starts `exe args…` with stdout discarded and stderr into `log`.
    pub fn spawn(name: &'static str, exe: &Path, args: &[&str], log: PathBuf) -> Result<Self> {
        let stderr =
            std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(exe)
            .args(args)
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .with_context(|| format!("starting {name}"))?;
        Ok(Self {
            name,
            log,
            child,
            stopped: false,
        })
    }

    /// Whether it has ended.
    pub fn exited(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(Some(_)))
    }

    /// Stops it; whether it ended by itself, successfully, within [`STOP_TIMEOUT`].
    pub fn stop(&mut self) -> bool {
        self.stopped = true;
        match os::child::terminate(&mut self.child, STOP_TIMEOUT) {
            Ok(status) if status.signal() == Some(libc::SIGKILL) => {
                eprintln!("{} did not stop within {STOP_TIMEOUT:?}: killed", self.name);
                false
            }
            Ok(status) => status.success(),
            Err(e) => {
                eprintln!("stopping {}: {e}", self.name);
                false
            }
        }
    }
}

impl Drop for Managed {
    /// A demo that ends early (an error, a signal) still stops what it started.
    fn drop(&mut self) {
        if !self.stopped {
            let _ = os::child::terminate(&mut self.child, STOP_TIMEOUT);
        }
    }
}
