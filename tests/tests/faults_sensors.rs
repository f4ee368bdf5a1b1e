//! Faults on the shm bus with the real processes: a sensor going silent, the simulator killed
//! and restarted, the daemon killed with SIGKILL, the robot falling. Each case checks what the
//! daemon does (the fault and its cause, no re-arming by itself, a clean restart) and what the
//! robot feels (the simulator's true wheel torques), and prints the figure it measures.
//!
//! Timing bounds are generous (docs/realtime.md, "The machines the tests run on": they stall
//! for up to ≈ 10 ms, at times far longer): the lower bounds follow from the configured
//! thresholds, the upper ones are far above them. The cases
//! run one at a time, so that one case's load does not stall another's figures.

use std::sync::Mutex;
use std::time::Duration;

use e2e::*;
use ipc_types::{Cause, EventSample, Mode, TruthSample};

/// paper.toml: `max(sensor_stale_periods = 20 at 1 kHz, sensor_stale_min_ms = 50)`.
const STALE_MS: f64 = 50.0;
/// paper.toml's rate.
const PERIOD_MS: f64 = 1.0;
/// sim.toml: `drives.watchdog_timeout_ms`.
const WATCHDOG_MS: f64 = 100.0;
/// Far above every threshold and stall.
const UPPER_MS: f64 = 1000.0;

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn ms(ns: i128) -> f64 {
    ns as f64 * 1e-6
}

fn zero_torque(t: &TruthSample) -> bool {
    t.tau_right == 0.0 && t.tau_left == 0.0
}

/// The first fault event, with its cause.
fn fault_event(rec: &Recording, logs: &str) -> (EventSample, Cause) {
    let e = *rec
        .first_event_to(Mode::Fault)
        .unwrap_or_else(|| panic!("no transition to Fault\n{logs}"));
    let cause = Cause::try_from(e.cause).expect("a known cause");
    (e, cause)
}

/// From `from_ns` on: the time to the first truth sample with zero torque on both wheels, and
/// whether every sample from `settled_ns` on has zero torque (and there are some).
fn torque_stops(rec: &Recording, from_ns: u64, settled_ns: u64) -> (Option<f64>, bool, usize) {
    let first = rec
        .truth
        .iter()
        .find(|t| t.t_ns >= from_ns && zero_torque(t))
        .map(|t| ms(t.t_ns as i128 - from_ns as i128));
    let after: Vec<&TruthSample> = rec.truth.iter().filter(|t| t.t_ns >= settled_ns).collect();
    (first, after.iter().all(|t| zero_torque(t)), after.len())
}

/// The first state sample in Fault commands zero torque (the torque is cut in that period).
fn first_fault_state_is_zero_torque(rec: &Recording, logs: &str) {
    let s = rec
        .states
        .iter()
        .find(|s| s.mode == Mode::Fault.code())
        .unwrap_or_else(|| panic!("no state sample in Fault\n{logs}"));
    assert_eq!(
        (s.tau_right, s.tau_left),
        (0.0, 0.0),
        "the first period in Fault still commands torque\n{logs}"
    );
}

/// A sensor silenced 2 s after release: SensorStale naming it, zero torque from then on.
fn silence(test: &str, which: &str, named: &str) {
    let _serial = serial();
    let mut sys = System::start_with_sim_args(
        test,
        "circle",
        &["--silence", which, "--silence-after", "2"],
        &[],
        &[],
    );
    let collector = Collector::start(&sys.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        sys.logs()
    );
    assert!(
        collector.wait_for_mode(Mode::Fault, Duration::from_secs(10)),
        "{which} silent: no fault\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_millis(600));
    let rec = collector.snapshot();
    let logs = sys.logs();
    let (e, cause) = fault_event(&rec, &logs);
    assert_eq!(cause, Cause::SensorStale, "{}\n{logs}", e.detail);
    assert!(
        e.detail.as_str().contains(named),
        "the fault names {named:?}: {}",
        e.detail
    );
    assert_eq!(
        rec.events
            .iter()
            .rev()
            .find(|e| e.to != Mode::Fault.code())
            .map(|e| e.to),
        Some(Mode::Running.code()),
        "Running before the fault\n{logs}"
    );

    let last_frame_ns: u64 = log_field(&sys.sim.log(), "frames no longer sent", "last_frame_ns")
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("the simulator logs when the silence begins\n{logs}"));
    let detect_ms = ms(e.t_ns as i128 - last_frame_ns as i128);
    assert!(
        detect_ms >= STALE_MS - PERIOD_MS,
        "{which}: fault {detect_ms:.1} ms after the last frame, before the staleness limit {STALE_MS} ms\n{logs}"
    );
    assert!(
        detect_ms < UPPER_MS,
        "{which}: fault {detect_ms:.1} ms after the last frame\n{logs}"
    );

    first_fault_state_is_zero_torque(&rec, &logs);
    let (first_zero, settled, n) = torque_stops(&rec, e.t_ns, e.t_ns + 200_000_000);
    let first_zero = first_zero.unwrap_or_else(|| panic!("torque never zero\n{logs}"));
    assert!(
        settled && n > 100,
        "{which}: torque applied after the fault ({n} samples)\n{logs}"
    );
    assert!(
        sys.daemon.child.try_wait().unwrap().is_none(),
        "the daemon survives\n{logs}"
    );
    println!(
        "{which} silent: fault {detect_ms:.1} ms = {:.0} periods after the last frame (limit {STALE_MS} ms): {}; the robot's torque zero {first_zero:.1} ms after the fault",
        detect_ms / PERIOD_MS,
        e.detail
    );
}

#[test]
fn imu_silent_faults_as_stale() {
    silence("silent-imu", "imu", "IMU");
}

#[test]
fn one_encoder_silent_faults_as_stale() {
    silence("silent-enc-left", "encoder-left", "left encoder");
}

#[test]
fn both_encoders_silent_fault_as_stale() {
    silence("silent-encs", "encoders", "encoder");
}

#[test]
fn a_killed_simulator_faults_the_daemon_which_rearms_only_when_told() {
    let _serial = serial();
    let mut sys = System::start("sim-kill", None, "circle", &[], &[]);
    let collector = Collector::start(&sys.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_secs(2));
    let killed_ns = monotonic_ns();
    sys.sim.signal(libc::SIGKILL);
    assert!(sys.sim.wait(Duration::from_secs(5)).is_some());
    assert!(
        collector.wait_for_mode(Mode::Fault, Duration::from_secs(5)),
        "no fault after the simulator died\n{}",
        sys.logs()
    );
    let rec = collector.snapshot();
    let (e, cause) = fault_event(&rec, &sys.logs());
    assert!(
        matches!(cause, Cause::SensorStale | Cause::DriveSilent),
        "{cause}: {}",
        e.detail
    );
    let detect_ms = ms(e.t_ns as i128 - killed_ns as i128);
    first_fault_state_is_zero_torque(&rec, &sys.logs());

    // A new simulator: the robot back on its stand, the daemon still in Fault.
    let restarted_ns = monotonic_ns();
    sys.sim = spawn_sim(&sys.dir, &sys.shm_bus(), "circle", &[], "sim2.log");
    let new_truth = |r: &Recording| r.truth.iter().any(|t| t.t_ns > restarted_ns);
    assert!(
        collector.wait_until(Duration::from_secs(10), new_truth),
        "no truth from the new simulator\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_secs(3));
    let rec = collector.snapshot();
    let logs = sys.logs();
    assert!(
        sys.daemon.child.try_wait().unwrap().is_none(),
        "the daemon survives\n{logs}"
    );
    let after: Vec<_> = rec
        .states
        .iter()
        .filter(|s| s.t_ns > restarted_ns)
        .collect();
    assert!(
        after.len() > 2000,
        "the daemon keeps publishing its state ({} samples in 3 s)\n{logs}",
        after.len()
    );
    assert!(
        after.iter().all(|s| s.mode == Mode::Fault.code()),
        "the daemon left Fault by itself\n{logs}"
    );
    assert_eq!(
        rec.events.last().map(|e| e.to),
        Some(Mode::Fault.code()),
        "{logs}"
    );
    assert!(
        rec.truth
            .iter()
            .filter(|t| t.t_ns > restarted_ns)
            .all(|t| zero_torque(t) && t.t_sim == 0.0),
        "the new simulator's robot stays on its stand, unpowered\n{logs}"
    );

    // Told to arm, it arms.
    let (status, out) = monitor_command(&sys.name, &["arm"]);
    assert!(status.success(), "arm: {out}\n{logs}");
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(10)),
        "not Running after the arm command\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_secs(1));
    let rec = collector.finish();
    assert!(
        rec.states
            .iter()
            .rev()
            .take(500)
            .all(|s| s.mode == Mode::Running.code()),
        "the re-armed daemon holds Running\n{}",
        sys.logs()
    );
    println!(
        "simulator SIGKILLed: {cause} fault {detect_ms:.1} ms after the kill ({}); stayed in Fault 3 s with the new simulator; `arm` → Running",
        e.detail
    );
}

#[test]
fn a_killed_daemon_is_stopped_by_the_drive_watchdog_and_restarts_cleanly() {
    let _serial = serial();
    // This case is about the drives' own watchdog, not the daemon's staleness check: the limit
    // at its bound, so that a host stall before the kill is not taken for a silent sensor.
    let stale_at_bound = (
        "sensor_stale_min_ms = 50.0",
        "sensor_stale_min_ms = 100.0".to_string(),
    );
    let mut sys = System::start("daemon-kill", None, "circle", &[stale_at_bound], &[]);
    let collector = Collector::start(&sys.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_secs(2));
    let killed_ns = monotonic_ns();
    sys.daemon.signal(libc::SIGKILL);
    assert!(sys.daemon.wait(Duration::from_secs(5)).is_some());
    std::thread::sleep(Duration::from_secs(1));
    let rec = collector.finish();
    let logs = sys.logs();
    let before: Vec<&TruthSample> = rec
        .truth
        .iter()
        .filter(|t| t.t_ns < killed_ns && t.t_ns + 100_000_000 > killed_ns)
        .collect();
    assert!(
        !before.is_empty() && before.iter().all(|t| !zero_torque(t)),
        "torque applied before the kill\n{logs}"
    );
    let (first_zero, _, _) = torque_stops(&rec, killed_ns, u64::MAX);
    let first_zero = first_zero.unwrap_or_else(|| panic!("the motors never stopped\n{logs}"));
    assert!(
        first_zero < WATCHDOG_MS + 150.0,
        "torque zero {first_zero:.1} ms after the kill (watchdog {WATCHDOG_MS} ms)\n{logs}"
    );
    let stopped_ns = killed_ns + (first_zero * 1e6) as u64;
    assert!(
        rec.truth
            .iter()
            .filter(|t| t.t_ns >= stopped_ns)
            .all(zero_torque),
        "torque came back after the watchdog\n{logs}"
    );

    // The robot has fallen meanwhile: put it back on its stand (a new simulator) and start a
    // new daemon on the same bus and prefix, with no cleanup of what the killed one left.
    sys.sim.signal(libc::SIGTERM);
    assert!(sys.sim.wait(Duration::from_secs(10)).is_some());
    sys.sim = spawn_sim(&sys.dir, &sys.shm_bus(), "circle", &[], "sim2.log");
    sys.daemon = spawn_daemon(&sys.dir, &sys.shm_bus(), "daemon2.log");
    let collector = Collector::start(&sys.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "the new daemon never Running\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_secs(1));
    let rec = collector.finish();
    assert!(
        rec.states
            .iter()
            .rev()
            .take(500)
            .all(|s| s.mode == Mode::Running.code()),
        "the new daemon holds Running\n{}",
        sys.logs()
    );
    println!(
        "daemon SIGKILLed: the drives' watchdog ({WATCHDOG_MS} ms) cut the torque {first_zero:.1} ms after the kill; a new daemon on the same prefix armed"
    );
}

#[test]
fn a_fall_is_a_tilt_fault_with_zero_torque_in_the_same_period() {
    let _serial = serial();
    let sys = System::start("fall", None, "fall", &[], &[]);
    let collector = Collector::start(&sys.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        sys.logs()
    );
    assert!(
        collector.wait_for_mode(Mode::Fault, Duration::from_secs(20)),
        "the robot did not fall\n{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_millis(600));
    let rec = collector.finish();
    let logs = sys.logs();
    let (e, cause) = fault_event(&rec, &logs);
    assert_eq!(cause, Cause::Tilt, "{}\n{logs}", e.detail);
    first_fault_state_is_zero_torque(&rec, &logs);
    let last_running = rec
        .states
        .iter()
        .rev()
        .find(|s| s.mode == Mode::Running.code() && s.t_ns < e.t_ns)
        .expect("a Running sample before the fault");
    let (first_zero, settled, n) = torque_stops(&rec, e.t_ns, e.t_ns + 200_000_000);
    let first_zero = first_zero.unwrap_or_else(|| panic!("torque never zero\n{logs}"));
    assert!(
        settled && n > 100,
        "torque applied after the tilt fault\n{logs}"
    );
    let fault_state = rec
        .states
        .iter()
        .find(|s| s.mode == Mode::Fault.code())
        .unwrap();
    println!(
        "fall: {} (last Running |θ| = {:.3} rad, seq {}; first Fault sample seq {} commands 0 N·m); the robot's torque zero {first_zero:.1} ms after the fault",
        e.detail,
        last_running.theta.abs(),
        last_running.seq,
        fault_state.seq
    );
}
