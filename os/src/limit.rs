//! The resource limits that decide whether the real-time parts are permitted, as text for the
//! messages that say why one was not.

use nix::sys::resource::{getrlimit, Resource, RLIM_INFINITY};

/// A resource limit the real-time setup depends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Limit {
    /// RLIMIT_RTPRIO: the highest SCHED_FIFO priority allowed without CAP_SYS_NICE.
    RealtimePriority,
    /// RLIMIT_MEMLOCK: the bytes `mlockall` may lock without CAP_IPC_LOCK.
    LockedMemory,
}

/// The soft limit as `unlimited`, a number, or `unknown` when it cannot be read.
pub fn soft_limit_text(limit: Limit) -> String {
    let resource = match limit {
        Limit::RealtimePriority => Resource::RLIMIT_RTPRIO,
        Limit::LockedMemory => Resource::RLIMIT_MEMLOCK,
    };
    match getrlimit(resource) {
        Err(_) => "unknown".into(),
        Ok((soft, _)) if soft == RLIM_INFINITY => "unlimited".into(),
        Ok((soft, _)) => soft.to_string(),
    }
}
