//! `balanced run`: builds the loop from the configuration, runs it on the real-time thread, and
//! keeps everything else (signals, commands, statistics, logging, systemd) on this thread.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use control::{Controller, Pose, Reference};
use drivers::{AnyBus, BusSpec, NodeMap};
use ipc_types::services::{create_command_service, node};
use ipc_types::{Cause, EventSample, LoopStatsSample, Mode, ServiceNames};
use sd_notify::NotifyState;

use crate::config::DaemonConfig;
use crate::control_loop::{ControlLoop, Input, LoopSetup};
use crate::ipc::{decide, publisher, publishing, stats_sample, LoopStatus, RingSink};
use crate::loop_stats::{stats_handoff, LoopStats};
use crate::rt::{
    leave_cpu, spawn_realtime, Clock, MonotonicClock, PeriodicTimer, PmQosRequest, RtError,
    RtReport, RtSettings, CPU_DMA_LATENCY,
};
use crate::safety::{Request, Thresholds, FOREIGN_QUIET_NS};

/// Opens the bus named by `spec` as the controller's endpoint.
pub fn open_bus(spec: &BusSpec, nodes: &NodeMap) -> Result<AnyBus> {
    let endpoint = format!("balanced-daemon-{}", std::process::id());
    Ok(spec.open(&endpoint, &nodes.controller_rx_ids())?)
}

/// Everything the loop needs, from a configuration that passed every check.
pub fn loop_setup(cfg: &DaemonConfig) -> LoopSetup {
    let r = &cfg.reference;
    let start = Pose {
        x: r.start[0],
        y: r.start[1],
        delta: r.start[2],
    };
    let control = &cfg.control;
    let ms = |v: f64| (v * 1e6) as u64;
    LoopSetup {
        period_ns: cfg.period_ns(),
        thresholds: Thresholds {
            sensor_stale_ns: cfg.sensor_stale_ns(),
            heartbeat_timeout_ns: cfg.heartbeat_timeout_ns(),
            arming_timeout_ns: ms(cfg.drives.arming_timeout_ms),
            tilt_rad: control.limits.tilt_rad,
            repeat_ns: ms(100.0),
            foreign_quiet_ns: FOREIGN_QUIET_NS,
        },
        nodes: cfg.nodes,
        wheels: cfg.wheels,
        controller: Controller::from_config(control),
        reference: Reference::new(cfg.profile.clone(), start),
        wheel_radius: control.robot.r,
        wheel_distance: control.robot.d_bar,
    }
}

/// What the real-time thread reports back once it is set up.
enum RtStart {
    Running(RtReport),
    Refused(RtError),
}

fn log_event(e: &EventSample) {
    let from = Mode::try_from(e.from).map_or("?", |m| m.name());
    let to = Mode::try_from(e.to).map_or("?", |m| m.name());
    let cause = Cause::try_from(e.cause).map_or("?", |c| c.name());
    let detail = e.detail.as_str();
    if to == Mode::Fault.name() {
        tracing::error!(from, to, cause, "fault: {detail}");
    } else {
        tracing::info!(from, to, cause, "{detail}");
    }
}

/// Runs the daemon until SIGTERM/SIGINT. Returns once the drives have been told to idle.
pub fn run(cfg: DaemonConfig, bus_override: Option<BusSpec>) -> Result<()> {
    // One daemon per prefix, refused before anything touches the bus or IPC; held until return.
    let _instance = ipc_types::instance::InstanceLock::acquire(&cfg.ipc.prefix)?;
    let control = &cfg.control;
    let spec = match bus_override {
        Some(spec) => spec,
        None => BusSpec::parse(&cfg.bus.default)?,
    };
    let setup = loop_setup(&cfg);
    let bus = open_bus(&spec, &setup.nodes)?;

    let names = ServiceNames::new(&cfg.ipc.prefix)?;
    let ipc_node = node(&format!("balanced-daemon-{}", std::process::id()))?;
    let (mut sink, mut publishers) = publishing(&ipc_node, &names)?;
    let stats_pub = publisher::<LoopStatsSample>(&ipc_node, &names)?;
    let commands = create_command_service(&ipc_node, &names)?
        .server_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("command service server: {e:?}"))?;

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }

    let mode = Arc::new(LoopStatus::new(setup.thresholds.foreign_quiet_ns));
    let (input_tx, input_rx) = sync_channel::<Input>(16);
    let (start_tx, start_rx) = sync_channel::<RtStart>(1);
    let (mut stats_writer, stats_reader) = stats_handoff(&LoopStats::new(setup.period_ns));
    let period_ns = setup.period_ns;
    let arm_on_start = cfg.safety.arm_on_start;

    let rt = RtSettings {
        priority: cfg.rt.priority,
        cpu: cfg.rt.cpu,
        require_rt: cfg.rt.require_rt,
        lock_memory: cfg.rt.lock_memory,
        ..RtSettings::default()
    };
    // Held until run() returns: the kernel drops the request when the file closes.
    let _pm_qos = match cfg.rt.cpu_dma_latency_us {
        None => None,
        Some(us) => match PmQosRequest::hold(std::path::Path::new(CPU_DMA_LATENCY), us) {
            Ok(request) => {
                tracing::info!(latency_us = us, "CPU idle states limited (PM QoS)");
                Some(request)
            }
            Err(e) if cfg.rt.require_rt => {
                bail!("rt.cpu_dma_latency_us (rt.require_rt = true): {e}")
            }
            Err(e) => {
                tracing::warn!("running without rt.cpu_dma_latency_us: {e}");
                None
            }
        },
    };
    let rt_stop = Arc::clone(&stop);
    let rt_mode = Arc::clone(&mode);
    let handle = spawn_realtime("balanced-rt", 2 << 20, rt, move |setup_result| {
        // Everything the thread needs is set up before it reports that it runs, so that a part
        // it cannot have (real time with rt.require_rt, the timer) ends `run` with its cause.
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
        run_loop(
            bus,
            setup,
            timer,
            &mut sink,
            &input_rx,
            &rt_stop,
            &rt_mode,
            &mut stats_writer,
            arm_on_start,
        );
    })
    .context("spawning the real-time thread")?;

    match start_rx.recv() {
        Ok(RtStart::Running(report)) => {
            for (part, reason) in report.degraded() {
                tracing::warn!(?part, "running without real-time {part:?}: {reason}");
            }
            if report.is_fully_realtime() {
                tracing::info!(priority = cfg.rt.priority, cpu = ?cfg.rt.cpu, "control thread is real-time");
            }
        }
        Ok(RtStart::Refused(e)) => {
            let _ = handle.join();
            bail!("the control thread cannot start: {e}");
        }
        Err(_) => bail!("the real-time thread ended during setup"),
    }
    // This thread and the publisher spawned next stay off the control thread's CPU.
    if let (true, Some(cpu)) = (cfg.rt.exclusive_cpu, cfg.rt.cpu) {
        match leave_cpu(cpu) {
            Ok(Some(others)) => tracing::info!(?others, "other threads kept off CPU {cpu}"),
            Ok(None) => {
                tracing::warn!("CPU {cpu} is the only one allowed: the control thread shares it")
            }
            Err(e) => tracing::warn!("could not keep other threads off CPU {cpu}: {e}"),
        }
    }
    // Publishing (and logging the loop's transitions) happens here, off the real-time thread.
    let rt_done = Arc::new(AtomicBool::new(false));
    let pub_done = Arc::clone(&rt_done);
    let publisher_thread = std::thread::Builder::new()
        .name("balanced-pub".into())
        .spawn(move || {
            loop {
                let finished = pub_done.load(Ordering::Acquire);
                if publishers.pump(log_event) == 0 {
                    if finished {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            publishers.lost
        })
        .context("spawning the publisher thread")?;
    tracing::info!(
        bus = %spec,
        rate_hz = control.rate_hz,
        surface = control.gains.surface.name(),
        prefix = names.prefix(),
        "balanced running"
    );
    let _ = sd_notify::notify(&[NotifyState::Ready]);

    let stats_every = Duration::from_secs_f64(cfg.ipc.stats_interval_ms * 1e-3);
    let watchdog_every = Duration::from_millis(500);
    let mut last_stats = Instant::now();
    let mut last_watchdog = Instant::now();
    let mut last_cycles = 0;
    let mut stats_seq = 0;
    let clock = MonotonicClock;
    loop {
        std::thread::sleep(Duration::from_millis(10));
        while let Ok(Some(request)) = commands.receive() {
            let refusal = mode.arm_refusal(clock.now());
            let (answer, input) = decide(request.payload(), mode.mode(), refusal, &cfg.reference);
            let forwarded = match input {
                Some(input) => input_tx.try_send(input).is_ok(),
                None => true,
            };
            let answer = if forwarded {
                answer
            } else {
                ipc_types::CommandResponse {
                    accepted: 0,
                    reason: ipc_types::FixedText::new("the control loop is busy, retry"),
                    ..answer
                }
            };
            if answer.accepted == 1 {
                tracing::info!(reason = answer.reason.as_str(), "command accepted");
            } else {
                tracing::warn!(reason = answer.reason.as_str(), "command rejected");
            }
            let _ = request.send_copy(answer);
        }
        let stats = stats_reader.read();
        if last_stats.elapsed() >= stats_every {
            last_stats = Instant::now();
            let _ = stats_pub.send_copy(stats_sample(stats_seq, clock.now(), &stats));
            stats_seq += 1;
        }
        // The watchdog is fed only while the loop makes progress, so a stuck loop is restarted.
        if last_watchdog.elapsed() >= watchdog_every && stats.cycles > last_cycles {
            last_watchdog = Instant::now();
            last_cycles = stats.cycles;
            let _ = sd_notify::notify(&[NotifyState::Watchdog]);
        }
        if handle.is_finished() {
            break;
        }
    }
    let _ = sd_notify::notify(&[NotifyState::Stopping]);
    let rt_result = handle.join();
    rt_done.store(true, Ordering::Release);
    let lost = publisher_thread.join().unwrap_or(0);
    if rt_result.is_err() {
        bail!("the real-time thread panicked");
    }
    // The loop ends only after a stop request has idled the drives; anything else is a failure
    // that systemd must see (Restart=on-failure).
    if !stop.load(Ordering::Relaxed) {
        bail!("the control thread ended without a stop request");
    }
    if lost > 0 {
        tracing::warn!(lost, "samples iceoryx2 could not take");
    }
    let stats = stats_reader.read();
    let us = |ns: Option<u64>| ns.map_or(f64::NAN, |ns| ns as f64 * 1e-3);
    let summary = |d: &crate::loop_stats::DurationStats| {
        format!(
            "min {:.1} / mean {:.1} / p99 <= {:.1} / p99.9 <= {:.1} / max {:.1} us",
            us(d.min()),
            d.mean_ns().map_or(f64::NAN, |m| m * 1e-3),
            us(d.quantile_ns(0.99)),
            us(d.quantile_ns(0.999)),
            us(d.max())
        )
    };
    // A daemon that never armed (or only heard another controller) sent the drives nothing.
    let drives = if stats.counters.frames_out > 0 {
        "drives commanded idle"
    } else {
        "nothing was sent to the drives"
    };
    tracing::info!(
        cycles = stats.cycles,
        overruns = stats.overruns,
        frames_in = stats.counters.frames_in,
        frames_out = stats.counters.frames_out,
        decode_errors = stats.counters.decode_errors,
        enobufs = stats.counters.enobufs,
        wakeup = %summary(&stats.wake_latency),
        compute = %summary(&stats.compute),
        sensor_to_actuation = %summary(&stats.sensor_to_actuation),
        "stopped: {drives}"
    );
    Ok(())
}

/// The real-time thread's body: wake on absolute deadlines, run one cycle, repeat until the
/// loop has stopped the drives after a stop request.
#[allow(clippy::too_many_arguments)]
fn run_loop(
    bus: AnyBus,
    setup: LoopSetup,
    mut timer: PeriodicTimer<MonotonicClock>,
    sink: &mut RingSink,
    inputs: &Receiver<Input>,
    stop: &AtomicBool,
    mode: &LoopStatus,
    stats: &mut crate::loop_stats::SnapshotWriter<LoopStats, { LoopStats::WORDS }>,
    arm_on_start: bool,
) {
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
        let outcome = lp.cycle(&tick, input, &clock, sink);
        mode.publish(&outcome);
        stats.publish(lp.stats());
        if outcome.exit {
            break;
        }
    }
}
