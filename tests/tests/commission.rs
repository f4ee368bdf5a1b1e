//! `balanced commission` against `balanced-sim run --stand` on the test's own shm bus: the
//! test plays the operator (when commission prints its ACTION line, it writes the hand turn to
//! the simulator's standard input) and listens on the bus itself. A correct configuration
//! passes every row; each wrong setting is caught and named in its own row; SIGINT, SIGHUP or
//! SIGQUIT during the torque pulse leaves both drives idle, as their heartbeats show; a daemon
//! already running with the configuration's prefix refuses commissioning (exit 2).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use drivers::{AxisState, BusSpec, CanBus, Message, NodeMap};
use e2e::*;

/// Every frame on the bus, with when the test took it.
struct Listener {
    heard: Arc<Mutex<Vec<(Instant, Message)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Listener {
    fn start(bus: &str) -> Self {
        let map = NodeMap::default();
        let mut endpoint = BusSpec::parse(bus)
            .unwrap()
            .open(
                &format!("e2e-listener-{}", std::process::id()),
                &map.controller_rx_ids(),
            )
            .expect("the listener joins the bus");
        let heard = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (h, s) = (Arc::clone(&heard), Arc::clone(&stop));
        let thread = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                while let Ok(Some(f)) = endpoint.try_recv() {
                    if let Ok(m) = Message::decode(&f, &map) {
                        h.lock().unwrap().push((Instant::now(), m));
                    }
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        Self {
            heard,
            stop,
            thread: Some(thread),
        }
    }

    fn wait_until(&self, timeout: Duration, pred: impl Fn(&[(Instant, Message)]) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if pred(&self.heard.lock().unwrap()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    fn heard(&self) -> Vec<(Instant, Message)> {
        self.heard.lock().unwrap().clone()
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn heartbeat_of(m: &Message, n: u8) -> Option<AxisState> {
    match m {
        Message::Heartbeat {
            node, axis_state, ..
        } if node.get() == n => Some(*axis_state),
        _ => None,
    }
}

/// The simulator on its stand (standard input piped: the operator's hand) and the test's
/// configurations.
struct Bench {
    dir: PathBuf,
    bus: String,
    daemon_cfg: PathBuf,
    sim: Proc,
    hands: ChildStdin,
    listener: Listener,
}

impl Bench {
    fn start(
        test: &str,
        daemon_subs: &[(&str, String)],
        sim_subs: &[(&str, String)],
        sim_args: &[&str],
    ) -> Self {
        let name = unique(test);
        let dir = scratch(test);
        let prefix = ("prefix = \"balanced\"", format!("prefix = \"{name}\""));
        let mut subs = vec![prefix.clone()];
        subs.extend(daemon_subs.iter().cloned());
        let daemon_cfg = config(&dir, "paper.toml", &subs);
        let mut subs = vec![prefix];
        subs.extend(sim_subs.iter().cloned());
        let sim_cfg = config(&dir, "sim.toml", &subs);
        let bus = shm_bus_of(&name);
        let mut args = vec![
            "run",
            "--bus",
            &bus,
            "--config",
            sim_cfg.to_str().unwrap(),
            "--stand",
        ];
        args.extend_from_slice(sim_args);
        let log = dir.join("sim.log");
        let mut child = os::child::logged_command(&binary("balanced-sim"), &args, &log)
            .unwrap()
            .env("RUST_LOG", "info")
            .stdin(Stdio::piped())
            .spawn()
            .expect("starting balanced-sim");
        let hands = child.stdin.take().unwrap();
        let sim = Proc {
            name: "balanced-sim",
            child,
            log,
        };
        let listener = Listener::start(&bus);
        // The drives are up once both heartbeats are on the bus.
        let up = listener.wait_until(Duration::from_secs(20), |h| {
            (0..2).all(|n| h.iter().any(|(_, m)| heartbeat_of(m, n).is_some()))
        });
        assert!(up, "the simulator's drives never spoke\n{}", sim.log());
        Self {
            dir,
            bus,
            daemon_cfg,
            sim,
            hands,
            listener,
        }
    }
}

/// What one `balanced commission` printed, and how it ended.
struct Run {
    status: Option<ExitStatus>,
    stdout: String,
    log: String,
}

impl Run {
    fn row(&self, check: &str) -> &str {
        self.stdout
            .lines()
            .find(|l| l.starts_with(check))
            .unwrap_or_else(|| panic!("no row {check:?}\n{}", self.stdout))
    }

    fn code(&self) -> Option<i32> {
        self.status.and_then(|s| s.code())
    }

    fn failing_rows(&self) -> Vec<&str> {
        self.stdout
            .lines()
            .filter(|l| matches!(verdict(l), Some("FAIL" | "NOT CHECKED")))
            .collect()
    }
}

/// The result column of a table row.
fn verdict(row: &str) -> Option<&str> {
    row.split(" | ").nth(3).map(str::trim)
}

/// Runs commission with `config`; on every ACTION line turns that wheel forward through the
/// simulator's stdin; `on_line` sees every line and the child (to signal it).
fn commission(
    bench: &mut Bench,
    config: &Path,
    mut on_line: impl FnMut(&str, &Proc),
    limit: Duration,
) -> Run {
    let log = bench.dir.join("commission.log");
    let mut command = os::child::logged_command(
        &binary("balanced"),
        &[
            "commission",
            "--config",
            config.to_str().unwrap(),
            "--bus",
            &bench.bus,
        ],
        &log,
    )
    .unwrap();
    let mut child = command
        .stdout(Stdio::piped())
        .spawn()
        .expect("starting balanced commission");
    let stdout = child.stdout.take().unwrap();
    let mut proc = Proc {
        name: "balanced commission",
        child,
        log,
    };
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    let deadline = Instant::now() + limit;
    let mut text = String::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => {
                if let Some(rest) = line.strip_prefix("ACTION: turn the ") {
                    let wheel = rest.split_whitespace().next().unwrap();
                    assert!(rest.starts_with(&format!("{wheel} wheel forward by hand")));
                    writeln!(bench.hands, "turn {wheel} forward").unwrap();
                    bench.hands.flush().unwrap();
                }
                on_line(&line, &proc);
                text.push_str(&line);
                text.push('\n');
            }
            Err(RecvTimeoutError::Disconnected) => break,
            Err(RecvTimeoutError::Timeout) => break,
        }
    }
    let status =
        proc.wait(deadline.saturating_duration_since(Instant::now()) + Duration::from_secs(2));
    let run = Run {
        status,
        stdout: text,
        log: proc.log(),
    };
    println!("{}{}", run.stdout, run.log);
    run
}

fn run_with(
    test: &str,
    daemon_subs: &[(&str, String)],
    sim_subs: &[(&str, String)],
    sim_args: &[&str],
) -> (Bench, Run) {
    let mut bench = Bench::start(test, daemon_subs, sim_subs, sim_args);
    let cfg = bench.daemon_cfg.clone();
    let run = commission(&mut bench, &cfg, |_, _| {}, Duration::from_secs(40));
    (bench, run)
}

/// Exit 1 and exactly the rows `checks` fail, each naming `change`.
fn only_these_fail(run: &Run, bench: &Bench, fails: &[(&str, &str)]) {
    assert_eq!(run.code(), Some(1), "{}\n{}", run.stdout, bench.sim.log());
    let failing = run.failing_rows();
    assert_eq!(failing.len(), fails.len(), "{}", run.stdout);
    for (check, change) in fails {
        let row = run.row(check);
        assert!(
            verdict(row) == Some("FAIL") && row.contains(change),
            "{check}: {change:?} not in {row:?}"
        );
    }
    assert!(
        run.stdout.contains("drives: right Idle, left Idle"),
        "{}",
        run.stdout
    );
}

#[test]
fn a_correct_configuration_passes_every_row() {
    let (bench, run) = run_with("commission-ok", &[], &[], &[]);
    assert_eq!(run.code(), Some(0), "{}\n{}", run.stdout, bench.sim.log());
    assert!(run.failing_rows().is_empty(), "{}", run.stdout);
    assert!(run
        .stdout
        .contains("17 checks: 17 pass, 0 FAIL, 0 not checked"));
    assert!(run.stdout.contains("drives: right Idle, left Idle"));
    // Both hands were asked for, with the machine-readable prefix.
    let asks = run
        .stdout
        .lines()
        .filter(|l| l.starts_with("ACTION: "))
        .count();
    assert_eq!(asks, 2, "{}", run.stdout);
}

#[test]
fn a_flipped_right_direction_is_caught_by_the_hand() {
    let (bench, run) = run_with(
        "commission-direction",
        &[("right_direction = 1", "right_direction = -1".into())],
        &[],
        &[],
    );
    // The pulse alone passes: torque and encoder flip together.
    only_these_fail(
        &run,
        &bench,
        &[(
            "right wheel direction (turned by hand)",
            "drives.right_direction = 1",
        )],
    );
}

#[test]
fn a_wrong_gear_ratio_is_caught_by_the_pulse() {
    let (bench, run) = run_with(
        "commission-gear",
        &[("gear_ratio = 1.0", "gear_ratio = 2.0".into())],
        &[],
        &[],
    );
    only_these_fail(
        &run,
        &bench,
        &[
            ("right wheel torque pulse: τ/Jr", "drives.gear_ratio = "),
            ("left wheel torque pulse: τ/Jr", "drives.gear_ratio = "),
        ],
    );
    // The ratio it suggests is the simulator's 1.0, within what the fit of a pulse sampled by a
    // loaded machine gives (0.97–1.00 seen).
    for check in [
        "right wheel torque pulse: τ/Jr",
        "left wheel torque pulse: τ/Jr",
    ] {
        let row = run.row(check);
        let suggested: f64 = row
            .split("drives.gear_ratio = ")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{check}: no suggested ratio in {row:?}"));
        assert!((suggested - 1.0).abs() <= 0.05, "{check}: {row}");
    }
}

#[test]
fn a_silent_imu_is_caught() {
    let (bench, run) = run_with(
        "commission-imu-silent",
        &[],
        &[],
        &["--silence", "imu", "--silence-after", "0"],
    );
    only_these_fail(
        &run,
        &bench,
        &[
            ("IMU frames 0x100 (pitch)", "none received"),
            ("IMU frames 0x101 (yaw)", "none received"),
            ("IMU pitch at rest", "none received"),
            ("IMU pitch rate at rest", "none received"),
            ("IMU yaw rate at rest", "none received"),
        ],
    );
}

#[test]
fn a_flipped_imu_sign_is_caught() {
    let (bench, run) = run_with(
        "commission-imu-sign",
        &[("pitch_sign = 1", "pitch_sign = -1".into())],
        &[],
        &[],
    );
    only_these_fail(&run, &bench, &[("IMU pitch at rest", "imu.pitch_sign = 1")]);
}

#[test]
fn sigint_during_the_torque_pulse_leaves_both_drives_idle() {
    signal_during_the_pulse("commission-sigint", libc::SIGINT);
}

/// A dropped ssh link (SIGHUP) or Ctrl-\ (SIGQUIT): their default actions kill with torque on.
#[test]
fn sighup_or_sigquit_during_the_torque_pulse_leaves_both_drives_idle() {
    signal_during_the_pulse("commission-sighup", libc::SIGHUP);
    signal_during_the_pulse("commission-sigquit", libc::SIGQUIT);
}

/// `signal` during the right wheel's pulse: exit 130, both heartbeats Idle, no torque after.
fn signal_during_the_pulse(test: &str, signal: i32) {
    // A long, gentle pulse: 10 rad/s² for a second, so that the signal lands inside it.
    let subs: [(&str, String); 3] = [
        ("pulse_torque_nm = 0.1", "pulse_torque_nm = 0.02".into()),
        ("pulse_ms = 200.0", "pulse_ms = 1000.0".into()),
        (
            "pulse_speed_limit_rad_s = 5.0",
            "pulse_speed_limit_rad_s = 20.0".into(),
        ),
    ];
    let mut bench = Bench::start(test, &subs, &[], &[]);
    let cfg = bench.daemon_cfg.clone();
    let heard = Arc::clone(&bench.listener.heard);
    let mut signalled: Option<Instant> = None;
    let run = commission(
        &mut bench,
        &cfg,
        |line, proc| {
            if !line.starts_with("STEP: stand clear: torque pulse") || signalled.is_some() {
                return;
            }
            // Signal once the right axis is armed and the torque flows.
            let deadline = Instant::now() + Duration::from_secs(5);
            while Instant::now() < deadline {
                let h = heard.lock().unwrap();
                let armed = h
                    .iter()
                    .any(|(_, m)| heartbeat_of(m, 0) == Some(AxisState::ClosedLoopControl));
                let torque = h.iter().any(|(_, m)| {
                    matches!(m, Message::SetInputTorque { node, torque_nm } if node.get() == 0 && *torque_nm != 0.0)
                });
                drop(h);
                if armed && torque {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            std::thread::sleep(Duration::from_millis(50));
            proc.signal(signal);
            signalled = Some(Instant::now());
        },
        Duration::from_secs(40),
    );
    let signalled = signalled.expect("the pulse never started");
    assert_eq!(run.code(), Some(130), "{}\n{}", run.stdout, run.log);
    assert!(
        run.stdout.contains("drives: right Idle, left Idle"),
        "{}",
        run.stdout
    );
    // The pulse was on when the signal came, and the table says what was not checked.
    assert_eq!(
        verdict(run.row("right wheel torque pulse: sign")),
        Some("NOT CHECKED")
    );
    std::thread::sleep(Duration::from_millis(500));
    let heard = bench.listener.heard();
    let torque_before = heard.iter().any(|(at, m)| {
        *at < signalled
            && matches!(m, Message::SetInputTorque { node, torque_nm } if node.get() == 0 && *torque_nm > 0.0)
    });
    assert!(torque_before, "no torque before the signal");
    // From the simulator's side: both axes idle after the signal, every heartbeat since
    // commission ended, and no torque but zero after the signal's handling.
    let ended = Instant::now() - Duration::from_millis(400);
    for n in 0..2 {
        let late: Vec<AxisState> = heard
            .iter()
            .filter(|(at, _)| *at > ended)
            .filter_map(|(_, m)| heartbeat_of(m, n))
            .collect();
        assert!(!late.is_empty(), "no heartbeat from node {n}");
        assert!(
            late.iter().all(|s| *s == AxisState::Idle),
            "node {n}: {late:?}"
        );
    }
    let torque_late = heard.iter().any(|(at, m)| {
        *at > signalled + Duration::from_millis(20)
            && matches!(m, Message::SetInputTorque { torque_nm, .. } if *torque_nm != 0.0)
    });
    assert!(!torque_late, "torque sent after the signal");
}

#[test]
fn a_daemon_on_the_prefix_refuses_commissioning() {
    let mut bench = Bench::start("commission-second", &[], &[], &[]);
    let daemon_log = bench.dir.join("daemon.log");
    let cfg = bench.daemon_cfg.clone();
    let daemon = Proc::spawn(
        "balanced",
        &binary("balanced"),
        &[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--bus",
            &bench.bus,
        ],
        daemon_log,
    );
    // The daemon arms on start: it holds the drives.
    let armed = bench.listener.wait_until(Duration::from_secs(20), |h| {
        h.iter()
            .any(|(_, m)| heartbeat_of(m, 0) == Some(AxisState::ClosedLoopControl))
    });
    assert!(armed, "the daemon never armed\n{}", daemon.log());
    let run = commission(&mut bench, &cfg, |_, _| {}, Duration::from_secs(20));
    assert_eq!(run.code(), Some(2), "{}\n{}", run.stdout, run.log);
    assert!(
        run.log
            .contains("another balanced daemon is running with prefix"),
        "{}",
        run.log
    );
    assert!(!run.stdout.contains("ACTION"), "{}", run.stdout);
    // And the daemon keeps the drives.
    std::thread::sleep(Duration::from_millis(300));
    let last = bench
        .listener
        .heard()
        .iter()
        .rev()
        .find_map(|(_, m)| heartbeat_of(m, 0));
    assert_eq!(last, Some(AxisState::ClosedLoopControl), "{}", daemon.log());
}

#[test]
fn commissioning_holds_the_prefix_against_a_daemon() {
    let mut bench = Bench::start("commission-first", &[], &[], &[]);
    let cfg = bench.daemon_cfg.clone();
    let dir = bench.dir.clone();
    let bus = bench.bus.clone();
    let mut refused = None;
    let run = commission(
        &mut bench,
        &cfg,
        |line, _| {
            if refused.is_some() || !line.starts_with("ACTION: ") {
                return;
            }
            // While commissioning waits for the hand, a daemon with the same configuration.
            let mut daemon = spawn_daemon(&dir, &bus, "daemon.log");
            let status = daemon.wait(Duration::from_secs(10));
            refused = Some((status.and_then(|s| s.code()), daemon.log()));
        },
        Duration::from_secs(40),
    );
    let (code, log) = refused.expect("no ACTION line");
    assert_eq!(code, Some(1), "{log}");
    assert!(
        log.contains("another balanced daemon is running with prefix"),
        "{log}"
    );
    // It sent the drives nothing: commissioning went on undisturbed.
    assert_eq!(run.code(), Some(0), "{}", run.stdout);
}

#[test]
fn without_a_commission_section_or_with_an_absurd_pulse_the_configuration_is_refused() {
    let dir = scratch("commission-config");
    let text = std::fs::read_to_string(repo().join("deploy/config/paper.toml")).unwrap();
    let cut = text
        .find("\n# balanced commission")
        .expect("paper.toml's [commission]");
    let without = dir.join("without.toml");
    std::fs::write(&without, &text[..cut]).unwrap();
    let absurd = dir.join("absurd.toml");
    std::fs::write(
        &absurd,
        text.replace("pulse_torque_nm = 0.1", "pulse_torque_nm = 50.0"),
    )
    .unwrap();
    std::fs::copy(
        repo().join("deploy/config/robot.toml"),
        dir.join("robot.toml"),
    )
    .unwrap();
    let out = |args: &[&str]| {
        let o = Command::new(binary("balanced"))
            .args(args)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // run and check-config do not need the section; commission does.
    let (code, _) = out(&["check-config", without.to_str().unwrap()]);
    assert_eq!(code, Some(0));
    let (code, err) = out(&[
        "commission",
        "--config",
        without.to_str().unwrap(),
        "--bus",
        "shm:nobody-here",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("needs a [commission] section"), "{err}");
    for args in [
        vec!["check-config", absurd.to_str().unwrap()],
        vec!["commission", "--config", absurd.to_str().unwrap()],
    ] {
        let (code, err) = out(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains("commission.pulse_torque_nm"), "{err}");
    }
}
