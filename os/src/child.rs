//! Child processes of the tests and the latency harness: started with their stderr in a log
//! file, optionally confined to some CPUs, and stopped politely first (SIGTERM), then for sure
//! (SIGKILL) when they do not stop within a grace time.

use std::io;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use nix::sched::sched_setaffinity;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::thread::{cpu_set, AffinityError};

/// How often a wait with a timeout looks whether the child has exited.
const POLL: Duration = Duration::from_millis(10);

/// `exe args` with stdout discarded and stderr written to a new file at `log`, so that a test
/// can show what a child said once it fails. The caller adds its environment and spawns.
pub fn logged_command(exe: &Path, args: &[&str], log: &Path) -> io::Result<Command> {
    let stderr = std::fs::File::create(log)?;
    let mut command = Command::new(exe);
    command.args(args).stdout(Stdio::null()).stderr(stderr);
    Ok(command)
}

/// Confines the process `command` starts to `cpus`, from before its first instruction: the
/// mask is set between fork and exec.
pub fn confine_to(command: &mut Command, cpus: &[usize]) -> Result<(), AffinityError> {
    let set = cpu_set(cpus)?;
    // SAFETY: the closure runs between fork and exec; it makes one async-signal-safe syscall
    // (sched_setaffinity) on a set copied in beforehand, and allocates nothing.
    unsafe {
        command
            .pre_exec(move || sched_setaffinity(Pid::from_raw(0), &set).map_err(io::Error::from));
    }
    Ok(())
}

/// Sends `signal` (a signal number, e.g. `libc::SIGTERM`) to the child.
pub fn signal(child: &Child, signal: i32) -> io::Result<()> {
    let signal = Signal::try_from(signal).map_err(io::Error::from)?;
    kill(pid(child)?, signal).map_err(io::Error::from)
}

/// Waits up to `timeout` for the child to exit; `None` when it is still running then.
pub fn wait_timeout(child: &mut Child, timeout: Duration) -> io::Result<Option<ExitStatus>> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(status) = child.try_wait()? {
            return Ok(Some(status));
        }
        std::thread::sleep(POLL);
    }
    Ok(None)
}

/// SIGTERM, wait up to `grace`, then SIGKILL: the child's exit status either way (a killed
/// child's says so: `status.signal() == Some(SIGKILL)`).
pub fn terminate(child: &mut Child, grace: Duration) -> io::Result<ExitStatus> {
    if let Some(status) = child.try_wait()? {
        return Ok(status);
    }
    signal(child, Signal::SIGTERM as i32)?;
    if let Some(status) = wait_timeout(child, grace)? {
        return Ok(status);
    }
    child.kill()?;
    child.wait()
}

/// SIGKILL and reap, ignoring a child that has already gone: for `Drop`, so that a failing test
/// leaves no process behind.
pub fn kill_and_reap(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

fn pid(child: &Child) -> io::Result<Pid> {
    i32::try_from(child.id())
        .map(Pid::from_raw)
        .map_err(|_| io::Error::from(io::ErrorKind::InvalidInput))
}
