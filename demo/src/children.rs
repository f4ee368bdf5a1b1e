//! The demo's child processes: each started with its stderr in a log file, stopped with SIGTERM
//! (and killed when it does not stop in time), also when the demo itself ends early.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

/// How long a child has to stop after SIGTERM before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(10);

/// SIGTERM, then up to `timeout` for the child to exit, then SIGKILL. Its exit status when it
/// ended by itself in time, `None` when it had to be killed. A child that has already ended
/// is not signalled (its PID may belong to another process by now).
fn terminate(child: &mut Child, timeout: Duration) -> std::io::Result<Option<ExitStatus>> {
    if let Some(status) = child.try_wait()? {
        return Ok(Some(status));
    }
    let pid = libc::pid_t::try_from(child.id())
        .map_err(|_| std::io::Error::other("child PID out of range"))?;
    // SAFETY: signalling our own child, which has not been reaped (try_wait above).
    unsafe {
        libc::kill(pid, libc::SIGTERM);
    }
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(status) = child.try_wait()? {
            return Ok(Some(status));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill()?;
    child.wait()?;
    Ok(None)
}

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
        match terminate(&mut self.child, STOP_TIMEOUT) {
            Ok(Some(status)) => status.success(),
            Ok(None) => {
                eprintln!("{} did not stop within {STOP_TIMEOUT:?}: killed", self.name);
                false
            }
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
            let _ = terminate(&mut self.child, STOP_TIMEOUT);
        }
    }
}
