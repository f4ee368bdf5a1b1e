//! The real-time part of the daemon: the thread that wakes on absolute deadlines and runs one
//! control cycle per period. Everything it needs (real-time scheduling as configured, its
//! timer) is set up before it reports that it runs, so that a part it cannot have ends the
//! daemon with its cause before READY=1; it stops itself, after the stop request has idled
//! the drives.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

use drivers::AnyBus;
use thiserror::Error;

use crate::config::RtConfig;
use crate::control_loop::{ControlLoop, Input, LoopSetup};
use crate::ipc::{LoopStatus, RingSink};
use crate::loop_stats::{LoopStats, SnapshotWriter};
use crate::rt::{
    leave_cpu, spawn_realtime, MonotonicClock, PeriodicTimer, PmQosRequest, RtError, RtReport,
    RtSettings, CPU_DMA_LATENCY,
};
use crate::safety::Request;

/// The writing end of the loop's statistics.
pub type StatsWriter = SnapshotWriter<LoopStats, { LoopStats::WORDS }>;

/// Why the control thread did not start, or did not end well.
#[derive(Debug, Error)]
pub enum ControlThreadError {
    /// `rt.cpu_dma_latency_us` could not be held and `rt.require_rt` demands it.
    #[error("rt.cpu_dma_latency_us (rt.require_rt = true): {0}")]
    PmQos(os::pm_qos::PmQosError),
    /// The thread could not be created.
    #[error("spawning the real-time thread")]
    Spawn(#[source] std::io::Error),
    /// Real-time scheduling (with `rt.require_rt`) or the timer was refused.
    #[error("the control thread cannot start: {0}")]
    Refused(RtError),
    /// The thread ended before it reported.
    #[error("the real-time thread ended during setup")]
    EndedDuringSetup,
    /// The thread panicked.
    #[error("the real-time thread panicked")]
    Panicked,
}

/// Everything the loop is handed when the thread starts.
pub struct LoopParts {
    pub bus: AnyBus,
    pub setup: LoopSetup,
    pub sink: RingSink,
    /// Accepted commands.
    pub inputs: Receiver<Input>,
    /// Raised by SIGTERM/SIGINT.
    pub stop: Arc<AtomicBool>,
    /// The mode and the last foreign frame, for the command server.
    pub status: Arc<LoopStatus>,
    pub stats: StatsWriter,
    /// Arm in the first period (`safety.arm_on_start`).
    pub arm_on_start: bool,
}

/// The running control thread.
pub struct ControlThread {
    handle: JoinHandle<()>,
    // Held until the thread has ended: the kernel drops the request when the file closes.
    _pm_qos: Option<PmQosRequest>,
}

/// What the thread reports back once it is set up.
enum RtStart {
    Running(RtReport),
    Refused(RtError),
}

impl ControlThread {
    /// Holds the PM QoS request, spawns the thread and waits until it runs; logs what of real
    /// time it has. Then keeps the calling thread (and the threads it spawns later) off the
    /// control thread's CPU when `rt.exclusive_cpu` asks for it.
    pub fn start(cfg: &RtConfig, parts: LoopParts) -> Result<Self, ControlThreadError> {
        let settings = RtSettings {
            priority: cfg.priority,
            cpu: cfg.cpu,
            require_rt: cfg.require_rt,
            lock_memory: cfg.lock_memory,
            ..RtSettings::default()
        };
        let pm_qos = match cfg.cpu_dma_latency_us {
            None => None,
            Some(us) => match PmQosRequest::hold(std::path::Path::new(CPU_DMA_LATENCY), us) {
                Ok(request) => {
                    tracing::info!(latency_us = us, "CPU idle states limited (PM QoS)");
                    Some(request)
                }
                Err(e) if cfg.require_rt => return Err(ControlThreadError::PmQos(e)),
                Err(e) => {
                    tracing::warn!("running without rt.cpu_dma_latency_us: {e}");
                    None
                }
            },
        };
        let (start_tx, start_rx) = sync_channel::<RtStart>(1);
        let period_ns = parts.setup.period_ns;
        let handle = spawn_realtime("balanced-rt", 2 << 20, settings, move |setup_result| {
            let report = match setup_result {
                Ok(report) => report,
                Err(e) => {
                    let _ = start_tx.send(RtStart::Refused(e));
                    return;
                }
            };
            let timer = match PeriodicTimer::new(period_ns, MonotonicClock) {
                Ok(timer) => timer,
                Err(e) => {
                    let _ = start_tx.send(RtStart::Refused(e.into()));
                    return;
                }
            };
            let _ = start_tx.send(RtStart::Running(report));
            run_loop(parts, timer);
        })
        .map_err(ControlThreadError::Spawn)?;

        match start_rx.recv() {
            Ok(RtStart::Running(report)) => {
                for (part, reason) in report.degraded() {
                    tracing::warn!(?part, "running without real-time {part:?}: {reason}");
                }
                if report.is_fully_realtime() {
                    tracing::info!(priority = cfg.priority, cpu = ?cfg.cpu, "control thread is real-time");
                }
            }
            Ok(RtStart::Refused(e)) => {
                let _ = handle.join();
                return Err(ControlThreadError::Refused(e));
            }
            Err(_) => return Err(ControlThreadError::EndedDuringSetup),
        }
        if let (true, Some(cpu)) = (cfg.exclusive_cpu, cfg.cpu) {
            match leave_cpu(cpu) {
                Ok(Some(others)) => tracing::info!(?others, "other threads kept off CPU {cpu}"),
                Ok(None) => {
                    tracing::warn!(
                        "CPU {cpu} is the only one allowed: the control thread shares it"
                    )
                }
                Err(e) => tracing::warn!("could not keep other threads off CPU {cpu}: {e}"),
            }
        }
        Ok(Self {
            handle,
            _pm_qos: pm_qos,
        })
    }

    /// Whether the loop has ended (after a stop request, or because it failed).
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Waits for the thread to end; the PM QoS request is released after it.
    pub fn stop(self) -> Result<(), ControlThreadError> {
        self.handle.join().map_err(|_| ControlThreadError::Panicked)
    }
}

/// The real-time thread's body: wake on absolute deadlines, run one cycle, repeat until the
/// loop has stopped the drives after a stop request.
fn run_loop(parts: LoopParts, mut timer: PeriodicTimer<MonotonicClock>) {
    let LoopParts {
        bus,
        setup,
        mut sink,
        inputs,
        stop,
        status,
        mut stats,
        arm_on_start,
    } = parts;
    let clock = MonotonicClock;
    let mut lp = ControlLoop::new(bus, setup);
    let mut pending_arm = arm_on_start;
    loop {
        let tick = timer.wait_next();
        let input = if stop.load(Ordering::Relaxed) {
            Some(Input::Request(Request::Stop))
        } else if pending_arm {
            pending_arm = false;
            Some(Input::Request(Request::Arm))
        } else {
            inputs.try_recv().ok()
        };
        let outcome = lp.cycle(&tick, input, &clock, &mut sink);
        status.publish(&outcome);
        stats.publish(lp.stats());
        if outcome.exit {
            break;
        }
    }
}
