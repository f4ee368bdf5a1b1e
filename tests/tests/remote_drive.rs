//! Driving from another computer through the real engine: the daemon and the simulator on the
//! shm bus in the robot's iceoryx2 domain, `balanced-tunnel robot` there, and one
//! `balanced-tunnel viewer --drive` per laptop, each in a domain of its own, over Zenoh on
//! loopback with the shipped configurations and certificates of the shipped script (a second
//! and a third viewer of the same CA, and the rogue CA's). Commands are the unchanged
//! `balanced-monitor command …` (or the same requests from this test) against a laptop's
//! domain; what reached the daemon is read from its state samples, whose `input` records every
//! input the loop got.

mod remote_rig;

use std::collections::HashMap;
use std::process::ExitStatus;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use e2e::*;
use ipc_types::services::open_command_service;
use ipc_types::{
    CommandKind, CommandRequest, CommandResponse, LoopInput, Mode, ServiceNames, StateSample,
};
use remote_rig::*;

const ALICE: &str = "viewer-alice";
const BOB: &str = "viewer-bob";

/// `balanced-monitor --prefix PREFIX command ARGS…` in `domain`: its exit status and output.
fn monitor_in(domain: &Domain, prefix: &str, args: &[&str]) -> (ExitStatus, String) {
    monitor_command_with(prefix, args, domain.env())
}

/// A command that must be accepted.
fn accepted(domain: &Domain, prefix: &str, args: &[&str], logs: &dyn Fn() -> String) -> String {
    let (status, text) = monitor_in(domain, prefix, args);
    assert!(
        status.success() && text.contains("accepted"),
        "{args:?}: {status:?} {text}\n{}",
        logs()
    );
    text
}

/// A command that must be refused for want of an answer from the robot (exit 3).
fn unanswered(domain: &Domain, prefix: &str, args: &[&str]) -> String {
    let (status, text) = monitor_in(domain, prefix, args);
    assert_eq!(status.code(), Some(3), "{args:?}: {text}");
    assert!(
        text.contains("no answer from the robot"),
        "{args:?}: {text}"
    );
    text
}

/// A client of a laptop's command service, as `balanced-monitor command` but without starting
/// a process per request.
struct Client {
    _node: iceoryx2::node::Node<ipc_types::Svc>,
    client: iceoryx2::port::client::Client<ipc_types::Svc, CommandRequest, (), CommandResponse, ()>,
}

impl Client {
    fn new(domain: &Domain, prefix: &str) -> Self {
        let node = domain.node();
        let names = ServiceNames::new(prefix).unwrap();
        let client = open_command_service(&node, &names)
            .unwrap()
            .client_builder()
            .create()
            .unwrap();
        Self {
            _node: node,
            client,
        }
    }

    /// Sends a velocity request and waits up to `timeout` for its answer.
    fn velocity(&self, v: f64, omega: f64, timeout: Duration) -> Option<CommandResponse> {
        let pending = self
            .client
            .send_copy(CommandRequest {
                kind: CommandKind::SetVelocity.code(),
                v,
                omega,
                ..Default::default()
            })
            .ok()?;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(r)) = pending.receive() {
                return Some(*r.payload());
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        None
    }
}

/// The counts of the last `commands …` line of a tunnel's log (its totals at a clean stop).
fn counts(log: &str) -> HashMap<String, u64> {
    let line = log
        .lines()
        .rev()
        .find(|l| l.contains("received="))
        .unwrap_or_else(|| panic!("no command counts in the log:\n{log}"));
    line[line.find("received=").unwrap()..]
        .split_whitespace()
        .filter_map(|kv| kv.trim_end_matches(')').split_once('='))
        .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
        .collect()
}

/// Stops a tunnel with SIGTERM and returns its log.
fn stopped(mut tunnel: Proc) -> String {
    tunnel.signal(libc::SIGTERM);
    let status = tunnel.wait(Duration::from_secs(10));
    let log = tunnel.log();
    assert!(status.is_some_and(|s| s.success()), "{status:?}\n{log}");
    log
}

/// The inputs the loop got in the states of `[from_ns, to_ns]` (the samples' period starts).
fn inputs(states: &[StateSample], from_ns: u64, to_ns: u64) -> Vec<(LoopInput, f64)> {
    states
        .iter()
        .filter(|s| s.t_ns >= from_ns && s.t_ns <= to_ns && s.input != LoopInput::None.code())
        .map(|s| (LoopInput::try_from(s.input).unwrap(), s.input_v))
        .collect()
}

/// A viewer's laptop: its domain, its tunnel (`--drive`) and its Zenoh configuration.
fn laptop(rig: &Rig, name: &str, zenoh: &std::path::Path) -> (Domain, Proc) {
    let dir = &rig.system.dir;
    let domain = Domain::new(dir, name);
    let viewer = tunnel_with(
        &domain,
        "viewer",
        zenoh,
        &rig.system.name,
        dir.join(format!("tunnel-{name}.log")),
        &["--drive"],
    );
    (domain, viewer)
}

fn robot_tunnel(rig: &Rig, allow: &[&str]) -> Proc {
    let mut extra = Vec::new();
    for name in allow {
        extra.extend(["--drive-allow", name]);
    }
    tunnel_with(
        &rig.robot,
        "robot",
        &rig.secure.robot,
        &rig.system.name,
        rig.system.dir.join("tunnel-robot.log"),
        &extra,
    )
}

/// Waits for the robot's telemetry on a laptop: the link is up, and with it the robot's keys.
fn linked(domain: &Domain, rig: &Rig, viewer: &Proc) {
    let first = first_remote_state(domain, &rig.system.name, Duration::from_secs(20));
    assert!(first.is_some(), "nothing crossed in 20 s\n{}", viewer.log());
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[test]
fn an_allowed_viewer_arms_drives_and_stops_the_robot() {
    let rig = Rig::start_with(
        "drive-allowed",
        10,
        &[("arm_on_start = true", "arm_on_start = false".into())],
        Mode::Init,
    );
    let prefix = rig.system.name.clone();
    let alice = rig.secure.add_viewer(&rig.system.dir, ALICE);
    let robot_side = robot_tunnel(&rig, &[ALICE]);
    let (domain, viewer) = laptop(&rig, "alice", &alice);
    linked(&domain, &rig, &viewer);
    let logs = || {
        format!(
            "{}\n{}\n{}",
            rig.system.logs(),
            robot_side.log(),
            viewer.log()
        )
    };

    accepted(&domain, &prefix, &["arm"], &logs);
    assert!(
        rig.collector
            .wait_for_mode(Mode::Running, Duration::from_secs(10)),
        "not Running after an arm over the tunnel\n{}",
        logs()
    );
    let before = rig.collector.snapshot().states.last().unwrap().v_ref;
    accepted(&domain, &prefix, &["velocity", "0.3", "0"], &logs);
    assert!(
        rig.collector.wait_until(Duration::from_secs(5), |r| r
            .states
            .last()
            .is_some_and(|s| (s.v_ref - 0.3).abs() < 0.01)),
        "the reference did not reach 0.3 m/s (from {before})\n{}",
        logs()
    );
    let driven = rig.collector.snapshot();
    assert!(
        driven
            .states
            .iter()
            .any(|s| s.input == LoopInput::SetVelocity.code() && s.input_v == 0.3),
        "no SetVelocity 0.3 input"
    );

    // Key press to reference: each request a velocity of its own, found again in the input
    // of the period that took it.
    let client = Client::new(&domain, &prefix);
    let mut sent = Vec::new();
    let mut round_trip = Vec::new();
    let mut not_answered = Vec::new();
    for i in 0..100u32 {
        let v = 0.25 + 0.0005 * f64::from(i);
        let at = monotonic_ns();
        let answer = client.velocity(v, 0.0, Duration::from_secs(2));
        match answer {
            Some(a) if a.accepted == 1 => {
                round_trip.push((monotonic_ns() - at) as f64 * 1e-6);
                sent.push((v, at));
            }
            other => not_answered.push((v, other.map(|a| a.reason))),
        }
        // 50 to 60 ms apart, spread over the daemon's 10 ms command rounds rather than locked
        // to them by the previous answer.
        std::thread::sleep(Duration::from_micros(
            50_000 + (u64::from(i) * 3_701) % 10_000,
        ));
    }
    // A loaded machine may hold a request past the viewer's 500 ms (it is then answered "no
    // answer from the robot"); those are counted, not measured.
    assert!(
        not_answered.len() <= 5,
        "{} of 100 velocity requests not accepted: {not_answered:?}\n{}",
        not_answered.len(),
        logs()
    );
    std::thread::sleep(Duration::from_millis(100));
    let states = rig.collector.snapshot().states;
    let mut latency: Vec<f64> = sent
        .iter()
        .map(|(v, at)| {
            let s = states
                .iter()
                .find(|s| s.input == LoopInput::SetVelocity.code() && s.input_v == *v)
                .unwrap_or_else(|| panic!("velocity {v} never reached the loop"));
            s.t_ns.saturating_sub(*at) as f64 * 1e-6
        })
        .collect();
    latency.sort_by(f64::total_cmp);
    round_trip.sort_by(f64::total_cmp);
    eprintln!(
        "remote drive: command sent on the laptop -> the loop's period that took it: n={} p50 {:.2} ms p99 {:.2} ms max {:.2} ms; answer back on the laptop: p50 {:.2} ms p99 {:.2} ms; {} of 100 not answered",
        latency.len(),
        percentile(&latency, 0.5),
        percentile(&latency, 0.99),
        latency.last().unwrap(),
        percentile(&round_trip, 0.5),
        percentile(&round_trip, 0.99),
        not_answered.len()
    );

    accepted(&domain, &prefix, &["estop"], &logs);
    assert!(
        rig.collector
            .wait_for_mode(Mode::Disarmed, Duration::from_secs(5)),
        "not Disarmed after an e-stop over the tunnel"
    );
    let robot_log = stopped(robot_side);
    let viewer_log = stopped(viewer);
    let (robot, laptop) = (counts(&robot_log), counts(&viewer_log));
    eprintln!("remote drive: robot {robot:?}; laptop {laptop:?}");
    // arm, velocity, the velocities, e-stop: each accepted one counted on both sides, none
    // refused by the robot's tunnel.
    let carried = 3 + sent.len() as u64;
    assert!(robot["accepted"] >= carried, "{robot_log}");
    assert_eq!(laptop["accepted"], carried, "{viewer_log}");
    assert_eq!(
        robot["busy"] + robot["not_estop"] + robot["malformed"],
        0,
        "{robot_log}"
    );
}

#[test]
fn a_lost_link_brings_the_reference_to_rest_within_the_lease() {
    let rig = Rig::start_with("drive-lost", 11, &commands_reference(), Mode::Running);
    let prefix = rig.system.name.clone();
    let alice = rig.secure.add_viewer(&rig.system.dir, ALICE);
    let robot_side = robot_tunnel(&rig, &[ALICE]);
    let (domain, mut viewer) = laptop(&rig, "alice", &alice);
    linked(&domain, &rig, &viewer);

    // An operator holding 0.3 m/s: renewed every 50 ms.
    let v = 0.3;
    let renewing = Arc::new(AtomicBool::new(true));
    let renewed = Arc::new(AtomicU64::new(0));
    let loop_thread = {
        let (renewing, renewed) = (Arc::clone(&renewing), Arc::clone(&renewed));
        let client = Client::new(&domain, &prefix);
        std::thread::spawn(move || {
            // One request every 50 ms whatever the answers take; answers collected as they come.
            let mut pending = Vec::new();
            let mut next = Instant::now();
            while renewing.load(Ordering::Relaxed) {
                if Instant::now() >= next && pending.len() < 4 {
                    if let Ok(p) = client.client.send_copy(CommandRequest {
                        kind: CommandKind::SetVelocity.code(),
                        v,
                        ..Default::default()
                    }) {
                        pending.push((p, Instant::now()));
                    }
                    next += Duration::from_millis(50);
                }
                pending.retain(|(p, at)| match p.receive() {
                    Ok(Some(r)) => {
                        if r.payload().accepted == 1 {
                            renewed.fetch_add(1, Ordering::Relaxed);
                        }
                        false
                    }
                    _ => at.elapsed() < Duration::from_secs(1),
                });
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };
    assert!(
        rig.collector.wait_until(Duration::from_secs(10), |r| r
            .states
            .last()
            .is_some_and(|s| (s.v - v).abs() < 0.03)),
        "never reached {v} m/s ({} renewals accepted)\n{}\n{}",
        renewed.load(Ordering::Relaxed),
        robot_side.log(),
        viewer.log()
    );
    std::thread::sleep(Duration::from_millis(500));

    // The laptop's tunnel dies while the operator holds the key.
    viewer.signal(libc::SIGKILL);
    let killed = monotonic_ns();
    viewer.wait(Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(300));
    renewing.store(false, Ordering::Relaxed);
    loop_thread.join().unwrap();
    std::thread::sleep(Duration::from_secs(5));

    let states = rig.collector.snapshot().states;
    let config = rig.system.dir.join("paper.toml");
    let lease_s = f64::from(states.last().unwrap().lease_ms) * 1e-3;
    let configured = config_value(&config, "commands", "velocity_lease_ms").unwrap_or(500.0);
    assert_eq!(
        lease_s,
        configured * 1e-3,
        "the daemon's lease is not its configuration's"
    );
    let decel = config_value(&config, "health", "stop_decel_m_s2").unwrap_or(0.5);
    let bound_s = (lease_s + v / decel) * 1.1;
    let after: Vec<&StateSample> = states.iter().filter(|s| s.t_ns >= killed).collect();
    let since = |s: &StateSample| (s.t_ns - killed) as f64 * 1e-9;
    // From some period on to the end of the recording: the reference at rest, and the robot
    // below 0.02 m/s.
    let for_good = |moving: &dyn Fn(&StateSample) -> bool| {
        let last_moving = after.iter().rposition(|s| moving(s));
        let i = last_moving.map_or(0, |i| i + 1);
        after.get(i).map(|s| since(s))
    };
    let reference_s = for_good(&|s| s.v_ref != 0.0 || s.omega_ref != 0.0);
    let robot_s = for_good(&|s| s.v.abs() >= 0.02);
    let first_slow_s = after.iter().find(|s| s.v.abs() < 0.02).map(|s| since(s));
    let late_peak = after
        .iter()
        .filter(|s| since(s) > since(after.last().unwrap()) - 2.0)
        .map(|s| s.v.abs())
        .fold(0.0, f64::max);
    eprintln!(
        "remote drive: viewer's tunnel killed at {v} m/s: the reference at rest after {reference_s:.3?} s (lease {lease_s} s + v/a {:.2} s + 10 % = {bound_s:.2} s); the robot first below 0.02 m/s after {first_slow_s:.3?} s, below it for good after {robot_s:.3?} s, at most {late_peak:.3} m/s in the last 2 s of {:.1} s; {} renewals accepted before",
        v / decel,
        since(after.last().unwrap()),
        renewed.load(Ordering::Relaxed)
    );
    // What the daemon does: the reference at rest within the lease and the ramp.
    assert!(
        reference_s.is_some_and(|t| t <= bound_s),
        "the reference was not at rest {bound_s:.2} s after the link was lost"
    );
    // The stop is the lease's, and nothing renewed it after the link was lost.
    assert!(
        after
            .iter()
            .any(|s| s.lease == ipc_types::LeaseState::Expired.code()),
        "the lease never expired"
    );
    assert!(
        !after
            .iter()
            .skip_while(|s| s.lease != ipc_types::LeaseState::Expired.code())
            .any(|s| s.input == LoopInput::SetVelocity.code()),
        "a velocity reached the loop after the lease expired"
    );
    // What the robot does is the controller's (docs/daemon.md, "The velocity lease"): it tracks
    // the reference's pose, overshoots where the reference stopped by what it lagged and rolls
    // back, and the scenario's disturbances keep moving it a little at rest: printed, and
    // asserted by the lease's own test.
    assert!(
        after.last().is_some_and(|s| s.mode == Mode::Running.code()),
        "it stopped by the lease, balancing, not by a fault"
    );
    let robot_log = stopped(robot_side);
    assert!(counts(&robot_log)["stale"] == 0, "{robot_log}");
}

/// `key` of `[section]` in a daemon configuration, when the file has it.
fn config_value(config: &std::path::Path, section: &str, key: &str) -> Option<f64> {
    let text = std::fs::read_to_string(config).unwrap();
    let mut inside = false;
    for line in text.lines() {
        let line = line.split('#').next().unwrap().trim();
        if line.starts_with('[') {
            inside = line == format!("[{section}]");
        } else if let (true, Some((k, v))) = (inside, line.split_once('=')) {
            if k.trim() == key {
                return Some(v.trim().parse().unwrap());
            }
        }
    }
    None
}

#[test]
fn a_viewer_not_allowed_to_drive_only_stops_the_robot() {
    let rig = Rig::start("drive-denied", 12);
    let prefix = rig.system.name.clone();
    rig.secure.add_viewer(&rig.system.dir, ALICE);
    let bob = rig.secure.add_viewer(&rig.system.dir, BOB);
    let robot_side = robot_tunnel(&rig, &[ALICE]);
    let (domain, viewer) = laptop(&rig, "bob", &bob);
    // Bob is authenticated: he sees the telemetry.
    linked(&domain, &rig, &viewer);

    let from = monotonic_ns();
    for args in [
        &["arm"][..],
        &["disarm"],
        &["velocity", "0.1", "0"],
        &["velocity", "0", "0"],
    ] {
        unanswered(&domain, &prefix, args);
    }
    std::thread::sleep(Duration::from_millis(200));
    let to = monotonic_ns();
    let states = rig.collector.snapshot().states;
    let got = inputs(&states, from, to);
    assert!(got.is_empty(), "inputs reached the loop: {got:?}");
    assert_running_throughout(&states, &rig.system);

    // Stopping is always allowed.
    accepted(&domain, &prefix, &["estop"], &|| robot_side.log());
    assert!(
        rig.collector
            .wait_for_mode(Mode::Disarmed, Duration::from_secs(5)),
        "bob's e-stop did not stop the robot"
    );
    let states = rig.collector.snapshot().states;
    assert!(
        inputs(&states, to, monotonic_ns())
            .iter()
            .any(|(i, _)| *i == LoopInput::EStop),
        "no e-stop input"
    );
    let robot_log = stopped(robot_side);
    let viewer_log = stopped(viewer);
    let (robot, laptop) = (counts(&robot_log), counts(&viewer_log));
    eprintln!("remote drive, not allowed: robot {robot:?}; laptop {laptop:?}");
    // The robot's access control dropped Bob's commands before its tunnel saw them; his viewer
    // counted them unanswered.
    assert_eq!(
        (robot["received"], robot["accepted"]),
        (1, 1),
        "{robot_log}"
    );
    assert_eq!(
        (laptop["unanswered"], laptop["accepted"]),
        (4, 1),
        "{viewer_log}"
    );
}

/// No command reached the loop since `from` (200 ms for a late one), and it kept running.
fn nothing_reached_the_loop(rig: &Rig, from: u64) {
    std::thread::sleep(Duration::from_millis(200));
    let states = rig.collector.snapshot().states;
    let got = inputs(&states, from, monotonic_ns());
    assert!(got.is_empty(), "inputs reached the loop: {got:?}");
    assert_running_throughout(&states, &rig.system);
}

#[test]
fn with_nobody_allowed_nobody_commands_the_robot_not_even_an_e_stop() {
    let rig = Rig::start("drive-off", 13);
    let prefix = rig.system.name.clone();
    let robot_side = robot_tunnel(&rig, &[]);
    let (domain, viewer) = laptop(&rig, "laptop", &rig.secure.viewer);
    linked(&domain, &rig, &viewer);
    let from = monotonic_ns();
    for args in [&["arm"][..], &["velocity", "0.1", "0"], &["estop"]] {
        unanswered(&domain, &prefix, args);
    }
    nothing_reached_the_loop(&rig, from);
    let robot_log = stopped(robot_side);
    assert!(robot_log.contains("commands: none taken"), "{robot_log}");
    assert!(!robot_log.contains("received="), "{robot_log}");
    assert_eq!(counts(&stopped(viewer))["unanswered"], 3);
}

#[test]
fn a_rogue_certificate_gets_neither_telemetry_nor_commands() {
    let rig = Rig::start("drive-rogue", 14);
    let prefix = rig.system.name.clone();
    // Even named, a certificate of another CA does not get past the handshake.
    let robot_side = robot_tunnel(&rig, &[ALICE, "rogue"]);
    let rogue = rig.secure.viewer_with(
        &rig.system.dir,
        "rogue.json5",
        &[
            ("viewer.pem", "rogue.pem".into()),
            ("viewer.key", "rogue.key".into()),
        ],
    );
    let (domain, _viewer) = laptop(&rig, "rogue", &rogue);
    let first = first_remote_state(&domain, &prefix, Duration::from_secs(5));
    assert!(first.is_none(), "the rogue saw the telemetry");
    let from = monotonic_ns();
    for args in [&["estop"][..], &["arm"], &["velocity", "0.1", "0"]] {
        unanswered(&domain, &prefix, args);
    }
    nothing_reached_the_loop(&rig, from);
    let robot_log = stopped(robot_side);
    assert_eq!(counts(&robot_log)["received"], 0, "{robot_log}");
}

#[test]
fn a_flood_from_an_allowed_viewer_leaves_the_loop_and_the_telemetry_alone() {
    let rig = Rig::start("drive-flood", 15);
    let prefix = rig.system.name.clone();
    let alice = rig.secure.add_viewer(&rig.system.dir, ALICE);
    let bob = rig.secure.add_viewer(&rig.system.dir, BOB);
    let robot_side = robot_tunnel(&rig, &[ALICE]);
    let (alice_domain, alice_viewer) = laptop(&rig, "alice", &alice);
    let (bob_domain, bob_viewer) = laptop(&rig, "bob", &bob);
    linked(&alice_domain, &rig, &alice_viewer);
    linked(&bob_domain, &rig, &bob_viewer);
    // Alice's laptop is another computer: here it shares the robot's two cores, so what makes
    // the flood (her tunnel, this test's clients) runs at a lower priority, and the CPU it
    // takes is mostly not the robot's (nor Bob's laptop's).
    lower_priority(alice_viewer.child.id());

    // Bob's telemetry before the flood, for comparison.
    let before = record(&bob_domain, &rig.system.dir, &prefix, "bob-before", 3.0);
    let before_seqs: Vec<u64> = before.states.iter().map(|s| s.seq).collect();
    let (before_lost, before_expected) = missing(&before_seqs);

    // 10 kHz of velocity requests from 16 clients on Alice's laptop for 4 s.
    const CLIENTS: u32 = 16;
    const RATE_HZ: u32 = 10_000;
    let flooding = Duration::from_secs(4);
    let from = monotonic_ns();
    let answers: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let client = Client::new(&alice_domain, &prefix);
            std::thread::spawn(move || {
                // SAFETY: gettid has no preconditions.
                let tid = unsafe { libc::gettid() };
                set_nice(tid);
                flood(&client, RATE_HZ / CLIENTS, flooding)
            })
        })
        .collect();
    // Meanwhile Bob records the telemetry, and at the end stops the robot.
    std::thread::sleep(Duration::from_millis(300));
    let recorded = record(&bob_domain, &rig.system.dir, &prefix, "bob", 3.0);
    let floods: Vec<Flood> = answers.into_iter().map(|t| t.join().unwrap()).collect();
    let to = monotonic_ns();
    let stop_at = Instant::now();
    accepted(&bob_domain, &prefix, &["estop"], &|| robot_side.log());
    let stop_took = stop_at.elapsed();

    let states = rig.collector.snapshot().states;
    let flood_states: Vec<StateSample> = states
        .iter()
        .filter(|s| s.t_ns >= from && s.t_ns <= to)
        .copied()
        .collect();
    let seqs: Vec<u64> = flood_states.iter().map(|s| s.seq).collect();
    let (gaps, periods) = missing(&seqs);
    let velocities = inputs(&states, from, to)
        .iter()
        .filter(|(i, _)| *i == LoopInput::SetVelocity)
        .count();
    let bob_seqs: Vec<u64> = recorded.states.iter().map(|s| s.seq).collect();
    let (bob_lost, bob_expected) = missing(&bob_seqs);
    let total = floods.iter().fold(Flood::default(), |a, f| a.plus(f));
    let robot_log = stopped(robot_side);
    let robot = counts(&robot_log);
    let seconds = (to - from) as f64 * 1e-9;
    eprintln!(
        "remote drive, flood: {} requests in {seconds:.1} s ({:.0}/s): {} accepted, {} busy, {} other, {} unanswered; {velocities} reached the loop; daemon published {} of {periods} periods; Bob's laptop {} of {bob_expected} states (before the flood {} of {before_expected}); Bob's e-stop answered in {:.0} ms; robot {robot:?}",
        total.sent,
        total.sent as f64 / seconds,
        total.accepted,
        total.busy,
        total.other,
        total.unanswered,
        periods - gaps,
        bob_expected - bob_lost,
        before_expected - before_lost,
        stop_took.as_secs_f64() * 1e3
    );
    // Aimed at 10 kHz; what the laptop side makes of it on the shared cores is printed above.
    // A flood is what reaches the robot well past its budget (10 per 100 ms), most of it to be
    // refused there.
    let budget_s = (seconds / 0.1).ceil() * 10.0;
    assert!(
        robot["received"] as f64 >= 3.0 * budget_s,
        "no flood: the robot received {} requests in {seconds:.1} s (budget {budget_s})",
        robot["received"]
    );
    // The loop: every period published, Running throughout, at most the budget of commands.
    assert_eq!(gaps, 0, "the daemon missed {gaps} of {periods} periods");
    assert!(flood_states.iter().all(|s| s.mode == Mode::Running.code()));
    let budget = (seconds / 0.1).ceil() as usize * 10 + 10;
    assert!(
        velocities <= budget,
        "{velocities} velocity inputs in {seconds:.1} s"
    );
    // What reached the robot was mostly refused there, cheaply; what did not was answered
    // "no answer" by Alice's own viewer (her link was full).
    assert!(robot["busy"] * 2 > robot["received"], "{robot_log}");
    // Another viewer's telemetry went on: whatever Bob's laptop lost, its own tunnel dropped
    // at its inbox for want of CPU on these shared cores (logged one by one), none the robot.
    let bob_drops = stopped(bob_viewer)
        .matches("An arrival was dropped")
        .count() as u64;
    assert!(
        bob_expected >= 2500,
        "Bob's recording spans {bob_expected} periods"
    );
    assert!(
        bob_lost <= bob_drops,
        "Bob's laptop lost {bob_lost} of {bob_expected} states during the flood, its tunnel dropped {bob_drops} arrivals (before it: {before_lost} of {before_expected} lost)"
    );
    assert!(
        rig.collector
            .wait_for_mode(Mode::Disarmed, Duration::from_secs(5)),
        "Bob's e-stop did not stop the robot"
    );
}

/// Every thread of process `pid` at nice 10 (Linux's nice is per thread).
fn lower_priority(pid: u32) {
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        if let Ok(tid) = task.file_name().to_string_lossy().parse::<i32>() {
            set_nice(tid);
        }
    }
}

fn set_nice(tid: i32) {
    // SAFETY: setpriority on a thread id; a thread that has gone is an error, ignored.
    let _ = unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 10) };
}

#[derive(Default, Debug, Clone, Copy)]
struct Flood {
    sent: u64,
    accepted: u64,
    busy: u64,
    other: u64,
    unanswered: u64,
}

impl Flood {
    fn plus(self, o: &Flood) -> Flood {
        Flood {
            sent: self.sent + o.sent,
            accepted: self.accepted + o.accepted,
            busy: self.busy + o.busy,
            other: self.other + o.other,
            unanswered: self.unanswered + o.unanswered,
        }
    }
}

/// Velocity requests at `rate_hz` for `duration`, as many in flight as the client may have.
fn flood(client: &Client, rate_hz: u32, duration: Duration) -> Flood {
    let mut out = Flood::default();
    let mut pending = Vec::new();
    let start = Instant::now();
    let period = Duration::from_secs(1) / rate_hz;
    let mut next = start;
    while start.elapsed() < duration || !pending.is_empty() {
        if start.elapsed() < duration && Instant::now() >= next && pending.len() < 4 {
            let request = CommandRequest {
                kind: CommandKind::SetVelocity.code(),
                v: 0.1,
                ..Default::default()
            };
            if let Ok(p) = client.client.send_copy(request) {
                pending.push((p, Instant::now()));
                out.sent += 1;
                next += period;
            }
        }
        pending.retain(|(p, at)| match p.receive() {
            Ok(Some(r)) => {
                let r = *r.payload();
                if r.accepted == 1 {
                    out.accepted += 1;
                } else if r.reason.as_str().starts_with("busy") {
                    out.busy += 1;
                } else if r.reason.as_str().contains("no answer") {
                    out.unanswered += 1;
                } else {
                    out.other += 1;
                }
                false
            }
            _ if at.elapsed() > Duration::from_secs(3) => {
                out.unanswered += 1;
                false
            }
            _ => true,
        });
        std::thread::sleep(Duration::from_micros(100));
    }
    out
}
