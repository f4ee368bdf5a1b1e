//! `balanced-tunnel`: the daemon's telemetry to another computer over Zenoh (docs/remote.md).
//!
//! `robot` runs beside the daemon and offers its telemetry; `viewer` runs on the laptop or base
//! station and puts it into that computer's iceoryx2, where `balanced-monitor` and
//! `balanced-log` attach as they do on the robot. With `viewer --drive` the laptop's command
//! service is forwarded to the robot, which takes commands only from the certificates named by
//! `robot --drive-allow`. `check` validates a Zenoh configuration.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_types::root::IpcRoot;
use ipc_types::ServiceNames;
use tunnel::drive::robot::Robot;
use tunnel::drive::viewer::Viewer;
use tunnel::drive::Log;
use tunnel::link::{self, Change, Timing};
use tunnel::policy::{self, Access, Role};
use tunnel::services::{self, Held};

#[derive(Parser, Debug)]
#[command(
    name = "balanced-tunnel",
    version,
    about = "The daemon's telemetry to another computer over Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Debug)]
struct Side {
    /// The Zenoh configuration (JSON5): endpoints, certificates, keys (deploy/tunnel/).
    #[arg(long)]
    zenoh: PathBuf,
    /// The daemon's service prefix (`ipc.prefix` of its configuration); once per robot on a viewer of a fleet.
    #[arg(long = "prefix", default_value = ipc_types::DEFAULT_PREFIX)]
    prefixes: Vec<String>,
    /// How often samples move, µs (the latency it adds is at most this).
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(100..=100_000))]
    propagate_us: u64,
    /// How often the services on both sides are looked for, ms.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(10..=10_000))]
    discover_ms: u64,
}

#[derive(clap::Args, Debug)]
struct RobotArgs {
    #[command(flatten)]
    side: Side,
    /// Take commands from the viewer certificate with this common name (repeatable): arm,
    /// disarm, e-stop and velocity from it, e-stops from every authenticated viewer. None
    /// named: no command at all.
    #[arg(long = "drive-allow", value_name = "COMMON_NAME")]
    drive_allow: Vec<String>,
}

#[derive(clap::Args, Debug)]
struct ViewerArgs {
    #[command(flatten)]
    side: Side,
    /// Serve the robots' command services on this computer and forward their requests (the
    /// robot decides whether this viewer's certificate may drive).
    #[arg(long)]
    drive: bool,
    /// How long the robot has to answer a forwarded command, ms.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(50..=1_900))]
    command_timeout_ms: u64,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// On the robot: offer the daemon's telemetry to the peers of the Zenoh configuration.
    Robot(RobotArgs),
    /// On the other computer: bring the robot's telemetry into this computer's iceoryx2.
    Viewer(ViewerArgs),
    /// Check a Zenoh configuration for a side, print what the tunnel would bridge, and exit.
    Check {
        #[arg(long, value_enum)]
        role: Role,
        #[command(flatten)]
        side: Side,
        /// As for `robot`: the certificates that may drive.
        #[arg(long = "drive-allow", value_name = "COMMON_NAME")]
        drive_allow: Vec<String>,
    },
}

fn main() -> ExitCode {
    tracing_init();
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("balanced-tunnel: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn tracing_init() {
    // Zenoh reports refused peers (a bad certificate, a wrong password) through `tracing`.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,zenoh_transport=info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

fn real_main() -> Result<()> {
    let cli = cli_docs::parse::<Cli>();
    let (role, side, drive_allow, viewer_drive, check_only) = match cli.command {
        Command::Robot(a) => (Role::Robot, a.side, a.drive_allow, None, false),
        Command::Viewer(a) => {
            let drive = a.drive.then(|| Duration::from_millis(a.command_timeout_ms));
            (Role::Viewer, a.side, Vec::new(), drive, false)
        }
        Command::Check {
            role,
            side,
            drive_allow,
        } => (role, side, drive_allow, None, true),
    };
    if role == Role::Viewer && !drive_allow.is_empty() {
        anyhow::bail!("--drive-allow is the robot's: a viewer takes no commands");
    }
    let names = side
        .prefixes
        .iter()
        .map(|p| ServiceNames::new(p).with_context(|| format!("--prefix {p:?}")))
        .collect::<Result<Vec<_>>>()?;
    let access = Access::drivers(&names, &drive_allow)?;
    let zenoh = policy::load(&side.zenoh, role, &access)?;
    if viewer_drive.is_some() {
        policy::commands_over_quic_only(&side.zenoh, &zenoh)?;
    }
    let allowed = services::allow_list(&names);
    let root = IpcRoot::get()?;
    let commands = describe_commands(role, &access, viewer_drive.is_some());
    if check_only {
        println!("{}: acceptable for the {role:?} side", side.zenoh.display());
        println!("iceoryx2: {}", root.describe());
        println!("bridged: {}", allowed.join(", "));
        println!("commands: {commands}");
        return Ok(());
    }

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signals")?;
    }

    // The viewer's copies of the services exist before the tunnel looks for them.
    let holder = match role {
        Role::Viewer => Some(ipc_types::services::node("balanced-tunnel-services")?),
        Role::Robot => None,
    };
    let _held = match &holder {
        Some(node) => names
            .iter()
            .map(|n| Held::create(node, n))
            .collect::<Result<Vec<_>, _>>()?,
        None => Vec::new(),
    };

    let session = link::session(zenoh)?;
    let log: Log = Arc::new(|line: String| eprintln!("balanced-tunnel: {line}"));
    let propagate = Duration::from_micros(side.propagate_us);
    let drive = match (role, viewer_drive) {
        (Role::Robot, _) if access.driving() => Some(Drive::Robot(Robot::start(
            &session,
            &names,
            Arc::clone(&log),
        )?)),
        (Role::Viewer, Some(timeout)) => Some(Drive::Viewer(Viewer::start(
            &session,
            &names,
            timeout,
            propagate,
            Arc::clone(&log),
        )?)),
        _ => None,
    };
    let mut link = link::open(root, session, allowed.clone())?;
    eprintln!(
        "balanced-tunnel: {role:?} side on {}, bridging {}; commands: {commands}",
        root.describe(),
        allowed.join(", ")
    );
    let timing = Timing {
        propagate,
        discover: Duration::from_millis(side.discover_ms),
    };
    let report = link::run(&mut link, timing, &stop, |change| match change {
        Change::Bridging => eprintln!("balanced-tunnel: bridging"),
        Change::Waiting => {
            eprintln!("balanced-tunnel: no service to bridge yet: the daemon's services do not exist here (is it running?)")
        }
        Change::DiscoveryFailed(e) => eprintln!("balanced-tunnel: discovery failed: {e}"),
        Change::PropagationFailed(e, n) => {
            eprintln!("balanced-tunnel: moving samples failed ({n} rounds in a row): {e}")
        }
    });
    let counts = match drive {
        Some(Drive::Robot(r)) => format!("; commands {}", r.stop()),
        Some(Drive::Viewer(v)) => format!("; commands {}", v.stop()),
        None => String::new(),
    };
    eprintln!(
        "balanced-tunnel: stopped ({} discoveries, {} failed; {} failed rounds{counts})",
        report.discoveries, report.failed_discoveries, report.failed_propagations
    );
    Ok(())
}

/// One side's command path.
enum Drive {
    Robot(Robot),
    Viewer(Viewer),
}

/// What this side does with commands, for its first log line and `check`.
fn describe_commands(role: Role, access: &Access, viewer_drive: bool) -> String {
    match role {
        Role::Robot if access.driving() => format!(
            "driving from {}, e-stop from every authenticated viewer",
            access.driver_names().join(", ")
        ),
        Role::Robot => "none taken (no --drive-allow)".into(),
        Role::Viewer if viewer_drive => "forwarded to the robot".into(),
        Role::Viewer => "not forwarded (no --drive)".into(),
    }
}
