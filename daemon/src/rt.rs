//! The daemon's real-time thread set-up: pin, lock memory, prefault the stack, SCHED_FIFO, in
//! that order, each part applied, degraded or refused as the configuration asks.
//!
//! The calls themselves, the clock and the periodic timer live in the `os` crate; they are
//! re-exported here under the names the daemon's modules use.
//!
//! Nothing here logs: [`make_current_thread_realtime`] returns an [`RtReport`] that says what was
//! applied and what was degraded, and the caller decides how to tell the operator.

use std::fmt;

use os::limit::{soft_limit_text, Limit};
use os::memory::LockError;
use os::{errno_text, Errno};
use thiserror::Error;

pub use os::clock::{Clock, FakeClock, MonotonicClock};
pub use os::pm_qos::{PmQosRequest, CPU_DMA_LATENCY};
pub use os::thread::{current_affinity, current_fifo_priority, leave_cpu};
pub use os::timer::{PeriodicTimer, Tick};

/// Stack left untouched below the prefaulted region, so the prefault itself (and whatever the
/// caller calls afterwards) never runs into the guard page.
const STACK_SAFETY_MARGIN: usize = 64 * 1024;

/// What the real-time thread asks for. Parsed from the configuration elsewhere.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtSettings {
    /// SCHED_FIFO priority, 1..=99.
    pub priority: u8,
    /// The CPU to pin the thread to; `None` leaves the affinity alone.
    pub cpu: Option<usize>,
    /// Turn every degraded part into an error.
    pub require_rt: bool,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` for the whole process.
    pub lock_memory: bool,
    /// Bytes of this thread's stack to fault in before the loop starts.
    pub prefault_stack_bytes: usize,
}

impl Default for RtSettings {
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: None,
            require_rt: false,
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
        }
    }
}

/// One part of the real-time setup, for reports and errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RtPart {
    Scheduling,
    Affinity,
    MemoryLock,
}

impl fmt::Display for RtPart {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RtPart::Scheduling => "SCHED_FIFO scheduling",
            RtPart::Affinity => "CPU affinity",
            RtPart::MemoryLock => "memory locking (mlockall)",
        })
    }
}

/// The outcome of one part of the setup.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Done as asked.
    Applied,
    /// Not asked for (no CPU configured, or memory locking off).
    NotRequested,
    /// Not permitted here; the thread runs without it.
    Degraded { reason: String },
}

impl Outcome {
    pub fn is_degraded(&self) -> bool {
        matches!(self, Outcome::Degraded { .. })
    }
}

/// What [`make_current_thread_realtime`] achieved.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtReport {
    pub scheduling: Outcome,
    pub affinity: Outcome,
    pub memory_lock: Outcome,
    /// Bytes of stack that were faulted in (0 when none were asked for).
    pub prefaulted_stack_bytes: usize,
}

impl RtReport {
    /// True when nothing was degraded.
    pub fn is_fully_realtime(&self) -> bool {
        self.degraded().next().is_none()
    }

    /// The degraded parts with their reasons, for the caller's warnings.
    pub fn degraded(&self) -> impl Iterator<Item = (RtPart, &str)> {
        [
            (RtPart::Scheduling, &self.scheduling),
            (RtPart::Affinity, &self.affinity),
            (RtPart::MemoryLock, &self.memory_lock),
        ]
        .into_iter()
        .filter_map(|(part, outcome)| match outcome {
            Outcome::Degraded { reason } => Some((part, reason.as_str())),
            _ => None,
        })
    }
}

/// Why the real-time thread cannot be set up as asked.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum RtError {
    #[error("real-time priority {0} is outside 1..=99")]
    InvalidPriority(u8),
    #[error("CPU {cpu} is beyond the largest CPU an affinity mask can name ({max})")]
    InvalidCpu { cpu: usize, max: usize },
    #[error(transparent)]
    Timer(#[from] os::timer::TimerError),
    #[error(
        "prefaulting {requested} bytes of stack would overflow it: {available} bytes are left \
         on this thread's stack (keep {STACK_SAFETY_MARGIN} spare; spawn the thread with a larger stack)"
    )]
    StackTooSmall { requested: usize, available: usize },
    #[error("real time is required (require_rt) but {part} is not permitted: {reason}")]
    Required { part: RtPart, reason: String },
    #[error("{part} failed: {reason}")]
    Os { part: RtPart, reason: String },
}

/// Make the calling thread a real-time thread: pin it, lock the process's memory, prefault its
/// stack, then switch it to SCHED_FIFO (last, so the slow page locking does not run at real-time
/// priority). Parts that are not permitted are reported as degraded unless `require_rt` is set.
pub fn make_current_thread_realtime(settings: &RtSettings) -> Result<RtReport, RtError> {
    if !(1..=99).contains(&settings.priority) {
        return Err(RtError::InvalidPriority(settings.priority));
    }
    let max_cpu = os::thread::MAX_CPU;
    if let Some(cpu) = settings.cpu {
        if cpu > max_cpu {
            return Err(RtError::InvalidCpu { cpu, max: max_cpu });
        }
    }
    if settings.prefault_stack_bytes > 0 {
        let available = os::memory::stack_bytes_left().map_err(|e| RtError::Os {
            part: RtPart::MemoryLock,
            reason: e.to_string(),
        })?;
        if settings
            .prefault_stack_bytes
            .saturating_add(STACK_SAFETY_MARGIN)
            > available
        {
            return Err(RtError::StackTooSmall {
                requested: settings.prefault_stack_bytes,
                available,
            });
        }
    }

    let degrade = |part: RtPart, reason: String| -> Result<Outcome, RtError> {
        if settings.require_rt {
            Err(RtError::Required { part, reason })
        } else {
            Ok(Outcome::Degraded { reason })
        }
    };

    // Pin first: pages the prefault touches are then allocated on this CPU's memory node.
    let affinity = match settings.cpu {
        None => Outcome::NotRequested,
        Some(cpu) => match os::thread::pin_current_thread(cpu).map_err(|e| e.errno()) {
            Ok(()) => Outcome::Applied,
            Err(errno @ (Errno::EINVAL | Errno::EPERM)) => degrade(
                RtPart::Affinity,
                format!(
                    "CPU {cpu} is not available to this process ({}; allowed CPUs: {})",
                    errno_text(errno),
                    allowed_cpus_text()
                ),
            )?,
            Err(errno) => {
                return Err(RtError::Os {
                    part: RtPart::Affinity,
                    reason: errno_text(errno),
                })
            }
        },
    };

    let memory_lock = if settings.lock_memory {
        match os::memory::lock_all() {
            Ok(()) => Outcome::Applied,
            // EPERM: no CAP_IPC_LOCK and RLIMIT_MEMLOCK is 0; ENOMEM: the limit is too small.
            Err(LockError(errno @ (Errno::EPERM | Errno::ENOMEM))) => degrade(
                RtPart::MemoryLock,
                format!(
                    "{}: needs CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK (LimitMEMLOCK=infinity); \
                     RLIMIT_MEMLOCK is {}",
                    errno_text(errno),
                    soft_limit_text(Limit::LockedMemory)
                ),
            )?,
            Err(LockError(errno)) => {
                return Err(RtError::Os {
                    part: RtPart::MemoryLock,
                    reason: errno_text(errno),
                })
            }
        }
    } else {
        Outcome::NotRequested
    };

    let prefaulted_stack_bytes = if settings.prefault_stack_bytes > 0 {
        os::memory::prefault_stack(settings.prefault_stack_bytes);
        settings.prefault_stack_bytes
    } else {
        0
    };

    let scheduling = match os::thread::set_fifo(settings.priority).map_err(|e| e.errno) {
        Ok(()) => Outcome::Applied,
        Err(Errno::EPERM) => degrade(
            RtPart::Scheduling,
            format!(
                "EPERM: priority {} needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {} (LimitRTPRIO=); \
                 RLIMIT_RTPRIO is {}",
                settings.priority,
                settings.priority,
                soft_limit_text(Limit::RealtimePriority)
            ),
        )?,
        Err(errno) => {
            return Err(RtError::Os {
                part: RtPart::Scheduling,
                reason: errno_text(errno),
            })
        }
    };

    Ok(RtReport {
        scheduling,
        affinity,
        memory_lock,
        prefaulted_stack_bytes,
    })
}

/// Spawn a named thread with `stack_size` bytes of stack that first calls
/// [`make_current_thread_realtime`] and hands the result to `body`.
pub fn spawn_realtime<T, F>(
    name: &str,
    stack_size: usize,
    settings: RtSettings,
    body: F,
) -> std::io::Result<std::thread::JoinHandle<T>>
where
    T: Send + 'static,
    F: FnOnce(Result<RtReport, RtError>) -> T + Send + 'static,
{
    std::thread::Builder::new()
        .name(name.to_owned())
        .stack_size(stack_size)
        .spawn(move || body(make_current_thread_realtime(&settings)))
}

fn allowed_cpus_text() -> String {
    match current_affinity() {
        Ok(cpus) => cpus
            .iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(","),
        Err(_) => "unknown".into(),
    }
}
