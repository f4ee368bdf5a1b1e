//! Real-time thread toolkit: SCHED_FIFO, CPU pinning, locked memory, a prefaulted stack, and a
//! periodic timer on absolute CLOCK_MONOTONIC deadlines.
//!
//! Nothing here logs: [`make_current_thread_realtime`] returns an [`RtReport`] that says what was
//! applied and what was degraded, and the caller decides how to tell the operator.

use std::fmt;
use std::sync::Arc;

use thiserror::Error;
use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy_param,
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// Stack left untouched below the prefaulted region, so the prefault itself (and whatever the
/// caller calls afterwards) never runs into the guard page.
const STACK_SAFETY_MARGIN: usize = 64 * 1024;

/// Size of one prefault frame; the prefault recurses `bytes / PREFAULT_CHUNK` times.
const PREFAULT_CHUNK: usize = 16 * 1024;

/// Page stride for touching memory. 4 KiB is the smallest page size Linux uses, so touching every
/// 4 KiB faults in every page whatever the real page size is.
const TOUCH_STRIDE: usize = 4096;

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
    PmQos,
}

impl fmt::Display for RtPart {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RtPart::Scheduling => "SCHED_FIFO scheduling",
            RtPart::Affinity => "CPU affinity",
            RtPart::MemoryLock => "memory locking (mlockall)",
            RtPart::PmQos => "the CPU idle-latency request (/dev/cpu_dma_latency)",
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

#[derive(Debug, Error, PartialEq, Eq)]
pub enum RtError {
    #[error("real-time priority {0} is outside 1..=99")]
    InvalidPriority(u8),
    #[error("CPU {cpu} is beyond the largest CPU an affinity mask can name ({max})")]
    InvalidCpu { cpu: usize, max: usize },
    #[error("the timer period must be at least 1 ns")]
    InvalidPeriod,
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
    let max_cpu = libc::CPU_SETSIZE as usize - 1;
    if let Some(cpu) = settings.cpu {
        if cpu > max_cpu {
            return Err(RtError::InvalidCpu { cpu, max: max_cpu });
        }
    }
    if settings.prefault_stack_bytes > 0 {
        let available = stack_bytes_left()?;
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
        Some(cpu) => match pin_current_thread(cpu) {
            Ok(()) => Outcome::Applied,
            Err(errno) if errno == libc::EINVAL || errno == libc::EPERM => degrade(
                RtPart::Affinity,
                format!(
                    "CPU {cpu} is not available to this process ({}; allowed CPUs: {})",
                    errno_name(errno),
                    allowed_cpus_text()
                ),
            )?,
            Err(errno) => {
                return Err(RtError::Os {
                    part: RtPart::Affinity,
                    reason: errno_name(errno),
                })
            }
        },
    };

    let memory_lock = if settings.lock_memory {
        match lock_all_memory() {
            Ok(()) => Outcome::Applied,
            // EPERM: no CAP_IPC_LOCK and RLIMIT_MEMLOCK is 0; ENOMEM: the limit is too small.
            Err(errno) if errno == libc::EPERM || errno == libc::ENOMEM => degrade(
                RtPart::MemoryLock,
                format!(
                    "{}: needs CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK (LimitMEMLOCK=infinity); \
                     RLIMIT_MEMLOCK is {}",
                    errno_name(errno),
                    rlimit_text(libc::RLIMIT_MEMLOCK)
                ),
            )?,
            Err(errno) => {
                return Err(RtError::Os {
                    part: RtPart::MemoryLock,
                    reason: errno_name(errno),
                })
            }
        }
    } else {
        Outcome::NotRequested
    };

    let prefaulted_stack_bytes = if settings.prefault_stack_bytes > 0 {
        std::hint::black_box(prefault_stack(settings.prefault_stack_bytes));
        settings.prefault_stack_bytes
    } else {
        0
    };

    let scheduling = match set_fifo(settings.priority) {
        Ok(()) => Outcome::Applied,
        Err(errno) if errno == libc::EPERM => degrade(
            RtPart::Scheduling,
            format!(
                "EPERM: priority {} needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {} (LimitRTPRIO=); \
                 RLIMIT_RTPRIO is {}",
                settings.priority,
                settings.priority,
                rlimit_text(libc::RLIMIT_RTPRIO)
            ),
        )?,
        Err(errno) => {
            return Err(RtError::Os {
                part: RtPart::Scheduling,
                reason: errno_name(errno),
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

/// The SCHED_FIFO priority of the calling thread, or `None` when it runs under another policy.
pub fn current_fifo_priority() -> Option<u8> {
    match thread_schedule_policy_param(thread_native_id()) {
        Ok((ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo), params)) => {
            u8::try_from(params.sched_priority).ok()
        }
        _ => None,
    }
}

/// The CPUs the calling thread may run on.
pub fn current_affinity() -> Result<Vec<usize>, RtError> {
    // SAFETY: cpu_set_t is plain data; an all-zero set is valid (CPU_ZERO).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: pid 0 is the calling thread; the size matches the set passed.
    let rc =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(RtError::Os {
            part: RtPart::Affinity,
            reason: errno_name(last_errno()),
        });
    }
    Ok((0..libc::CPU_SETSIZE as usize)
        // SAFETY: cpu is below CPU_SETSIZE, the set's capacity.
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect())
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

/// A PM QoS request on `/dev/cpu_dma_latency`: while it is held, no CPU enters an idle state
/// whose exit latency exceeds the requested bound, so a wake-up does not first pay for leaving a
/// deep C-state. The kernel drops the request when the file is closed (on drop, or when the
/// process dies).
#[derive(Debug)]
pub struct PmQosRequest {
    _file: std::fs::File,
    pub latency_us: u32,
}

/// Where the CPU-wide PM QoS requests are made.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

impl PmQosRequest {
    /// Holds a request for at most `latency_us` µs of idle-exit latency, made through `path`
    /// (normally [`CPU_DMA_LATENCY`]).
    pub fn hold(path: &std::path::Path, latency_us: u32) -> Result<Self, RtError> {
        use std::io::Write;
        let fail = |e: std::io::Error| RtError::Os {
            part: RtPart::PmQos,
            reason: format!("{}: {e}", path.display()),
        };
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(fail)?;
        // The device takes the bound as a native-endian 32-bit integer.
        file.write_all(&latency_us.to_ne_bytes()).map_err(fail)?;
        Ok(Self {
            _file: file,
            latency_us,
        })
    }
}

/// Moves the calling thread (and the threads it spawns from now on) off `cpu`, onto the other
/// CPUs it may use, so that the control thread pinned there shares it with nothing of this
/// process. Returns the CPUs it now runs on; leaves the affinity alone and returns `None` when
/// `cpu` is the only one allowed.
pub fn leave_cpu(cpu: usize) -> Result<Option<Vec<usize>>, RtError> {
    let others: Vec<usize> = current_affinity()?
        .into_iter()
        .filter(|&c| c != cpu)
        .collect();
    if others.is_empty() {
        return Ok(None);
    }
    // SAFETY: cpu_set_t is plain data; an all-zero set is valid (CPU_ZERO).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in &others {
        // SAFETY: c came from the current set, so it is below CPU_SETSIZE.
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: pid 0 is the calling thread; the size matches the set passed.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc != 0 {
        return Err(RtError::Os {
            part: RtPart::Affinity,
            reason: errno_name(last_errno()),
        });
    }
    Ok(Some(others))
}

fn set_fifo(priority: u8) -> Result<(), i32> {
    let value = ThreadPriorityValue::try_from(priority).map_err(|_| libc::EINVAL)?;
    match set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    ) {
        Ok(()) => Ok(()),
        Err(thread_priority::Error::OS(errno)) => Err(errno),
        Err(_) => Err(libc::EINVAL),
    }
}

fn pin_current_thread(cpu: usize) -> Result<(), i32> {
    // SAFETY: cpu_set_t is plain data; an all-zero set is valid (CPU_ZERO).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: cpu was checked to be below CPU_SETSIZE.
    unsafe { libc::CPU_SET(cpu, &mut set) };
    // SAFETY: pid 0 is the calling thread; the size matches the set passed.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(last_errno())
    }
}

fn lock_all_memory() -> Result<(), i32> {
    // SAFETY: mlockall takes flags only and touches no memory of ours.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(last_errno())
    }
}

/// Bytes between the current stack position and the lowest address of this thread's stack.
fn stack_bytes_left() -> Result<usize, RtError> {
    let os = |reason: String| RtError::Os {
        part: RtPart::MemoryLock,
        reason: format!("cannot size the stack: {reason}"),
    };
    // SAFETY: pthread_attr_t is plain data that pthread_getattr_np fully initialises.
    let mut attr: libc::pthread_attr_t = unsafe { std::mem::zeroed() };
    // SAFETY: pthread_self() is the calling thread; attr is valid for writing.
    let rc = unsafe { libc::pthread_getattr_np(libc::pthread_self(), &mut attr) };
    if rc != 0 {
        return Err(os(errno_name(rc)));
    }
    let mut low: *mut libc::c_void = std::ptr::null_mut();
    let mut size: libc::size_t = 0;
    // SAFETY: attr was initialised above; low and size are valid for writing.
    let rc = unsafe { libc::pthread_attr_getstack(&attr, &mut low, &mut size) };
    // SAFETY: attr was initialised by pthread_getattr_np and is destroyed exactly once.
    unsafe { libc::pthread_attr_destroy(&mut attr) };
    if rc != 0 {
        return Err(os(errno_name(rc)));
    }
    let here = std::hint::black_box(0u8);
    let sp = &here as *const u8 as usize;
    Ok(sp.saturating_sub(low as usize))
}

/// Fault in `bytes` of stack below the caller by recursing through fixed-size frames, each
/// touched once per page with volatile writes the optimiser cannot drop.
#[inline(never)]
fn prefault_stack(bytes: usize) -> u8 {
    let mut frame = [0u8; PREFAULT_CHUNK];
    for i in (0..PREFAULT_CHUNK).step_by(TOUCH_STRIDE) {
        // SAFETY: the pointer comes from a live &mut to an element of `frame`.
        unsafe { std::ptr::write_volatile(&mut frame[i], 1) };
    }
    let deeper = if bytes > PREFAULT_CHUNK {
        prefault_stack(bytes - PREFAULT_CHUNK)
    } else {
        0
    };
    // Using the frame after the recursive call keeps the call from becoming a tail call.
    std::hint::black_box(&frame)[0].wrapping_add(deeper)
}

fn last_errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

fn errno_name(errno: i32) -> String {
    let name = match errno {
        libc::EPERM => "EPERM",
        libc::ENOMEM => "ENOMEM",
        libc::EINVAL => "EINVAL",
        libc::ESRCH => "ESRCH",
        libc::EAGAIN => "EAGAIN",
        _ => "",
    };
    let text = std::io::Error::from_raw_os_error(errno);
    if name.is_empty() {
        text.to_string()
    } else {
        format!("{name} ({text})")
    }
}

fn rlimit_text(resource: libc::__rlimit_resource_t) -> String {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: lim is valid for writing; resource is one of libc's constants.
    if unsafe { libc::getrlimit(resource, &mut lim) } != 0 {
        return "unknown".into();
    }
    if lim.rlim_cur == libc::RLIM_INFINITY {
        "unlimited".into()
    } else {
        lim.rlim_cur.to_string()
    }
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

// ---------------------------------------------------------------------------------------------
// Clocks and the periodic timer
// ---------------------------------------------------------------------------------------------

/// A monotonic clock in nanoseconds that can also sleep until an absolute time on itself.
pub trait Clock {
    /// Now, in nanoseconds of this clock (CLOCK_MONOTONIC for the real one).
    fn now(&self) -> u64;
    /// Return no earlier than `deadline_ns` on this clock.
    fn sleep_until(&self, deadline_ns: u64);
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> u64 {
        (**self).now()
    }
    fn sleep_until(&self, deadline_ns: u64) {
        (**self).sleep_until(deadline_ns)
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now(&self) -> u64 {
        (**self).now()
    }
    fn sleep_until(&self, deadline_ns: u64) {
        (**self).sleep_until(deadline_ns)
    }
}

/// CLOCK_MONOTONIC, sleeping with `clock_nanosleep(TIMER_ABSTIME)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&self) -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: ts is valid for writing; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        (ts.tv_sec as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(ts.tv_nsec as u64)
    }

    fn sleep_until(&self, deadline_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: ts is a valid timespec; with TIMER_ABSTIME the remainder pointer is unused.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // An absolute deadline makes retrying after a signal exact.
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// A clock whose time moves only when told to, for deterministic tests of anything driven by a
/// [`PeriodicTimer`]. Sleeping jumps to the deadline and then adds the configured wake-up
/// latency. Thread-safe, so a test can move time while another thread runs a loop.
#[derive(Debug, Default)]
pub struct FakeClock {
    now: std::sync::atomic::AtomicU64,
    wake_latency: std::sync::atomic::AtomicU64,
    sleeps: std::sync::atomic::AtomicU64,
}

impl FakeClock {
    pub fn new(start_ns: u64) -> Self {
        let clock = Self::default();
        clock.set(start_ns);
        clock
    }
    pub fn set(&self, ns: u64) {
        self.now.store(ns, std::sync::atomic::Ordering::SeqCst);
    }
    /// Move time forward, e.g. by the compute time of a simulated cycle.
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, std::sync::atomic::Ordering::SeqCst);
    }
    /// Latency added to every later wake-up.
    pub fn set_wake_latency(&self, ns: u64) {
        self.wake_latency
            .store(ns, std::sync::atomic::Ordering::SeqCst);
    }
    /// How many times `sleep_until` was called.
    pub fn sleeps(&self) -> u64 {
        self.sleeps.load(std::sync::atomic::Ordering::SeqCst)
    }
}

impl Clock for FakeClock {
    fn now(&self) -> u64 {
        self.now.load(std::sync::atomic::Ordering::SeqCst)
    }
    fn sleep_until(&self, deadline_ns: u64) {
        use std::sync::atomic::Ordering::SeqCst;
        self.sleeps.fetch_add(1, SeqCst);
        let latency = self.wake_latency.load(SeqCst);
        self.now.fetch_max(deadline_ns, SeqCst);
        self.now.fetch_add(latency, SeqCst);
    }
}

/// One wake-up of a [`PeriodicTimer`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Index of `deadline_ns` on the timer's grid: the first deadline is 0, and skipped
    /// deadlines advance it, so `seq` grows by `missed + 1` from one tick to the next.
    pub seq: u64,
    /// The absolute deadline this tick serves.
    pub deadline_ns: u64,
    /// When the timer returned.
    pub woke_ns: u64,
    /// `woke_ns - deadline_ns`.
    pub latency_ns: u64,
    /// Deadlines skipped just before this one because the loop was a whole period or more late.
    pub missed: u64,
}

/// Periodic wake-ups on a fixed grid of absolute deadlines `first + k * period`.
///
/// A tick that is late by less than one period runs at once. When a deadline has been passed by
/// one period or more, every deadline up to now is skipped and counted in `missed`, and the
/// timer sleeps until the first deadline after now: a stall never causes a burst of catch-up
/// cycles, and the grid keeps its phase.
#[derive(Debug)]
pub struct PeriodicTimer<C: Clock> {
    clock: C,
    period_ns: u64,
    next_deadline_ns: u64,
    next_seq: u64,
    missed_total: u64,
}

impl<C: Clock> PeriodicTimer<C> {
    /// A timer whose first deadline is one period from now.
    pub fn new(period_ns: u64, clock: C) -> Result<Self, RtError> {
        let first = clock.now().saturating_add(period_ns);
        Self::starting_at(period_ns, first, clock)
    }

    /// A timer whose first deadline is `first_deadline_ns`.
    pub fn starting_at(period_ns: u64, first_deadline_ns: u64, clock: C) -> Result<Self, RtError> {
        if period_ns == 0 {
            return Err(RtError::InvalidPeriod);
        }
        Ok(Self {
            clock,
            period_ns,
            next_deadline_ns: first_deadline_ns,
            next_seq: 0,
            missed_total: 0,
        })
    }

    /// Sleep until the next deadline (see the type's documentation for late deadlines).
    /// Allocates nothing.
    pub fn wait_next(&mut self) -> Tick {
        let period = self.period_ns;
        let now = self.clock.now();
        let mut deadline = self.next_deadline_ns;
        let mut missed = 0;
        if now >= deadline.saturating_add(period) {
            // Deadlines deadline, deadline + p, ..., deadline + (missed - 1) p are all <= now.
            missed = (now - deadline) / period + 1;
            deadline = deadline.saturating_add(missed.saturating_mul(period));
        }
        let woke_ns = if now < deadline {
            self.clock.sleep_until(deadline);
            self.clock.now()
        } else {
            now
        };
        let seq = self.next_seq + missed;
        self.next_seq = seq + 1;
        self.next_deadline_ns = deadline.saturating_add(period);
        self.missed_total += missed;
        Tick {
            seq,
            deadline_ns: deadline,
            woke_ns,
            latency_ns: woke_ns.saturating_sub(deadline),
            missed,
        }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline the next `wait_next` aims at (before any skipping).
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_deadline_ns
    }

    /// Deadlines skipped since the timer was created.
    pub fn missed_total(&self) -> u64 {
        self.missed_total
    }

    pub fn clock(&self) -> &C {
        &self.clock
    }
}
