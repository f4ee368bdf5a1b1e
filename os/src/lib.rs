//! The machine: what every binary and test of the workspace needs from Linux, in one place.
//!
//! - [`clock`]: CLOCK_MONOTONIC in nanoseconds (the clock every sample is stamped with) and
//!   absolute sleeps on it; a fake clock for deterministic tests.
//! - [`timer`]: periodic wake-ups on a fixed grid of absolute deadlines, counting the periods
//!   a stall skipped.
//! - [`thread`]: SCHED_FIFO priority and CPU affinity of the calling thread.
//! - [`memory`]: locking the process's memory and prefaulting a thread's stack.
//! - [`pm_qos`]: holding a CPU idle-latency request open.
//! - [`child`]: spawning child processes with a log file, and stopping them.
//! - [`limit`]: the resource limits the real-time parts depend on, for messages.
//!
//! Everything is built on `nix` and `thread-priority`; the few calls neither wraps say why they
//! are `unsafe`.

pub mod child;
pub mod clock;
pub mod limit;
pub mod memory;
pub mod pm_qos;
pub mod thread;
pub mod timer;

pub use nix::errno::Errno;

/// An errno as an operator reads it: its symbolic name where it is one the real-time setup
/// meets (`EPERM (Operation not permitted (os error 1))`), else the system's text.
pub fn errno_text(errno: Errno) -> String {
    let name = match errno {
        Errno::EPERM => "EPERM",
        Errno::ENOMEM => "ENOMEM",
        Errno::EINVAL => "EINVAL",
        Errno::ESRCH => "ESRCH",
        Errno::EAGAIN => "EAGAIN",
        _ => "",
    };
    let text = std::io::Error::from_raw_os_error(errno as i32);
    if name.is_empty() {
        text.to_string()
    } else {
        format!("{name} ({text})")
    }
}
