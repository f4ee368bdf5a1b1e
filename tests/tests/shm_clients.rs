//! The clients against a running system: a logger recording from the start, a monitor attached
//! mid-run, SIGTERM to the daemon mid-run (the drives go idle, the log stays readable), and the
//! README's demo command.

use std::process::Command;
use std::time::Duration;

use e2e::*;
use ipc_types::Mode;

#[test]
fn logger_and_monitor_see_a_consistent_run_and_sigterm_leaves_idle_drives_and_a_readable_log() {
    let System {
        name,
        dir,
        mut sim,
        mut daemon,
    } = System::start(
        "clients",
        None,
        "circle",
        &[("arm_on_start = true", "arm_on_start = false".into())],
        &[],
    );
    let mcap = dir.join("run.mcap");
    let collector = Collector::start(&name, Duration::from_secs(20));
    let mut logger = Proc::spawn(
        "balanced-log",
        &binary("balanced-log"),
        &["--out", mcap.to_str().unwrap(), "--prefix", &name],
        dir.join("logger.log"),
    );
    // Arm through the command service once the logger has had time to attach.
    std::thread::sleep(Duration::from_millis(1500));
    let arm = Command::new(binary("balanced-monitor"))
        .args(["command", "arm", "--prefix", &name])
        .output()
        .unwrap();
    assert!(
        arm.status.success(),
        "arm: {}",
        String::from_utf8_lossy(&arm.stderr)
    );
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(10)),
        "{}",
        daemon.log()
    );
    std::thread::sleep(Duration::from_secs(3));

    // A monitor attached mid-run sees what the daemon publishes.
    let once = Command::new(binary("balanced-monitor"))
        .args(["--once", "--json", "--prefix", &name])
        .output()
        .unwrap();
    assert!(
        once.status.success(),
        "{}",
        String::from_utf8_lossy(&once.stderr)
    );
    let snap: serde_json::Value = serde_json::from_slice(&once.stdout).expect("JSON snapshot");
    let rec = collector.snapshot();
    let state = &snap["state"];
    assert_eq!(state["mode_name"], "Running", "{snap}");
    let seq = state["seq"].as_u64().unwrap();
    let newest = rec.states.last().unwrap().seq;
    let recorded = rec
        .states
        .iter()
        .find(|s| s.seq == seq)
        .expect("the monitor's sample is one the daemon published");
    assert!(
        newest >= seq && newest - seq < 2000,
        "monitor seq {seq}, collector {newest}"
    );
    assert_eq!(
        state["theta"].as_f64().unwrap(),
        recorded.theta,
        "the same sample, the same numbers"
    );
    assert!(
        snap["truth"].is_object(),
        "the monitor sees the simulator's truth too: {snap}"
    );
    assert!(
        snap["loop_stats"]["cycles"].as_u64().unwrap() > 1000,
        "{snap}"
    );

    // SIGTERM mid-run.
    daemon.signal(libc::SIGTERM);
    let status = daemon
        .wait(Duration::from_secs(10))
        .expect("the daemon exits");
    assert!(status.success(), "{}", daemon.log());
    std::thread::sleep(Duration::from_millis(300));
    let rec = collector.finish();
    let stop_ns = rec.states.last().unwrap().t_ns;
    let idle: Vec<_> = rec
        .truth
        .iter()
        .filter(|t| t.t_ns > stop_ns + 50_000_000)
        .collect();
    assert!(!idle.is_empty(), "the simulator kept publishing");
    assert!(
        idle.iter().all(|t| t.tau_right == 0.0 && t.tau_left == 0.0),
        "the drives still apply torque after the daemon stopped"
    );

    // The logger notices the daemon is gone and finishes its file.
    assert!(
        logger.wait(Duration::from_secs(8)).is_some(),
        "the logger did not finish after the daemon left\n{}",
        logger.log()
    );
    let log = monitor::readback::read(&mcap).expect("the MCAP file reads back");
    assert!(log.states.len() > 3000, "{} states", log.states.len());
    assert!(
        log.states.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "no gaps in the recorded states"
    );
    let transitions: Vec<(&str, &str)> = log
        .events
        .iter()
        .map(|e| (e.from_name.as_str(), e.to_name.as_str()))
        .collect();
    assert!(
        transitions.contains(&("Arming", "Running"))
            && transitions.contains(&("Running", "Stopping")),
        "{transitions:?}"
    );
    assert_eq!(log.states.last().unwrap().mode_name, "Stopping");
    assert!(!log.truths.is_empty());

    sim.signal(libc::SIGTERM);
    assert!(
        sim.wait(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "{}",
        sim.log()
    );
}

#[test]
fn the_readme_demo_runs_and_leaves_a_log_and_figures() {
    let dir = scratch("demo");
    let out = Command::new(binary("balanced-demo"))
        .args(["--case", "line", "--seconds", "4", "--out"])
        .arg(&dir)
        .current_dir(repo())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("Running") && stdout.contains("figures:"),
        "{stdout}"
    );
    let log =
        monitor::readback::read(&dir.join("demo-line.mcap")).expect("the demo's log reads back");
    assert!(log.states.iter().any(|s| s.mode_name == "Running"));
    for png in [
        "path.png",
        "pitch_yaw.png",
        "pose_errors.png",
        "disturbance_errors.png",
        "torques.png",
    ] {
        assert!(dir.join("figures").join(png).is_file(), "{png}");
    }
}
