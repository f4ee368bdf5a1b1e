//! `balanced-tunnel`: the daemon's telemetry to another computer over Zenoh (docs/remote.md).
//!
//! `robot` runs beside the daemon and offers its telemetry; `viewer` runs on the laptop or base
//! station and puts it into that computer's iceoryx2, where `balanced-monitor` and
//! `balanced-log` attach as they do on the robot. `check` validates a Zenoh configuration.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_types::root::IpcRoot;
use ipc_types::ServiceNames;
use tunnel::link::{self, Change, Timing};
use tunnel::policy::{self, Role};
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

#[derive(Subcommand, Debug)]
enum Command {
    /// On the robot: offer the daemon's telemetry to the peers of the Zenoh configuration.
    Robot(Side),
    /// On the other computer: bring the robot's telemetry into this computer's iceoryx2.
    Viewer(Side),
    /// Check a Zenoh configuration for a side, print what the tunnel would bridge, and exit.
    Check {
        #[arg(long, value_enum)]
        role: Role,
        #[command(flatten)]
        side: Side,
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
    let cli = Cli::parse();
    let (role, side, check_only) = match cli.command {
        Command::Robot(side) => (Role::Robot, side, false),
        Command::Viewer(side) => (Role::Viewer, side, false),
        Command::Check { role, side } => (role, side, true),
    };
    let names = side
        .prefixes
        .iter()
        .map(|p| ServiceNames::new(p).with_context(|| format!("--prefix {p:?}")))
        .collect::<Result<Vec<_>>>()?;
    let zenoh = policy::load(&side.zenoh, role)?;
    let allowed = services::allow_list(&names);
    let root = IpcRoot::get()?;
    if check_only {
        println!("{}: acceptable for the {role:?} side", side.zenoh.display());
        println!("iceoryx2: {}", root.describe());
        println!("bridged: {}", allowed.join(", "));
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

    let mut link = link::open(root, zenoh, allowed.clone())?;
    eprintln!(
        "balanced-tunnel: {role:?} side on {}, bridging {}",
        root.describe(),
        allowed.join(", ")
    );
    let timing = Timing {
        propagate: Duration::from_micros(side.propagate_us),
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
    eprintln!(
        "balanced-tunnel: stopped ({} discoveries, {} failed; {} failed rounds)",
        report.discoveries, report.failed_discoveries, report.failed_propagations
    );
    Ok(())
}
