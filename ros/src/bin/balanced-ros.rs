//! `balanced-ros`: the robot in ROS 2 (docs/ros2.md). `run` attaches to the daemon's iceoryx2
//! services and publishes odometry, transforms, IMU, battery, joint states and diagnostics over
//! DDS or rmw_zenoh; with `[cmd_vel] enabled = true` it forwards `/cmd_vel` to the daemon's
//! velocity command. `check` validates the configuration the same way and exits.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_types::ServiceNames;
use ros_bridge::bridge::{Bridge, Note};
use ros_bridge::config::{BridgeConfig, Middleware};
use ros_bridge::convert::Stamper;
use ros_bridge::daemon::Daemon;
use ros_bridge::dds::DdsSide;
use ros_bridge::msg::Time;
use ros_bridge::zenoh_side::ZenohSide;
use ros_bridge::{Incoming, Inputs, Outputs};

/// The shipped place of the configuration.
const CONFIG: &str = "/etc/balanced/ros.toml";

#[derive(Parser, Debug)]
#[command(
    name = "balanced-ros",
    version,
    about = "The robot in ROS 2: its telemetry as topics, /cmd_vel as its velocity command"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the bridge until SIGTERM or SIGINT.
    Run {
        /// The bridge's configuration (deploy/config/ros.toml).
        #[arg(long, default_value = CONFIG)]
        config: PathBuf,
    },
    /// Validate the configuration and print what the bridge would do: exit 0 when it is
    /// acceptable, 2 otherwise.
    Check {
        #[arg(long, default_value = CONFIG)]
        config: PathBuf,
    },
}

/// A configuration the bridge refuses: exit status 2 (the unit does not restart it).
struct Refused(anyhow::Error);

fn main() -> ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match real_main() {
        Ok(()) => ExitCode::SUCCESS,
        Err(Ok(Refused(e))) => {
            eprintln!("balanced-ros: {e:#}");
            ExitCode::from(2)
        }
        Err(Err(e)) => {
            eprintln!("balanced-ros: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn load(path: &std::path::Path) -> Result<BridgeConfig, Result<Refused, anyhow::Error>> {
    BridgeConfig::load(path).map_err(|e| Ok(Refused(e.into())))
}

fn describe(config: &BridgeConfig) -> String {
    let b = &config.bridge;
    let cmd = &config.cmd_vel;
    format!(
        "{} domain {}, node {}{}{}, daemon prefix {:?}; /odom{} {} Hz, /imu {} Hz, /joint_states {} Hz, \
         /battery_state {} Hz, /diagnostics {} Hz; /{}: {}",
        match b.middleware {
            Middleware::Dds => "DDS",
            Middleware::Zenoh => "rmw_zenoh",
        },
        b.domain_id,
        b.namespace.trim_end_matches('/'),
        "/",
        b.node_name,
        b.prefix,
        if config.rates.publish_tf { " and /tf" } else { "" },
        config.rates.odom_hz,
        config.rates.imu_hz,
        config.rates.joint_states_hz,
        config.rates.battery_hz,
        config.rates.diagnostics_hz,
        cmd.topic,
        if cmd.enabled {
            format!(
                "{} → the daemon's velocity command at {} Hz, a zero after {} ms without one",
                if cmd.stamped { "TwistStamped" } else { "Twist" },
                cmd.forward_hz,
                cmd.timeout_ms
            )
        } else {
            "not subscribed (cmd_vel.enabled = false): ROS 2 cannot drive".into()
        }
    )
}

fn real_now() -> Time {
    let ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    Time::from_ns(ns)
}

fn real_main() -> Result<(), Result<Refused, anyhow::Error>> {
    let cli = cli_docs::parse::<Cli>();
    let (path, check_only) = match cli.command {
        Command::Run { config } => (config, false),
        Command::Check { config } => (config, true),
    };
    let config = load(&path)?;
    let names = ServiceNames::new(&config.bridge.prefix).map_err(|e| Ok(Refused(e.into())))?;
    if check_only {
        println!("{}: acceptable", path.display());
        println!("{}", describe(&config));
        return Ok(());
    }
    run(config, names).map_err(Err)
}

fn run(config: BridgeConfig, names: ServiceNames) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signals")?;
    }
    let daemon = Daemon::new(names).context("the daemon's iceoryx2 domain")?;
    match (config.bridge.middleware, config.bridge.zenoh_config.clone()) {
        (Middleware::Zenoh, Some(zenoh)) => {
            let side = ZenohSide::open(&config, &zenoh)?;
            serve(config, daemon, side, &stop)
        }
        _ => {
            let side = DdsSide::open(&config)?;
            serve(config, daemon, side, &stop)
        }
    }
}

/// The bridge's loop, the same for both middlewares.
fn serve(
    config: BridgeConfig,
    mut daemon: Daemon,
    mut side: impl Inputs + Outputs,
    stop: &AtomicBool,
) -> Result<()> {
    eprintln!("balanced-ros: {}", describe(&config));
    let mut bridge = Bridge::new(config, Instant::now());
    let mut notes = Vec::new();
    let mut incoming = Vec::new();
    let mut attached = false;
    let mut last_error: Option<String> = None;
    let mut geometry_logged = false;
    let mut next_summary = Instant::now() + Duration::from_secs(60);
    let mut summarized = bridge.counts();
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        let polled = daemon.poll(now);
        if daemon.attached() != attached {
            attached = daemon.attached();
            eprintln!(
                "balanced-ros: {}",
                if attached {
                    "attached to the daemon"
                } else {
                    "the daemon is gone: waiting for it"
                }
            );
        }
        if daemon.last_error != last_error {
            if let Some(e) = &daemon.last_error {
                eprintln!("balanced-ros: {e}");
            }
            last_error = daemon.last_error.clone();
        }
        bridge.take(polled, now, &mut notes);
        if !geometry_logged {
            if let Some(g) = bridge.geometry() {
                eprintln!(
                    "balanced-ros: wheels from the daemon's configuration: r = {} m, track = {} m",
                    g.wheel_radius, g.track
                );
                geometry_logged = true;
            }
        }
        side.take_cmd_vel(256, &mut incoming);
        let real = real_now();
        for m in incoming.drain(..) {
            let message = match m {
                Incoming::Twist(t, stamp) => Ok((t, stamp)),
                Incoming::Malformed(e) => Err(e),
            };
            bridge.cmd_vel(message, now, real, &mut notes);
        }
        if let Some((v, omega)) = bridge.forward(now, &mut notes) {
            if let Err(why) = daemon.set_velocity(v, omega) {
                bridge.not_sent(why, &mut notes);
            }
        }
        let stamper = Stamper {
            mono_now_ns: os::clock::monotonic_ns(),
            real_now_ns: real.ns(),
        };
        bridge.publish(&mut side, now, &stamper, &mut notes);
        for note in notes.drain(..) {
            log(&note);
        }
        if now >= next_summary {
            next_summary = now + Duration::from_secs(60);
            let c = bridge.counts();
            if c != summarized {
                eprintln!("balanced-ros: {c:?}");
                summarized = c;
            }
        }
        let wake = bridge.next_deadline(Instant::now(), Duration::from_millis(2));
        std::thread::sleep(wake.saturating_duration_since(Instant::now()));
    }
    eprintln!("balanced-ros: stopped: {:?}", bridge.counts());
    Ok(())
}

fn log(note: &Note) {
    match note {
        Note::Refused { why, detail } => eprintln!(
            "balanced-ros: /cmd_vel refused ({}): {detail} (further ones of this cause are counted, not logged)",
            why.name()
        ),
        Note::DaemonRefused { mode, reason } => eprintln!("balanced-ros: the daemon ({mode}) refused a velocity: {reason}"),
        Note::NotForwarded(why) => eprintln!("balanced-ros: a velocity was not forwarded: {why}"),
        Note::TimedOut => eprintln!("balanced-ros: /cmd_vel went quiet: sent a zero velocity"),
        Note::PublishFailed { topic, detail } => eprintln!("balanced-ros: /{topic}: {detail}"),
    }
}
