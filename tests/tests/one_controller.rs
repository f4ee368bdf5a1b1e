//! One controller per bus, with real processes: a daemon balancing `balanced-sim`, then
//! - a second daemon (its own prefix, arm on start) joins the same bus: it sends the drives
//!   nothing, says on its events why it does not arm, and `balanced-monitor command arm` is
//!   refused with that reason; the robot keeps balancing, also after the second daemon stops;
//! - a foreign controller streams torque frames: the daemon faults with ForeignController,
//!   naming the frame and the node, idles both drives and then leaves them to the other.
//!
//! On the test's own shm bus here; over vcan0 (ignored by a plain `cargo test`) through
//! deploy/vcan/run-tests.sh, which runs the ignored test of this file in its VM.

use std::time::{Duration, Instant};

use drivers::{AxisState, BusSpec, Message, NodeId, NodeMap};
use e2e::*;
use ipc_types::services::{node, subscribe};
use ipc_types::{Cause, EventSample, Mode, ServiceNames};

/// Waits for `prefix`'s event service and collects its events until `until` holds.
fn events_until(
    prefix: &str,
    timeout: Duration,
    until: impl Fn(&[EventSample]) -> bool,
) -> Vec<EventSample> {
    let names = ServiceNames::new(prefix).unwrap();
    let n = node(&format!("e2e-events-{}", std::process::id())).unwrap();
    let deadline = Instant::now() + timeout;
    let events = loop {
        if let Ok(s) = subscribe::<EventSample>(&n, &names) {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "no event service for prefix {prefix}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut seen = Vec::new();
    while Instant::now() < deadline && !until(&seen) {
        while let Ok(Some(e)) = events.receive() {
            seen.push(*e);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

fn details(events: &[EventSample]) -> Vec<String> {
    events
        .iter()
        .map(|e| {
            format!(
                "{} -> {} {}: {}",
                Mode::try_from(e.from).map_or("?", |m| m.name()),
                Mode::try_from(e.to).map_or("?", |m| m.name()),
                Cause::try_from(e.cause).map_or("?", |c| c.name()),
                e.detail
            )
        })
        .collect()
}

fn faults(rec: &Recording) -> Vec<String> {
    let f: Vec<EventSample> = rec
        .events
        .iter()
        .filter(|e| e.to == Mode::Fault.code())
        .copied()
        .collect();
    details(&f)
}

/// The largest |θ| the simulator reports after `since_ns`.
fn max_tilt_since(rec: &Recording, since_ns: u64) -> f64 {
    rec.truth
        .iter()
        .filter(|t| t.t_ns >= since_ns)
        .map(|t| t.theta.abs())
        .fold(0.0, f64::max)
}

fn second_daemon_is_refused_and_the_robot_stays_up(
    test: &str,
    bus: Option<&str>,
    daemon_subs: &[(&str, String)],
    sim_subs: &[(&str, String)],
) {
    let first = System::start(test, bus, "circle", daemon_subs, sim_subs);
    let bus = bus.map_or_else(|| first.shm_bus(), str::to_string);
    let collector = Collector::start(&first.name, Duration::from_secs(60));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(60)),
        "never Running\n{}",
        first.logs()
    );
    std::thread::sleep(Duration::from_millis(500));

    // The second daemon: the same shipped configuration (arm on start), another prefix.
    let second_prefix = format!("{}-second", first.name);
    let second_dir = scratch(&format!("{test}-second"));
    let mut subs = vec![(
        "prefix = \"balanced\"",
        format!("prefix = \"{second_prefix}\""),
    )];
    subs.extend(daemon_subs.iter().cloned());
    config(&second_dir, "paper.toml", &subs);
    let started_ns = monotonic_ns();
    let mut second = spawn_daemon(&second_dir, &bus, "daemon.log");

    let refused = |e: &[EventSample]| {
        e.iter()
            .any(|e| e.detail.as_str().starts_with("arm refused"))
    };
    let events = events_until(&second_prefix, Duration::from_secs(30), refused);
    assert!(
        refused(&events),
        "the second daemon's arm on start was not refused: {:?}\n{}",
        details(&events),
        second.log()
    );
    for e in &events {
        assert_eq!(
            (e.from, e.to, e.cause),
            (
                Mode::Init.code(),
                Mode::Init.code(),
                Cause::ForeignController.code()
            ),
            "{:?}",
            details(&events)
        );
        assert!(
            e.detail
                .as_str()
                .contains("another controller on the bus: ")
                && e.detail.as_str().contains(") to node "),
            "{}",
            e.detail
        );
    }
    // The operator asks it to arm: refused, with the reason.
    let (status, out) = monitor_command(&second_prefix, &["arm"]);
    assert_eq!(status.code(), Some(3), "arm not refused: {out}");
    // It names the last frame heard: the torque stream, or the mode refresh every 100 ms.
    assert!(
        out.contains("arm refused: another controller on the bus: Set_Input_Torque")
            || out.contains("arm refused: another controller on the bus: Set_Controller_Mode"),
        "{out}"
    );
    println!("second daemon: {:?}; arm: {}", details(&events), out.trim());

    // Both on the bus for a while, then the second one stops.
    std::thread::sleep(Duration::from_secs(2));
    second.signal(libc::SIGTERM);
    let exit = second.wait(Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(500));
    let rec = collector.finish();
    assert!(
        exit.is_some_and(|s| s.success()),
        "second daemon: {exit:?}\n{}",
        second.log()
    );
    assert!(
        faults(&rec).is_empty(),
        "the balancing daemon faulted: {:?}\n{}",
        faults(&rec),
        first.logs()
    );
    assert_eq!(
        rec.states.last().map(|s| s.mode),
        Some(Mode::Running.code()),
        "{}",
        first.logs()
    );
    let tilt = max_tilt_since(&rec, started_ns);
    println!("max |theta| while the second daemon was on the bus: {tilt:.4} rad");
    assert!(tilt < 0.5, "the robot fell: max |theta| {tilt:.3} rad");
}

fn a_foreign_controller_faults_the_running_daemon(
    test: &str,
    bus: Option<&str>,
    daemon_subs: &[(&str, String)],
    sim_subs: &[(&str, String)],
) {
    let system = System::start(test, bus, "circle", daemon_subs, sim_subs);
    let bus = bus.map_or_else(|| system.shm_bus(), str::to_string);
    let collector = Collector::start(&system.name, Duration::from_secs(60));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(60)),
        "never Running\n{}",
        system.logs()
    );
    std::thread::sleep(Duration::from_millis(500));

    // The intruder hears what the drives hear, and sends a torque to the right drive each ms.
    let map = NodeMap::default();
    let mut intruder = BusSpec::parse(&bus)
        .unwrap()
        .open(
            &format!("intruder-{}", std::process::id()),
            &map.drives_rx_ids(),
        )
        .expect("the intruder joins the bus");
    let right = NodeId::new(0).unwrap();
    let mut heard: Vec<(Duration, Message)> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        let _ = intruder.send(
            &Message::SetInputTorque {
                node: right,
                torque_nm: 0.3,
            }
            .encode(),
        );
        while let Ok(Some(f)) = intruder.try_recv() {
            // Commands only (the shm bus delivers the robot's frames too).
            if let Ok(
                m @ (Message::SetInputTorque { .. }
                | Message::SetAxisState { .. }
                | Message::SetControllerMode { .. }
                | Message::ClearErrors { .. }
                | Message::Estop { .. }),
            ) = Message::decode(&f, &map)
            {
                heard.push((t0.elapsed(), m));
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let rec = collector.finish();
    let fault = rec
        .first_event_to(Mode::Fault)
        .unwrap_or_else(|| panic!("no fault\n{}", system.logs()));
    assert_eq!(
        fault.cause,
        Cause::ForeignController.code(),
        "{}",
        fault.detail
    );
    assert_eq!(fault.from, Mode::Running.code());
    assert_eq!(
        fault.detail.as_str(),
        "another controller on the bus: Set_Input_Torque (0x00e) to node 0"
    );
    // Both drives idled by the daemon, then not one more command from it.
    let idle_at = |node: u8| {
        heard
            .iter()
            .find(|(_, m)| {
                matches!(m, Message::SetAxisState { node: n, state: AxisState::Idle } if n.get() == node)
            })
            .map(|(at, _)| *at)
    };
    let (Some(right_idle), Some(left_idle)) = (idle_at(0), idle_at(1)) else {
        panic!("both drives not idled: {heard:?}\n{}", system.logs());
    };
    let idled = right_idle.max(left_idle);
    let after: Vec<&(Duration, Message)> = heard
        .iter()
        .filter(|(at, _)| *at > idled + Duration::from_millis(50))
        .collect();
    assert!(
        after.is_empty(),
        "the daemon kept commanding the drives another controller commands: {after:?}"
    );
    println!(
        "foreign controller: first torque frame to both drives idle {:.1} ms; fault: {}",
        idled.as_secs_f64() * 1e3,
        fault.detail
    );
    assert_eq!(rec.states.last().map(|s| s.mode), Some(Mode::Fault.code()));
}

#[test]
fn shm_a_second_daemon_on_the_bus_is_refused_and_the_robot_stays_up() {
    second_daemon_is_refused_and_the_robot_stays_up("second", None, &[], &[]);
}

#[test]
fn shm_a_foreign_controller_faults_the_running_daemon_and_it_idles() {
    a_foreign_controller_faults_the_running_daemon("intruder", None, &[], &[]);
}

#[test]
#[ignore = "needs vcan0: deploy/vcan/run-tests.sh runs it"]
fn vcan_one_controller_per_bus() {
    assert!(
        std::path::Path::new("/sys/class/net/vcan0").exists(),
        "vcan0 does not exist: run this through deploy/vcan/run-tests.sh"
    );
    // The emulated CPU stalls for longer than real machines: limits as in vcan_closed_loop.rs.
    let daemon = [(
        "sensor_stale_min_ms = 50.0",
        "sensor_stale_min_ms = 100.0".to_string(),
    )];
    let sim = [(
        "watchdog_timeout_ms = 100.0",
        "watchdog_timeout_ms = 400.0".to_string(),
    )];
    // One after the other: both use vcan0.
    second_daemon_is_refused_and_the_robot_stays_up(
        "vcan-second",
        Some("can:vcan0"),
        &daemon,
        &sim,
    );
    a_foreign_controller_faults_the_running_daemon(
        "vcan-intruder",
        Some("can:vcan0"),
        &daemon,
        &sim,
    );
}
