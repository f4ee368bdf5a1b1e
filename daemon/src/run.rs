//! `balanced run`: a supervisor of the daemon's parts. It takes the instance lock, builds the
//! loop from the configuration, opens the bus and the IPC services, then starts the parts in
//! order: the command server ([`crate::command_server`]), the signal flag
//! ([`crate::signals`]), the control thread ([`crate::control_thread`]), the telemetry
//! publisher ([`crate::telemetry`]), the systemd notifier ([`crate::watchdog`]) and the loop
//! statistics ([`crate::stats_publisher`]). It serves commands, statistics and the watchdog
//! until the control thread ends, stops the parts in reverse order, and turns a part's failure
//! into the daemon's exit.

use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::Duration;

use control::{Controller, Pose, Reference};
use drivers::{AnyBus, BusSpec, BusSpecError, NodeMap, OpenError};
use ipc_types::instance::{InstanceError, InstanceLock};
use ipc_types::services::node;
use ipc_types::{IpcError, LoopStatsSample, ServiceNames};
use thiserror::Error;

use crate::command_server::{CommandServer, CommandServerError};
use crate::config::DaemonConfig;
use crate::config_topic::ConfigPublisher;
use crate::control_loop::{Input, LoopSetup};
use crate::control_thread::{ControlThread, ControlThreadError, LoopParts};
use crate::health::HealthLimits;
use crate::ipc::{publisher, publishing, LoopStatus};
use crate::loop_stats::{stats_handoff, LoopStats};
use crate::rt::{Clock, MonotonicClock};
use crate::safety::{Thresholds, FOREIGN_QUIET_NS};
use crate::signals::{SignalError, StopSignals};
use crate::stats_publisher::StatsPublisher;
use crate::telemetry::{Telemetry, TelemetryError};
use crate::watchdog::Watchdog;

/// Why the daemon did not start, or ended other than on a stop request. Each part's own error,
/// as it says it.
#[derive(Debug, Error)]
pub enum RunError {
    /// Another daemon holds the prefix.
    #[error(transparent)]
    Instance(#[from] InstanceError),
    /// `bus.default` is not a bus.
    #[error(transparent)]
    BusSpec(#[from] BusSpecError),
    /// The bus did not open.
    #[error(transparent)]
    Bus(#[from] OpenError),
    /// The node or a publisher did not come up.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The command server.
    #[error(transparent)]
    Commands(#[from] CommandServerError),
    /// The signal handlers.
    #[error(transparent)]
    Signals(#[from] SignalError),
    /// The control thread did not start, or panicked.
    #[error(transparent)]
    Control(#[from] ControlThreadError),
    /// The telemetry publisher did not start.
    #[error(transparent)]
    Telemetry(#[from] TelemetryError),
    /// The loop ended on its own: a failure that systemd must see (Restart=on-failure).
    #[error("the control thread ended without a stop request")]
    EndedWithoutStop,
}

/// Opens the bus named by `spec` as the controller's endpoint.
pub fn open_bus(spec: &BusSpec, nodes: &NodeMap) -> Result<AnyBus, OpenError> {
    let endpoint = format!("balanced-daemon-{}", std::process::id());
    spec.open(&endpoint, &nodes.controller_rx_ids())
}

/// Everything the loop needs, from a configuration that passed every check.
pub fn loop_setup(cfg: &DaemonConfig) -> LoopSetup {
    let r = &cfg.sections.reference;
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
            arming_timeout_ns: ms(cfg.sections.drives.arming_timeout_ms),
            tilt_rad: control.limits.tilt_rad,
            repeat_ns: ms(100.0),
            foreign_quiet_ns: FOREIGN_QUIET_NS,
        },
        nodes: cfg.nodes,
        wheels: cfg.wheels,
        imu: cfg.imu,
        controller: Controller::from_config(control),
        reference: Reference::new(cfg.profile.clone(), start),
        wheel_radius: control.robot.r,
        wheel_distance: control.robot.d_bar,
        health: HealthLimits::from_config(&cfg.sections.health),
        stop_decel: (
            cfg.sections.health.stop_decel_m_s2,
            cfg.sections.health.stop_yaw_decel_rad_s2,
        ),
        velocity_lease_ns: ms(cfg.sections.commands.velocity_lease_ms),
        command_accel: (
            cfg.sections.commands.accel_limit_m_s2,
            cfg.sections.commands.yaw_accel_limit_rad_s2,
        ),
    }
}

/// Waits up to `wait` for a recorder: subscribers on both the frames and the state services,
/// the two a replay from period 0 needs (a recorder attaches services one at a time, so one
/// alone does not mean the other is taken from the start); true when they came.
fn wait_for_recorder(
    node: &iceoryx2::node::Node<ipc_types::Svc>,
    names: &ServiceNames,
    wait: Duration,
) -> Result<bool, IpcError> {
    use iceoryx2::service::port_factory::PortFactory;
    let frames = ipc_types::services::create_topic::<ipc_types::FrameSample>(node, names)?;
    let state = ipc_types::services::create_topic::<ipc_types::StateSample>(node, names)?;
    let until = std::time::Instant::now() + wait;
    loop {
        if frames.dynamic_config().number_of_subscribers() > 0
            && state.dynamic_config().number_of_subscribers() > 0
        {
            return Ok(true);
        }
        if std::time::Instant::now() >= until {
            return Ok(false);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// How often the supervisor looks at commands, statistics, the watchdog and the control thread.
const SUPERVISION_PERIOD: Duration = Duration::from_millis(10);

/// Runs the daemon until SIGTERM/SIGINT. Returns once the drives have been told to idle.
pub fn run(cfg: DaemonConfig, bus_override: Option<BusSpec>) -> Result<(), RunError> {
    // One daemon per prefix, refused before anything touches the bus or IPC; held until return.
    let _instance = InstanceLock::acquire(&cfg.sections.ipc.prefix)?;
    let control = &cfg.control;
    let spec = match bus_override {
        Some(spec) => spec,
        None => BusSpec::parse(&cfg.sections.bus.default)?,
    };
    let setup = loop_setup(&cfg);
    let bus = open_bus(&spec, &setup.nodes)?;

    let names = ServiceNames::new(&cfg.sections.ipc.prefix)?;
    let ipc_node = node(&format!("balanced-daemon-{}", std::process::id()))?;
    let (sink, publishers) = publishing(&ipc_node, &names)?;
    // Before the loop's first period, so that a recording from the start has it.
    let config_topic = ConfigPublisher::publish(&ipc_node, &names, &cfg.sources)?;
    let stats_port = publisher::<LoopStatsSample>(&ipc_node, &names)?;
    let (input_tx, input_rx) = sync_channel::<Input>(16);
    let mut commands = CommandServer::start(&ipc_node, &names, input_tx)?;
    let signals = StopSignals::install()?;

    let recorder_wait = Duration::from_secs_f64(cfg.sections.ipc.recorder_wait_ms * 1e-3);
    if !recorder_wait.is_zero() {
        if wait_for_recorder(&ipc_node, &names, recorder_wait)? {
            tracing::info!("a recorder is attached: the recording starts at period 0");
        } else {
            tracing::warn!(
                wait_ms = cfg.sections.ipc.recorder_wait_ms,
                "no recorder attached within ipc.recorder_wait_ms: starting without"
            );
        }
    }

    let status = Arc::new(LoopStatus::new(setup.thresholds.foreign_quiet_ns));
    let (stats_writer, stats_reader) = stats_handoff(&LoopStats::new(setup.period_ns));
    let control_thread = ControlThread::start(
        &cfg.sections.rt,
        LoopParts {
            bus,
            setup,
            sink,
            inputs: input_rx,
            stop: signals.flag(),
            status: Arc::clone(&status),
            stats: stats_writer,
            arm_on_start: cfg.sections.safety.arm_on_start,
        },
    )?;
    // Publishing (and logging the loop's transitions) happens here, off the real-time thread.
    let telemetry = Telemetry::start(publishers)?;
    tracing::info!(
        bus = %spec,
        rate_hz = control.rate_hz,
        surface = control.gains.surface.name(),
        prefix = names.prefix(),
        config_sha256 = %cfg.sources.sha256(),
        "balanced running"
    );
    let mut watchdog = Watchdog::start();
    let mut stats = StatsPublisher::start(
        stats_port,
        stats_reader,
        Duration::from_secs_f64(cfg.sections.ipc.stats_interval_ms * 1e-3),
    );

    let clock = MonotonicClock;
    loop {
        std::thread::sleep(SUPERVISION_PERIOD);
        commands.serve(&status, clock.now(), &cfg.sections.reference);
        config_topic.refresh();
        // The watchdog is fed only while the loop makes progress, so a stuck loop is restarted.
        watchdog.tick(stats.tick(clock.now()).cycles);
        if control_thread.is_finished() {
            break;
        }
    }

    // In reverse order; the control thread has ended already, telemetry drains its last events.
    watchdog.stop();
    let control_result = control_thread.stop();
    let (lost, frame_drops) = telemetry.stop();
    control_result?;
    // The loop ends only after a stop request has idled the drives; anything else is a failure
    // that systemd must see (Restart=on-failure).
    if !signals.requested() {
        return Err(RunError::EndedWithoutStop);
    }
    if lost > 0 {
        tracing::warn!(lost, "samples iceoryx2 could not take");
    }
    if frame_drops > 0 {
        tracing::warn!(
            frame_drops,
            "bus frames dropped on a full frame ring, not logged"
        );
    }
    stats.stop();
    Ok(())
}
