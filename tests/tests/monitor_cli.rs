//! `balanced-monitor` against a real daemon: the documented command forms with the options
//! before or after the sub-command's arguments, and `--once` showing the last event every time
//! (it used to leave before the events service's history arrived, about 1 run in 10).

use std::process::{Command, Output};
use std::time::Duration;

use e2e::*;
use ipc_types::{Cause, Mode};

/// `--once` runs per check.
const ONCE_RUNS: usize = 30;
/// The daemon's loop-statistics interval in this test. `--once` has what it needs once a
/// loop-statistics sample arrives, which happens at the next publication, 0 to this long after
/// it attaches; the events history arrives some 10 to 20 ms after attaching. A short interval
/// makes "statistics first" likely (about 1 run in 4 at 50 ms without the wait, where the
/// default 200 ms gives 1 in 15), and the runs are spread over its phase.
const STATS_INTERVAL_MS: u64 = 50;

fn monitor(args: &[&str]) -> Output {
    Command::new(binary("balanced-monitor"))
        .args(args)
        .output()
        .expect("starting balanced-monitor")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn reaches(collector: &Collector, mode: Mode, daemon: &Proc) {
    assert!(
        collector.wait_for_mode(mode, Duration::from_secs(10)),
        "not {mode} within 10 s\n{}",
        daemon.log()
    );
}

/// Runs one command; asserts it was accepted and its answer names `kind`.
fn accepted(args: &[&str], kind: &str) {
    let out = monitor(args);
    assert!(
        out.status.success(),
        "{args:?}: exit {:?}\n{}",
        out.status.code(),
        text(&out)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with(&format!("{kind}: accepted")),
        "{args:?}: {stdout}"
    );
}

/// `--once` `runs` times, alternately as text and JSON; each must show the newest transition,
/// `from → to (cause)`, and agree with the state it shows.
fn once_shows_last_event(prefix: &str, from: &str, to: &str, cause: &str, runs: usize) {
    let want = format!("last event {from} → {to} ({cause})");
    for run in 0..runs {
        // Successive runs would otherwise stay in step with the statistics (each leaves just
        // after one arrives): start each at another point of the interval.
        let phase = (run as u64 * 7) % 30;
        std::thread::sleep(Duration::from_micros(phase * STATS_INTERVAL_MS * 1000 / 30));
        if run % 2 == 0 {
            let out = monitor(&["--once", "--prefix", prefix]);
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "run {run}: {}", text(&out));
            assert!(
                stdout.lines().any(|l| l.starts_with(&want)),
                "run {run} of {runs}: no {want:?} in\n{}",
                text(&out)
            );
            assert!(
                !out.stderr
                    .starts_with(b"balanced-monitor: the daemon's event history"),
                "run {run}: {}",
                text(&out)
            );
        } else {
            let out = monitor(&["--once", "--json", "--prefix", prefix]);
            assert!(out.status.success(), "run {run}: {}", text(&out));
            let snap: serde_json::Value =
                serde_json::from_slice(&out.stdout).expect("JSON snapshot");
            let event = &snap["last_event"];
            assert!(
                event["from_name"] == from
                    && event["to_name"] == to
                    && event["cause_name"] == cause
                    && snap["state"]["mode_name"] == to,
                "run {run} of {runs}: last_event {event} with mode {}",
                snap["state"]["mode_name"]
            );
        }
    }
}

#[test]
fn every_once_shows_the_last_event_and_documented_command_forms_work_either_way_round() {
    let System {
        name,
        dir: _dir,
        sim: _sim,
        daemon,
    } = System::start(
        "monitor_cli",
        None,
        "circle",
        &[(
            "stats_interval_ms = 200.0",
            format!("stats_interval_ms = {STATS_INTERVAL_MS}.0"),
        )],
        &[],
    );
    let collector = Collector::start(&name, Duration::from_secs(20));
    reaches(&collector, Mode::Running, &daemon);
    std::thread::sleep(Duration::from_millis(500));

    // Running for a while: the last transition is long past when each monitor attaches.
    once_shows_last_event(&name, "Arming", "Running", "Armed", ONCE_RUNS);

    // docs/monitoring.md's order: the options after the sub-command and its arguments.
    accepted(
        &[
            "command",
            "velocity",
            "0.1",
            "-0.05",
            "--prefix",
            &name,
            "--timeout-ms",
            "3000",
        ],
        "SetVelocity",
    );
    // The other order: options first, the global --prefix before `command` too.
    accepted(
        &[
            "--prefix",
            &name,
            "command",
            "--timeout-ms",
            "3000",
            "velocity",
            "0.2",
            "0.1",
        ],
        "SetVelocity",
    );
    accepted(
        &[
            "command",
            "--timeout-ms",
            "3000",
            "velocity",
            "--prefix",
            &name,
            "0",
            "0",
        ],
        "SetVelocity",
    );
    accepted(
        &[
            "command",
            "disarm",
            "--timeout-ms",
            "3000",
            "--prefix",
            &name,
        ],
        "Disarm",
    );
    reaches(&collector, Mode::Disarmed, &daemon);
    // Exactly as the docs write it.
    accepted(
        &["command", "arm", "--prefix", &name, "--timeout-ms", "3000"],
        "Arm",
    );
    reaches(&collector, Mode::Running, &daemon);
    accepted(
        &[
            "command",
            "--timeout-ms",
            "3000",
            "--prefix",
            &name,
            "estop",
        ],
        "EStop",
    );
    reaches(&collector, Mode::Disarmed, &daemon);

    // The newest transition is now the e-stop's; the monitors show that one, not an older one.
    std::thread::sleep(Duration::from_millis(200));
    let rec = collector.snapshot();
    let last = rec
        .events
        .last()
        .expect("the daemon published its transitions");
    let mode = |code: u8| Mode::try_from(code).unwrap().name();
    let cause = Cause::try_from(last.cause).unwrap();
    assert_eq!(cause, Cause::EStop, "{last:?}");
    once_shows_last_event(&name, mode(last.from), mode(last.to), cause.name(), 6);
}

#[test]
fn a_bad_timeout_is_a_usage_error_naming_the_option_in_either_place() {
    for args in [
        &["command", "arm", "--timeout-ms", "soon"][..],
        &["command", "--timeout-ms", "soon", "arm"][..],
        &["command", "velocity", "0", "0", "--timeout-ms", "3.5"][..],
    ] {
        let out = monitor(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        assert!(
            text(&out).contains("--timeout-ms"),
            "{args:?}: {}",
            text(&out)
        );
    }
}
