//! E-stop, then arm, twenty times over, through the command service against the simulator: each
//! arm reaches Running without a fault. The drives report the e-stop as an axis error until the
//! arm sequence's Clear_Errors reaches them, so a heartbeat sent before it (cached, or still on
//! its way) must not count against the new arming.

use std::time::{Duration, Instant};

use e2e::*;
use ipc_types::{Cause, Mode};

const CYCLES: usize = 20;

#[test]
fn twenty_estop_then_arm_cycles_all_reach_running_without_a_fault() {
    let System {
        name,
        daemon,
        sim: _sim,
        ..
    } = System::start(
        "rearm",
        None,
        "circle",
        &[],
        // A calm robot: the test is about arming, not about catching a robot mid-fall.
        &[("profile = \"paper\"", "profile = \"none\"".into())],
    );
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        daemon.log()
    );
    std::thread::sleep(Duration::from_millis(500));

    let mut arming_ms = Vec::new();
    for cycle in 1..=CYCLES {
        let (status, out) = monitor_command(&name, &["estop"]);
        assert!(status.success(), "cycle {cycle}: estop: {out}");
        assert!(
            collector.wait_for_mode(Mode::Disarmed, Duration::from_secs(5)),
            "cycle {cycle}: not Disarmed after estop\n{}",
            daemon.log()
        );
        let asked = Instant::now();
        let (status, out) = monitor_command(&name, &["arm"]);
        assert!(status.success(), "cycle {cycle}: arm: {out}");
        let settled = collector.wait_until(Duration::from_secs(5), |r| {
            r.states
                .last()
                .is_some_and(|s| s.mode == Mode::Running.code() || s.mode == Mode::Fault.code())
        });
        let rec = collector.snapshot();
        let faults: Vec<String> = rec
            .events
            .iter()
            .filter(|e| e.to == Mode::Fault.code())
            .map(|e| {
                format!(
                    "{}: {}",
                    Cause::try_from(e.cause).map_or("?", |c| c.name()),
                    e.detail
                )
            })
            .collect();
        assert!(
            faults.is_empty(),
            "cycle {cycle} of {CYCLES}: the arm after an e-stop faulted: {faults:?}\n{}",
            daemon.log()
        );
        assert!(
            settled && rec.states.last().unwrap().mode == Mode::Running.code(),
            "cycle {cycle}: not Running 5 s after arm\n{}",
            daemon.log()
        );
        arming_ms.push(asked.elapsed().as_secs_f64() * 1e3);
        // Balancing again before the next e-stop.
        std::thread::sleep(Duration::from_millis(300));
    }
    let rec = collector.finish();
    let armed = rec
        .events
        .iter()
        .filter(|e| e.to == Mode::Running.code())
        .count();
    println!(
        "{CYCLES} e-stop/arm cycles: {armed} transitions to Running (1 on start), arm command to \
         Running seen: min {:.0} ms, max {:.0} ms",
        arming_ms.iter().copied().fold(f64::INFINITY, f64::min),
        arming_ms.iter().copied().fold(0.0, f64::max)
    );
    assert_eq!(armed, CYCLES + 1);
}
