//! balanced-monitor: a live terminal view of a running balanced daemon, and its command client.
//!
//! Exit codes: 0 success (command accepted), 1 no daemon / error, 2 usage (or `drive` without a
//! terminal), 3 command rejected.

use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_types::{CommandKind, Mode, DEFAULT_PREFIX};
use monitor::drive::options::DriveArgs;
use monitor::live::{render_text, Monitor};
use monitor::{command, MonitorError};

#[derive(Parser, Debug)]
#[command(
    name = "balanced-monitor",
    version,
    about = "Live view of a running balanced daemon; `command` sends it a command, `drive` drives it"
)]
struct Cli {
    /// Instance prefix of the daemon's services (its config's ipc.prefix).
    #[arg(long, global = true, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Print one snapshot and exit (waits up to 3 s for a state and a loop-statistics sample
    /// and for the event history up to the current mode).
    #[arg(long)]
    once: bool,
    /// With --once: print the snapshot as JSON.
    #[arg(long, requires = "once")]
    json: bool,
    /// Refresh interval of the live view, ms.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(20..=10_000))]
    interval_ms: u64,
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Send a command to the daemon and print its answer (exit 0 accepted, 3 rejected, 1 no daemon).
    Command {
        #[command(subcommand)]
        what: What,
        /// How long to wait for the answer, ms. Global, so that it goes before or after the
        /// sub-command's arguments (`command arm --timeout-ms 500`, as the docs write it).
        #[arg(long, global = true, default_value_t = 2000)]
        timeout_ms: u64,
    },
    /// Drive the robot from the keyboard (a terminal) or a gamepad (--gamepad), at most 20
    /// velocity commands a second while asked to move (docs/teleop.md).
    Drive(DriveArgs),
}

#[derive(Subcommand, Debug)]
enum What {
    /// Arm the drives and start balancing (also clears a fault).
    Arm,
    /// Zero torque, drives idle.
    Disarm,
    /// Zero torque, drives e-stopped and idle.
    Estop,
    /// Track the reference velocity V (m/s) and yaw rate OMEGA (rad/s) from now on.
    Velocity {
        #[arg(allow_negative_numbers = true)]
        v: f64,
        #[arg(allow_negative_numbers = true)]
        omega: f64,
    },
}

/// How long `--once` waits for the essential samples and the event history.
const ONCE_TIMEOUT: Duration = Duration::from_secs(3);

fn main() -> ExitCode {
    let cli = cli_docs::parse::<Cli>();
    let result = match &cli.command {
        Some(Cmd::Command { what, timeout_ms }) => run_command(&cli.prefix, what, *timeout_ms),
        Some(Cmd::Drive(args)) => monitor::drive::run::run(&cli.prefix, args),
        None if cli.once => once(&cli.prefix, cli.json),
        None => live(&cli.prefix, Duration::from_millis(cli.interval_ms)),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // A closed stderr (a hung-up terminal) is no reason to panic.
            let _ = writeln!(std::io::stderr(), "balanced-monitor: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run_command(prefix: &str, what: &What, timeout_ms: u64) -> Result<ExitCode> {
    let req = match *what {
        What::Arm => command::request(CommandKind::Arm, 0.0, 0.0),
        What::Disarm => command::request(CommandKind::Disarm, 0.0, 0.0),
        What::Estop => command::request(CommandKind::EStop, 0.0, 0.0),
        What::Velocity { v, omega } => command::request(CommandKind::SetVelocity, v, omega),
    };
    let kind = CommandKind::try_from(req.kind).map_or("?", |k| k.name());
    let answer = command::send(prefix, req, Duration::from_millis(timeout_ms))?;
    let mode = Mode::try_from(answer.mode).map_or("unknown", |m| m.name());
    if answer.accepted == 1 {
        println!("{kind}: accepted ({mode}): {}", answer.reason);
        Ok(ExitCode::SUCCESS)
    } else {
        println!("{kind}: rejected ({mode}): {}", answer.reason);
        Ok(ExitCode::from(3))
    }
}

fn once(prefix: &str, json: bool) -> Result<ExitCode> {
    let mut monitor = Monitor::attach(prefix)?;
    let started = Instant::now();
    let deadline = started + ONCE_TIMEOUT;
    loop {
        monitor.refresh()?;
        // Everything attached, or at least state and loop statistics once the others had a
        // fair chance (a stalled simulator must not hide the daemon); and the event history
        // up to the state's mode, unless the daemon is gone and will deliver none.
        let samples = monitor.has_all_attached()
            || (monitor.has_essentials() && started.elapsed() >= ONCE_TIMEOUT / 3);
        if samples && (monitor.has_event_history() || monitor.daemon_gone()) {
            break;
        }
        if Instant::now() >= deadline {
            if !monitor.has_essentials() {
                return Err(MonitorError::NotRunning {
                    prefix: prefix.to_string(),
                })
                .context("no state and loop-statistics sample within 3 s");
            }
            if !monitor.has_event_history() {
                eprintln!(
                    "balanced-monitor: the daemon's event history did not arrive within 3 s: \
                     the last event and last fault may be missing"
                );
            }
            break;
        }
        monitor.retry_missing()?;
        std::thread::sleep(Duration::from_millis(10));
    }
    let snapshot = monitor.snapshot();
    if json {
        println!("{}", serde_json::to_string_pretty(&snapshot)?);
    } else {
        print!("{}", render_text(&snapshot));
    }
    Ok(ExitCode::SUCCESS)
}

fn live(prefix: &str, interval: Duration) -> Result<ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signals")?;
    }
    let mut monitor = Monitor::attach(prefix)?;
    let mut last_retry = Instant::now();
    let mut out = std::io::stdout();
    write!(out, "\x1b[2J")?;
    while !stop.load(Ordering::Relaxed) {
        monitor.refresh()?;
        if last_retry.elapsed() >= Duration::from_secs(1) {
            last_retry = Instant::now();
            monitor.cleanup_dead_nodes();
            monitor.retry_missing()?;
        }
        let text = render_text(&monitor.snapshot());
        // Home, draw, clear what is left of the previous frame: no flicker.
        write!(out, "\x1b[H{}\x1b[J", text.replace('\n', "\x1b[K\n"))?;
        writeln!(out, "(refresh {} ms · Ctrl-C quits)", interval.as_millis())?;
        out.flush()?;
        std::thread::sleep(interval);
    }
    writeln!(out)?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command_of(args: &[&str]) -> (String, What, u64) {
        let cli =
            Cli::try_parse_from(std::iter::once("balanced-monitor").chain(args.iter().copied()))
                .unwrap_or_else(|e| panic!("{args:?}: {e}"));
        match cli.command {
            Some(Cmd::Command { what, timeout_ms }) => (cli.prefix, what, timeout_ms),
            _ => panic!("{args:?}: no command"),
        }
    }

    #[test]
    fn command_options_go_before_or_after_the_sub_commands_arguments() {
        for args in [
            &["command", "arm", "--timeout-ms", "750", "--prefix", "p"][..],
            &["command", "--timeout-ms", "750", "arm", "--prefix", "p"][..],
            &["--prefix", "p", "command", "--timeout-ms", "750", "arm"][..],
            &["command", "--prefix", "p", "arm", "--timeout-ms", "750"][..],
        ] {
            let (prefix, what, timeout) = command_of(args);
            assert!(matches!(what, What::Arm), "{args:?}: {what:?}");
            assert_eq!((prefix.as_str(), timeout), ("p", 750), "{args:?}");
        }
        for args in [
            &["command", "velocity", "0.2", "-0.1", "--timeout-ms", "90"][..],
            &["command", "velocity", "--timeout-ms", "90", "0.2", "-0.1"][..],
            &["command", "--timeout-ms", "90", "velocity", "0.2", "-0.1"][..],
        ] {
            let (_, what, timeout) = command_of(args);
            assert!(
                matches!(what, What::Velocity { v, omega } if v == 0.2 && omega == -0.1),
                "{args:?}: {what:?}"
            );
            assert_eq!(timeout, 90, "{args:?}");
        }
        let (prefix, what, timeout) = command_of(&["command", "estop"]);
        assert!(matches!(what, What::Estop));
        assert_eq!((prefix.as_str(), timeout), (DEFAULT_PREFIX, 2000));
    }
}
