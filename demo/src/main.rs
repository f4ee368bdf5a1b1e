//! `balanced-demo`: one of the paper's cases run end to end in real time, the simulator, the
//! daemon and the logger as separate processes. Each is started once the one before it is up
//! (the simulator's ground truth on IPC, the daemon's first state sample, the logger attached
//! to every topic), the daemon is armed, and after the balancing time (or on SIGINT/SIGTERM)
//! everything is stopped, daemon first, leaving the log, the CSV and the figures behind.

mod children;
mod setup;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use drivers::BusSpec;
use ipc_types::services::{node, subscribe};
use ipc_types::{
    EventSample, LoopStatsSample, Mode, ObserverSample, ServiceNames, StateSample, Svc, Topic,
    TruthSample,
};

use children::Managed;
use setup::{find_config_dir, path_str, sibling, write_config, DemoCase, CIRCLE};

/// Run a paper case end to end: simulator, daemon and logger as separate processes.
#[derive(Parser)]
#[command(name = "balanced-demo", version, about)]
struct Cli {
    #[arg(long, value_enum, default_value = "circle")]
    case: DemoCase,
    /// shm (no setup needed) or can:IFACE (e.g. can:vcan0).
    #[arg(long, default_value = "shm")]
    bus: String,
    /// Seconds of balancing.
    #[arg(long, default_value_t = 40.0)]
    seconds: f64,
    /// Where the log, the CSV, the figures and the processes' logs go.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Folder with paper.toml, sim.toml and robot.toml (default: the source tree's deploy/config).
    #[arg(long)]
    config_dir: Option<PathBuf>,
    /// How the log is encoded: cdr (compact, ROS 2 CDR) or json (balanced-log --encoding).
    #[arg(long, default_value = "cdr", value_parser = ["cdr", "json"])]
    log_encoding: String,
}

/// How long each process has to come up (and the daemon to reach Running once armed).
const STARTUP_TIMEOUT: Duration = Duration::from_secs(15);
/// How often the demo looks at what it waits for.
const POLL: Duration = Duration::from_millis(20);

fn main() -> ExitCode {
    let cli = Cli::parse();
    if !(cli.seconds.is_finite() && cli.seconds > 0.0) {
        eprintln!(
            "error: --seconds must be a finite number > 0 (got {})",
            cli.seconds
        );
        return ExitCode::from(2);
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Polls `ready` until it yields, while every process in `watched` runs, for at most
/// [`STARTUP_TIMEOUT`]; a stop signal ends the wait too.
fn wait_for<T>(
    what: &str,
    stop: &AtomicBool,
    watched: &mut [&mut Managed],
    mut ready: impl FnMut() -> Option<T>,
) -> Result<T> {
    let deadline = Instant::now() + STARTUP_TIMEOUT;
    loop {
        if let Some(value) = ready() {
            return Ok(value);
        }
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted while waiting for {what}");
        }
        for m in watched.iter_mut() {
            if m.exited() {
                bail!(
                    "{} ended while the demo waited for {what}; see {}",
                    m.name,
                    m.log.display()
                );
            }
        }
        if Instant::now() >= deadline {
            let logs: Vec<String> = watched
                .iter()
                .map(|m| m.log.display().to_string())
                .collect();
            bail!(
                "no {what} within {STARTUP_TIMEOUT:?}; see {}",
                logs.join(", ")
            );
        }
        std::thread::sleep(POLL);
    }
}

/// Whether a sample of `T` has arrived, subscribing first once the service exists.
fn sample_arrived<T: Topic>(
    me: &iceoryx2::node::Node<Svc>,
    names: &ServiceNames,
    sub: &mut Option<iceoryx2::port::subscriber::Subscriber<Svc, T, ()>>,
) -> Option<()> {
    if sub.is_none() {
        *sub = subscribe::<T>(me, names).ok();
    }
    sub.as_ref()?.receive().ok().flatten().map(|_| ())
}

/// Whether the logger's log says it has attached to every topic of the run.
fn logger_attached(log: &Path, names: &ServiceNames) -> Option<()> {
    let text = std::fs::read_to_string(log).ok()?;
    let topics = [
        StateSample::service_name(names),
        ObserverSample::service_name(names),
        LoopStatsSample::service_name(names),
        EventSample::service_name(names),
        TruthSample::service_name(names),
    ];
    topics
        .iter()
        .all(|t| text.contains(&format!("balanced-log: attached /{t}")))
        .then_some(())
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

fn run(args: Cli) -> Result<()> {
    // `shm` is a bus of the demo's own; anything else is a bus like every program's `--bus`.
    let bus = match args.bus.as_str() {
        "shm" => BusSpec::Shm(format!("demo-{}", std::process::id())),
        other => BusSpec::parse(other)
            .map_err(|e| anyhow!("--bus: {e}; or --bus shm for a bus of the demo's own"))?,
    };
    if let BusSpec::Can(iface) = &bus {
        if !Path::new("/sys/class/net").join(iface).exists() {
            bail!(
                "CAN interface {iface} does not exist; create a virtual one (modprobe vcan; ip link add dev {iface} type vcan; ip link set up {iface}) or use --bus shm"
            );
        }
    }
    let bus = bus.to_string();
    // SIGINT/SIGTERM end the balancing early; the processes are stopped as at the end.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let config_dir = match args.config_dir {
        Some(d) => d,
        None => find_config_dir()?,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let out = args.out.canonicalize()?;
    let prefix = format!("demo-{}", std::process::id());
    let prefix_line = format!("prefix = \"{prefix}\"");
    let reference = args.case.reference();
    let daemon_cfg = write_config(
        &config_dir,
        &out,
        "paper.toml",
        // Armed by the demo once the logger records, so the log holds the whole run.
        &[
            ("prefix = \"balanced\"", &prefix_line),
            (CIRCLE, reference),
            ("arm_on_start = true", "arm_on_start = false"),
            (
                "stats_interval_ms = 200.0",
                "stats_interval_ms = 200.0\nrecorder_wait_ms = 10000.0",
            ),
        ],
    )?;
    let sim_cfg = write_config(
        &config_dir,
        &out,
        "sim.toml",
        &[("prefix = \"balanced\"", &prefix_line)],
    )?;
    std::fs::copy(config_dir.join("robot.toml"), out.join("robot.toml"))?;
    let mcap = out.join(format!("demo-{}.mcap", args.case.name()));
    let _ = std::fs::remove_file(&mcap);
    let (sim_exe, daemon_exe, logger_exe) = (
        sibling("balanced-sim")?,
        sibling("balanced")?,
        sibling("balanced-log")?,
    );

    println!(
        "balanced-demo: case {} on {bus}, {} s; logs and results in {}",
        args.case.name(),
        args.seconds,
        out.display()
    );
    let names = ServiceNames::new(&prefix)?;
    let me = node(&format!("balanced-demo-{}", std::process::id()))?;

    let mut sim = Managed::spawn(
        "balanced-sim",
        &sim_exe,
        &[
            "run",
            "--bus",
            &bus,
            "--config",
            path_str(&sim_cfg)?,
            "--scenario",
            args.case.name(),
        ],
        out.join("sim.log"),
    )?;
    // The simulator publishes its ground truth once its bus is open.
    let mut truth = None;
    wait_for(
        "the simulator's first sample",
        &stop,
        &mut [&mut sim],
        || sample_arrived::<TruthSample>(&me, &names, &mut truth),
    )?;
    drop(truth);

    let mut daemon = Managed::spawn(
        "balanced",
        &daemon_exe,
        &["run", "--config", path_str(&daemon_cfg)?, "--bus", &bus],
        out.join("daemon.log"),
    )?;
    // The daemon waits for a recorder before its first period (ipc.recorder_wait_ms), so
    // that the log holds the run from period 0 and replays.
    let mut logger = Managed::spawn(
        "balanced-log",
        &logger_exe,
        &[
            "--out",
            path_str(&mcap)?,
            "--prefix",
            &prefix,
            "--csv",
            path_str(&out.join("demo.csv"))?,
            "--encoding",
            &args.log_encoding,
        ],
        out.join("log.log"),
    )?;
    // The loop publishes a state every period from its first one on.
    let mut states = None;
    wait_for(
        "the daemon's first state",
        &stop,
        &mut [&mut sim, &mut daemon, &mut logger],
        || sample_arrived::<StateSample>(&me, &names, &mut states),
    )?;
    let states = states.context("the daemon's state subscription")?;

    let logger_log = logger.log.clone();
    wait_for(
        "the logger to attach to every topic",
        &stop,
        &mut [&mut sim, &mut daemon, &mut logger],
        || logger_attached(&logger_log, &names),
    )?;
    arm(&me, &names)?;

    let mut running_since: Option<Instant> = None;
    let mut last: Option<StateSample> = None;
    // (t_ns, x_e, y_e, δ_e) of every period balanced.
    let mut tail: Vec<(u64, f64, f64, f64)> = Vec::new();
    let mut last_print = Instant::now() - Duration::from_secs(1);
    let armed = Instant::now();
    let mut interrupted = false;
    loop {
        while let Ok(Some(s)) = states.receive() {
            if s.mode == Mode::Running.code() {
                running_since.get_or_insert_with(Instant::now);
                tail.push((s.t_ns, s.x_e, s.y_e, s.delta_e));
            }
            last = Some(*s);
        }
        let elapsed = running_since.map_or(0.0, |t| t.elapsed().as_secs_f64());
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(s) = last {
                let mode = Mode::try_from(s.mode).map_or("?", |m| m.name());
                println!(
                    "  t = {elapsed:5.1} s  {mode:<8}  x_e {:+.3} m  y_e {:+.3} m  δ_e {:+.3} rad  θ {:+.3} rad",
                    s.x_e, s.y_e, s.delta_e, s.theta
                );
            }
        }
        if elapsed >= args.seconds {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            println!("interrupted after {elapsed:.1} s of balancing");
            interrupted = true;
            break;
        }
        if running_since.is_none() && armed.elapsed() > STARTUP_TIMEOUT {
            eprintln!(
                "the daemon did not reach Running; see {}",
                daemon.log.display()
            );
            break;
        }
        if daemon.exited() || sim.exited() {
            eprintln!("a process ended early; see the logs in {}", out.display());
            break;
        }
        std::thread::sleep(POLL);
    }

    println!("stopping: daemon (drives idle), logger, simulator");
    let daemon_ok = daemon.stop();
    let logger_ok = logger.stop();
    let sim_ok = sim.stop();

    // The last 10 s by the daemon's own stamps, whatever the number of periods it ran in them.
    let end_ns = tail.last().map_or(0, |t| t.0);
    let last10: Vec<_> = tail
        .iter()
        .filter(|t| t.0 >= end_ns.saturating_sub(10_000_000_000))
        .collect();
    println!(
        "tracking, last 10 s: x_e RMS {:.4} m, y_e RMS {:.4} m, δ_e RMS {:.4} rad ({} periods)",
        rms(last10.iter().map(|t| t.1)),
        rms(last10.iter().map(|t| t.2)),
        rms(last10.iter().map(|t| t.3)),
        last10.len()
    );
    let figures = out.join("figures");
    let plotted = Command::new(&logger_exe)
        .args(["plot", path_str(&mcap)?, "--out", path_str(&figures)?])
        .stdout(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    println!("log:     {}", mcap.display());
    println!("csv:     {}", out.join("demo.csv").display());
    if plotted {
        println!("figures: {}", figures.display());
    } else {
        eprintln!("figures could not be rendered from {}", mcap.display());
    }
    if interrupted {
        bail!(
            "interrupted; the processes were stopped, the logs are in {}",
            out.display()
        );
    }
    if !(daemon_ok && logger_ok && sim_ok && plotted && running_since.is_some()) {
        bail!(
            "the demo did not finish cleanly; see the logs in {}",
            out.display()
        );
    }
    Ok(())
}

/// Sends the arm command and waits for the daemon's answer.
fn arm(me: &iceoryx2::node::Node<Svc>, names: &ServiceNames) -> Result<()> {
    let client = ipc_types::services::open_command_service(me, names)?
        .client_builder()
        .create()
        .map_err(|e| anyhow!("command client: {e:?}"))?;
    let pending = client
        .send_copy(ipc_types::CommandRequest {
            kind: ipc_types::CommandKind::Arm.code(),
            ..Default::default()
        })
        .map_err(|e| anyhow!("sending the arm command: {e:?}"))?;
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(answer)) = pending.receive() {
            if answer.accepted == 1 {
                return Ok(());
            }
            bail!("the daemon refused to arm: {}", answer.reason);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    bail!("no answer to the arm command")
}
