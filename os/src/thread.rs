//! SCHED_FIFO priority and CPU affinity of the calling thread.
//!
//! Affinity calls act on the calling thread only (pid 0), and threads spawned afterwards inherit
//! its mask: that is how the daemon keeps its other threads off the control thread's CPU.

use nix::sched::{sched_getaffinity, sched_setaffinity, CpuSet};
use nix::unistd::Pid;
use thiserror::Error;
use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy_param,
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

use crate::{errno_text, Errno};

/// The largest CPU number an affinity mask can name (CPU_SETSIZE - 1).
pub const MAX_CPU: usize = CpuSet::count() - 1;

/// A CPU affinity request the kernel (or the mask's size) refused.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum AffinityError {
    #[error("CPU {cpu} is beyond the largest CPU an affinity mask can name ({MAX_CPU})")]
    CpuOutOfRange { cpu: usize },
    #[error("CPU affinity failed: {}", errno_text(*.0))]
    Os(Errno),
}

impl AffinityError {
    /// The errno the kernel answered with (EINVAL for a CPU beyond the mask).
    pub fn errno(&self) -> Errno {
        match self {
            AffinityError::CpuOutOfRange { .. } => Errno::EINVAL,
            AffinityError::Os(errno) => *errno,
        }
    }
}

/// The kernel refused SCHED_FIFO at the asked priority.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
#[error("SCHED_FIFO priority {priority} failed: {}", errno_text(*errno))]
pub struct SchedError {
    pub priority: u8,
    /// EPERM without CAP_SYS_NICE or a large enough RLIMIT_RTPRIO; EINVAL for a priority
    /// outside 1..=99.
    pub errno: Errno,
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..=99).
pub fn set_fifo(priority: u8) -> Result<(), SchedError> {
    let fail = |errno| SchedError { priority, errno };
    if !(1..=99).contains(&priority) {
        return Err(fail(Errno::EINVAL));
    }
    let value = ThreadPriorityValue::try_from(priority).map_err(|_| fail(Errno::EINVAL))?;
    match set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    ) {
        Ok(()) => Ok(()),
        Err(thread_priority::Error::OS(errno)) => Err(fail(Errno::from_raw(errno))),
        Err(_) => Err(fail(Errno::EINVAL)),
    }
}

/// The SCHED_FIFO priority of the calling thread, or `None` when it runs under another policy.
pub fn current_fifo_priority() -> Option<u8> {
    match thread_schedule_policy_param(thread_native_id()) {
        Ok((ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo), params)) => {
            u8::try_from(params.sched_priority).ok()
        }
        _ => None,
    }
}

/// The CPUs the calling thread may run on, in increasing order.
pub fn current_affinity() -> Result<Vec<usize>, AffinityError> {
    let set = sched_getaffinity(Pid::from_raw(0)).map_err(AffinityError::Os)?;
    Ok((0..=MAX_CPU)
        .filter(|&cpu| set.is_set(cpu).unwrap_or(false))
        .collect())
}

/// The mask of exactly `cpus`.
pub fn cpu_set(cpus: &[usize]) -> Result<CpuSet, AffinityError> {
    let mut set = CpuSet::new();
    for &cpu in cpus {
        set.set(cpu)
            .map_err(|_| AffinityError::CpuOutOfRange { cpu })?;
    }
    Ok(set)
}

/// Confines the calling thread (and the threads it spawns from now on) to `cpus`.
pub fn set_affinity(cpus: &[usize]) -> Result<(), AffinityError> {
    let set = cpu_set(cpus)?;
    sched_setaffinity(Pid::from_raw(0), &set).map_err(AffinityError::Os)
}

/// Pins the calling thread to `cpu`.
pub fn pin_current_thread(cpu: usize) -> Result<(), AffinityError> {
    set_affinity(&[cpu])
}

/// The CPUs the calling thread may use, but `cpu`.
pub fn cpus_except(cpu: usize) -> Result<Vec<usize>, AffinityError> {
    Ok(current_affinity()?
        .into_iter()
        .filter(|&c| c != cpu)
        .collect())
}

/// Moves the calling thread (and the threads it spawns from now on) off `cpu`, onto the other
/// CPUs it may use, so that the control thread pinned there shares it with nothing of this
/// process. Returns the CPUs it now runs on; leaves the affinity alone and returns `None` when
/// `cpu` is the only one allowed.
pub fn leave_cpu(cpu: usize) -> Result<Option<Vec<usize>>, AffinityError> {
    let others = cpus_except(cpu)?;
    if others.is_empty() {
        return Ok(None);
    }
    set_affinity(&others)?;
    Ok(Some(others))
}
