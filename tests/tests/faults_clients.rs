//! Clients misbehaving around a running system: eight monitors at once, one killed mid-read,
//! one that never reads; the logger stopped by SIGINT and by SIGTERM mid-run; another user
//! trying to command the daemon. The daemon's loop must not notice any of it.

use std::process::{Command, Stdio};
use std::time::Duration;

use e2e::*;
use ipc_types::services::{node, subscribe};
use ipc_types::{LoopStatsSample, Mode, ServiceNames, StateSample};

/// Wake-up latency over the window between two loop-statistics samples: count, mean (µs), an
/// upper bound on the p99 (µs), and overruns.
fn window(a: &LoopStatsSample, b: &LoopStatsSample) -> (u64, f64, f64, u64) {
    let w = b
        .wakeup
        .since(&a.wakeup)
        .expect("snapshots of one daemon, in order");
    let p99 = w.quantile_ns(0.99).unwrap_or(u64::MAX);
    (
        w.count,
        w.mean_ns as f64 * 1e-3,
        p99 as f64 * 1e-3,
        b.overruns - a.overruns,
    )
}

fn latest_stats(
    sub: &iceoryx2::port::subscriber::Subscriber<ipc_types::Svc, LoopStatsSample, ()>,
) -> Option<LoopStatsSample> {
    let mut last = None;
    while let Ok(Some(s)) = sub.receive() {
        last = Some(*s);
    }
    last
}

#[test]
fn eight_monitors_one_killed_one_never_reading_do_not_disturb_the_loop() {
    let System {
        name,
        mut daemon,
        sim: _sim,
        ..
    } = System::start("monitors", None, "circle", &[], &[]);
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "{}",
        daemon.log()
    );
    let names = ServiceNames::new(&name).unwrap();
    let me = node("faults-clients").unwrap();
    let stats = subscribe::<LoopStatsSample>(&me, &names).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let a = latest_stats(&stats).expect("loop statistics");
    std::thread::sleep(Duration::from_secs(10));
    let b = latest_stats(&stats).unwrap();

    // Eight live monitors, plus a subscriber in this process that never reads.
    let monitor = binary("balanced-monitor");
    let mut monitors: Vec<_> = (0..8)
        .map(|_| {
            Command::new(&monitor)
                .args(["--prefix", &name, "--interval-ms", "100"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let _never_reads = subscribe::<StateSample>(&me, &names).unwrap();
    std::thread::sleep(Duration::from_secs(2));
    // One monitor dies mid-read.
    monitors[3].kill().unwrap();
    monitors[3].wait().unwrap();
    let c = latest_stats(&stats).unwrap();
    std::thread::sleep(Duration::from_secs(10));
    let d = latest_stats(&stats).unwrap();
    for m in monitors.iter_mut() {
        let _ = m.kill();
        let _ = m.wait();
    }
    let (n0, mean0, p99_0, over0) = window(&a, &b);
    let (n8, mean8, p99_8, over8) = window(&c, &d);
    println!(
        "0 monitors: {n0} wake-ups, mean {mean0:.1} us, p99 < {p99_0:.0} us, {over0} overruns"
    );
    println!("8 monitors (one killed, one never reading): {n8} wake-ups, mean {mean8:.1} us, p99 < {p99_8:.0} us, {over8} overruns");
    let rec = collector.finish();
    // The loop kept running and never left Running; every period was published. The wake-up
    // count catches a loop that stopped, not a loaded machine: on a loaded run the baseline
    // window itself had 1284 overruns in 10 s.
    assert!(n8 > 5_000, "{n8} wake-ups in 10 s");
    assert!(rec
        .states
        .iter()
        .rev()
        .take(1000)
        .all(|s| s.mode == Mode::Running.code()));
    let t = rec.tracking();
    assert_eq!(t.state_gaps, 0, "the collector missed samples");
    daemon.signal(libc::SIGTERM);
    assert!(daemon
        .wait(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}

fn logger_stopped_by(signal: i32, test: &str) {
    let System {
        name,
        dir,
        mut daemon,
        sim: _sim,
    } = System::start(test, None, "circle", &[], &[]);
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "{}",
        daemon.log()
    );
    let mcap = dir.join("log.mcap");
    let mut logger = Proc::spawn(
        "balanced-log",
        &binary("balanced-log"),
        &["--out", mcap.to_str().unwrap(), "--prefix", &name],
        dir.join("logger.log"),
    );
    std::thread::sleep(Duration::from_secs(3));
    logger.signal(signal);
    let signalled_seq = collector.snapshot().states.last().unwrap().seq;
    assert!(
        logger
            .wait(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "{}",
        logger.log()
    );
    let log = monitor::readback::read(&mcap).expect("a valid MCAP file");
    let seqs: Vec<u64> = log.states.iter().map(|s| s.seq).collect();
    assert!(seqs.len() > 2000, "{} states", seqs.len());
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "every state from the first recorded on"
    );
    let last = *seqs.last().unwrap();
    // Everything published up to the signal is in the file (the collector saw `signalled_seq`
    // just after the signal was sent; the logger drains its queue before finishing).
    assert!(
        last + 20 >= signalled_seq,
        "log ends at seq {last}, the daemon was at {signalled_seq}"
    );
    println!(
        "{test}: {} states recorded, last seq {last}, daemon at {signalled_seq} when signalled",
        seqs.len()
    );
    daemon.signal(libc::SIGTERM);
    assert!(daemon
        .wait(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}

#[test]
fn the_logger_stopped_by_sigint_leaves_a_complete_file() {
    logger_stopped_by(libc::SIGINT, "logger-sigint");
}

#[test]
fn the_logger_stopped_by_sigterm_leaves_a_complete_file() {
    logger_stopped_by(libc::SIGTERM, "logger-sigterm");
}

#[test]
fn another_user_cannot_command_the_daemon() {
    // SAFETY: getuid has no preconditions.
    assert_eq!(
        unsafe { libc::getuid() },
        0,
        "this test switches to another user: run it as root (CI does)"
    );
    let System {
        name,
        mut daemon,
        sim: _sim,
        ..
    } = System::start("users", None, "circle", &[], &[]);
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "{}",
        daemon.log()
    );
    // nobody:nogroup, no supplementary groups.
    let out = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(binary("balanced-monitor"))
        .args(["command", "disarm", "--prefix", &name])
        .output()
        .expect("setpriv (util-linux) runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    // Its own iceoryx2 root has no daemon; the message names that root and the user.
    assert!(
        stderr.contains("no balanced services")
            && stderr.contains("/tmp/balanced-65534/iceoryx2")
            && stderr.contains("nobody (uid 65534)"),
        "{stderr}"
    );
    std::thread::sleep(Duration::from_millis(300));
    let rec = collector.finish();
    assert!(
        rec.states
            .iter()
            .rev()
            .take(200)
            .all(|s| s.mode == Mode::Running.code()),
        "the loop was disturbed"
    );
    // The same command as the daemon's user is taken.
    let out = Command::new(binary("balanced-monitor"))
        .args(["command", "disarm", "--prefix", &name])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    daemon.signal(libc::SIGTERM);
    assert!(daemon
        .wait(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}

#[test]
fn bad_commands_are_rejected_with_the_reason_and_the_loop_goes_on() {
    let System {
        name,
        mut daemon,
        mut sim,
        ..
    } = System::start("commands", None, "circle", &[], &[]);
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "{}",
        daemon.log()
    );
    let command = |args: &[&str]| {
        let out = Command::new(binary("balanced-monitor"))
            .arg("command")
            .args(args)
            .args(["--prefix", &name])
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string()
                + &String::from_utf8_lossy(&out.stderr),
        )
    };
    for (args, reason) in [
        (
            vec!["velocity", "9", "0"],
            "exceeds reference.max_speed_m_s = 0.5",
        ),
        (
            vec!["velocity", "0.1", "-7"],
            "exceeds reference.max_yaw_rate_rad_s = 1",
        ),
        (vec!["arm"], "cannot arm while Running"),
    ] {
        let (code, text) = command(&args);
        assert_eq!(code, Some(3), "{args:?}: {text}");
        assert!(text.contains(reason), "{args:?}: {text}");
    }
    let (code, text) = command(&["velocity", "0.3", "0.0"]);
    assert_eq!(code, Some(0), "{text}");
    std::thread::sleep(Duration::from_millis(500));
    let rec = collector.snapshot();
    assert!(
        rec.states
            .iter()
            .rev()
            .take(400)
            .all(|s| s.mode == Mode::Running.code()),
        "rejected commands disturbed the loop"
    );
    // Reached within the acceleration limit, held for its lease (it is not renewed here).
    assert!(
        rec.states.iter().any(|s| s.v_ref == 0.3),
        "the accepted velocity is tracked"
    );

    // In Fault (the robot's drives vanish), velocity is refused and only arm / disarm / e-stop count.
    sim.signal(libc::SIGKILL);
    assert!(sim.wait(Duration::from_secs(5)).is_some());
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while std::time::Instant::now() < deadline
        && collector.snapshot().states.last().unwrap().mode != Mode::Fault.code()
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(
        collector.snapshot().states.last().unwrap().mode,
        Mode::Fault.code(),
        "{}",
        daemon.log()
    );
    let (code, text) = command(&["velocity", "0.1", "0.0"]);
    assert_eq!(code, Some(3), "{text}");
    assert!(text.contains("not running (Fault): arm first"), "{text}");
    let (code, text) = command(&["disarm"]);
    assert_eq!(code, Some(0), "{text}");
    drop(collector);
    daemon.signal(libc::SIGTERM);
    assert!(
        daemon
            .wait(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "the daemon survived it all"
    );
}
