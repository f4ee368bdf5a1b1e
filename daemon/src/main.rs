//! `balanced`: the real-time control daemon of the self-balancing robot.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use control::{ObserverKind, Surface};
use daemon::config::{BusLoad, DaemonConfig, LoadError};
use drivers::BusSpec;

#[derive(Parser)]
#[command(name = "balanced", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the control daemon until SIGTERM or SIGINT.
    Run {
        /// The configuration file (e.g. /etc/balanced/balanced.toml).
        #[arg(long)]
        config: PathBuf,
        /// The bus, overriding the configuration's bus.default: can:IFACE or shm:NAME.
        #[arg(long, value_parser = parse_bus)]
        bus: Option<BusSpec>,
    },
    /// Validate a configuration and check its gains: exit 0 when everything is stable, 2 otherwise.
    CheckConfig {
        /// The configuration file (e.g. deploy/config/paper.toml).
        file: PathBuf,
    },
    /// Check a robot on its stand, wheels free, before its first balance.
    ///
    /// Drives, IMU, wheel directions (turned by hand when asked), torque pulses; one table
    /// (docs/daemon.md, "Commissioning"). Exit 0 when every check passed, 1 when one failed,
    /// 2 when the configuration or the bus is refused, 130 when interrupted.
    Commission {
        /// The configuration file, with a [commission] section.
        #[arg(long)]
        config: PathBuf,
        /// The bus, overriding the configuration's bus.default: can:IFACE or shm:NAME.
        #[arg(long, value_parser = parse_bus)]
        bus: Option<BusSpec>,
    },
    /// Replay a recording through the control loop: `balanced-replay`, installed beside
    /// `balanced` (see `balanced-replay --help`).
    #[command(disable_help_flag = true)]
    Replay {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Identify the robot's parameters from a recording: `balanced-identify`, installed beside
    /// `balanced` (see `balanced-identify --help`).
    #[command(disable_help_flag = true)]
    Identify {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
}

/// `balanced SUB ARGS`: runs `PROGRAM ARGS` from the folder of this executable, or from PATH.
/// Replay and identification live in programs of their own so that the daemon links no MCAP
/// reader.
fn exec_beside(sub: &str, program: &str, args: Vec<std::ffi::OsString>) -> ExitCode {
    use std::os::unix::process::CommandExt;
    let beside = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join(program)))
        .filter(|p| p.is_file());
    let path = beside.unwrap_or_else(|| PathBuf::from(program));
    let e = std::process::Command::new(&path).args(args).exec();
    eprintln!(
        "error: balanced {sub} runs {}: {e} (install {program} beside balanced)",
        path.display()
    );
    ExitCode::from(EXIT_BAD_CONFIG)
}

fn commission(config: &Path, bus: Option<BusSpec>) -> ExitCode {
    init_logging();
    let cfg = match DaemonConfig::load(config) {
        Ok(cfg) => cfg,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_CONFIG);
        }
    };
    match daemon::commission::run(&cfg, bus, &mut std::io::stdout()) {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(e) => {
            let code = e.exit_code();
            eprintln!("error: {:#}", anyhow::Error::new(e));
            ExitCode::from(code)
        }
    }
}

/// Exit code for a configuration that must not be run.
const EXIT_BAD_CONFIG: u8 = 2;

fn check_config(file: &Path) -> ExitCode {
    let cfg = match DaemonConfig::load(file) {
        Ok(cfg) => cfg,
        Err(e) => {
            // The report says which channel is unstable and by how much: worth reading whole.
            if let LoadError::Unstable { report } = &e {
                print!("{report}");
            }
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_CONFIG);
        }
    };
    let control = &cfg.control;
    println!("{}: control rate {} Hz", file.display(), control.rate_hz);
    let gains = &control.gains;
    match gains.surface {
        Surface::Paper => println!("sliding surface: paper"),
        // The zero dynamics on the compensated surface are the paper's, with λ3 no smaller
        // (docs/compensated-surface.md §7), so the report below holds for it.
        Surface::Compensated => println!(
            "sliding surface: compensated, |theta*| <= {} rad, theta* filter {} rad/s, catch-up lean <= {} rad",
            gains.theta_star_max_rad, gains.theta_star_filter_rad_s, gains.catch_up_lean_max_rad
        ),
    }
    match gains.observer_kind() {
        ObserverKind::Ndo => println!(
            "observer: ndo (23), l1 = {:?}, l2 = {:?}",
            gains.l1, gains.l2
        ),
        ObserverKind::Gpi => println!(
            "observer: gpi, poles at -{} rad/s",
            gains.gpi_bandwidth_rad_s
        ),
    }
    print!("{}", cfg.gain_report);
    let load = cfg.bus_load;
    println!(
        "bus load: {} frames x {} bits = {:.0} us per cycle at {} bit/s, and {:.0} heartbeat and telemetry frames/s; {:.0} % of the bus at {} Hz",
        load.frames_per_cycle,
        BusLoad::BITS_PER_FRAME,
        load.cycle_time_us,
        cfg.sections.bus.bitrate,
        load.background_frames_per_s,
        load.load * 100.0,
        control.rate_hz
    );
    let ms = |ns: u64| ns as f64 * 1e-6;
    println!(
        "silence to zero torque at worst: sensor {:.1} ms, drive {:.1} ms",
        ms(cfg.worst_sensor_silence_to_zero_torque_ns()),
        ms(cfg.worst_drive_silence_to_zero_torque_ns())
    );
    let c = &cfg.sections.commands;
    let h = &cfg.sections.health;
    println!(
        "velocity commands: held {:.0} ms unless renewed, then at rest within {:.2} s from the \
         top speed (stop at {} m/s²); reached at {} m/s², {} rad/s²",
        c.velocity_lease_ms,
        c.velocity_lease_ms * 1e-3 + cfg.sections.reference.max_speed_m_s / h.stop_decel_m_s2,
        h.stop_decel_m_s2,
        c.accel_limit_m_s2,
        c.yaw_accel_limit_rad_s2
    );
    println!("gain check: stable");
    ExitCode::SUCCESS
}

fn parse_bus(text: &str) -> Result<BusSpec, String> {
    BusSpec::parse(text).map_err(|e| e.to_string())
}

/// Logs for journald when systemd started us (it adds time stamps and keeps levels), readable
/// lines with time stamps on a terminal. `RUST_LOG` filters (default `info`).
fn init_logging() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let under_systemd =
        std::env::var_os("JOURNAL_STREAM").is_some() || std::env::var_os("INVOCATION_ID").is_some();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if under_systemd {
        builder
            .with_ansi(false)
            .without_time()
            .with_target(false)
            .init();
    } else {
        builder
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .init();
    }
}

fn run(config: &Path, bus: Option<BusSpec>) -> ExitCode {
    init_logging();
    let cfg = match DaemonConfig::load(config) {
        Ok(cfg) => cfg,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(EXIT_BAD_CONFIG);
        }
    };
    match daemon::run::run(cfg, bus) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // With every cause below it, as each part words it.
            tracing::error!("{:#}", anyhow::Error::new(e));
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    match cli_docs::parse::<Cli>().command {
        Command::CheckConfig { file } => check_config(&file),
        Command::Run { config, bus } => run(&config, bus),
        Command::Commission { config, bus } => commission(&config, bus),
        Command::Replay { args } => exec_beside("replay", "balanced-replay", args),
        Command::Identify { args } => exec_beside("identify", "balanced-identify", args),
    }
}
