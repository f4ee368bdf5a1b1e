//! What the teleoperation tests share: a daemon tracking commanded velocities from rest at the
//! origin with a calm simulator, and the figures of a stop (time to rest, distance) read from
//! the simulator's ground truth.

#![allow(dead_code)]

use std::time::{Duration, Instant};

use e2e::*;
use ipc_types::{LoopInput, Mode, StateSample, TruthSample};

/// At rest: the robot's true speed below this, m/s.
pub const REST_SPEED: f64 = 0.02;

/// Starts a simulator (no disturbance) and a daemon whose reference is the commands, starting
/// at rest at the origin; waits for Running.
pub fn start(test: &str) -> (System, Collector) {
    start_with(test, &[])
}

/// [`start`] with more substitutions in the daemon's configuration.
pub fn start_with(test: &str, more: &[(&str, String)]) -> (System, Collector) {
    let mut subs: Vec<(&str, String)> = more.to_vec();
    subs.extend([
        ("kind = \"circle\"", "kind = \"commands\"".into()),
        (
            "start = [0.5, -0.2, 1.0471975511965976]",
            "start = [0.0, 0.0, 0.0]".into(),
        ),
    ]);
    subs.extend(limits_at_bounds());
    let system = System::start(
        test,
        None,
        "calm",
        &subs,
        &[(
            "watchdog_timeout_ms = 100.0",
            "watchdog_timeout_ms = 400.0".into(),
        )],
    );
    // An emulated VM takes its time to start both.
    assert!(
        wait_for(Duration::from_secs(60), || system
            .daemon
            .log()
            .contains("balanced running")),
        "the daemon did not start\n{}",
        system.logs()
    );
    let collector = Collector::start(&system.name, Duration::from_secs(60));
    // A stall of an emulated VM can fault the daemon before the test begins (a stale frame):
    // armed again, as an operator would, up to twice.
    let mut running = collector.wait_for_mode(Mode::Running, Duration::from_secs(60));
    for _ in 0..2 {
        if running {
            break;
        }
        let _ = monitor_command(&system.name, &["arm"]);
        running = collector.wait_for_mode(Mode::Running, Duration::from_secs(30));
    }
    assert!(running, "never Running\n{}", system.logs());
    // Let the robot settle on its wheels.
    std::thread::sleep(Duration::from_millis(500));
    (system, collector)
}

/// The true speed of the robot at the newest truth sample.
pub fn true_speed(rec: &Recording) -> f64 {
    rec.truth.last().map_or(f64::NAN, |t| t.v)
}

/// Waits until the reference is zero and the robot at rest, and stays so for `hold`.
pub fn wait_for_rest(collector: &Collector, timeout: Duration, hold: Duration) -> bool {
    let hold_ns = hold.as_nanos() as u64;
    collector.wait_until(timeout, |rec| {
        let Some(last) = rec.truth.last() else {
            return false;
        };
        let since = last.t_ns.saturating_sub(hold_ns);
        rec.truth.first().is_some_and(|t| t.t_ns < since)
            && rec
                .truth
                .iter()
                .rev()
                .take_while(|t| t.t_ns >= since)
                .all(|t| t.v.abs() < REST_SPEED)
            && rec
                .states
                .iter()
                .rev()
                .take_while(|s| s.t_ns >= since)
                .all(|s| s.v_ref == 0.0 && s.omega_ref == 0.0)
    })
}

/// How a stop went: from `t0_ns` (CLOCK_MONOTONIC) to the first truth sample from which the
/// robot stays at rest, and the distance it covered meanwhile.
#[derive(Debug, Clone, Copy)]
pub struct Stop {
    pub speed_at_start: f64,
    pub time_to_rest_s: f64,
    pub distance_m: f64,
    /// The reference's speed at `t0_ns` and when it reached zero.
    pub v_ref_at_start: f64,
    pub ref_to_zero_s: f64,
}

pub fn stop_after(rec: &Recording, t0_ns: u64) -> Stop {
    let after: Vec<&TruthSample> = rec.truth.iter().filter(|t| t.t_ns >= t0_ns).collect();
    assert!(!after.is_empty(), "no truth after the stop");
    // The last sample that was still moving; rest starts after it.
    let moving = after.iter().rposition(|t| t.v.abs() >= REST_SPEED);
    let rest = moving.map_or(0, |i| (i + 1).min(after.len() - 1));
    let dist = |a: &TruthSample, b: &TruthSample| {
        ((b.x_world - a.x_world).powi(2) + (b.y_world - a.y_world).powi(2)).sqrt()
    };
    let states: Vec<&StateSample> = rec.states.iter().filter(|s| s.t_ns >= t0_ns).collect();
    let ref_zero = states
        .iter()
        .rposition(|s| s.v_ref != 0.0 || s.omega_ref != 0.0)
        .map_or(0, |i| (i + 1).min(states.len() - 1));
    Stop {
        speed_at_start: after[0].v,
        time_to_rest_s: (after[rest].t_ns - t0_ns) as f64 * 1e-9,
        distance_m: dist(after[0], after[rest]),
        v_ref_at_start: states.first().map_or(f64::NAN, |s| s.v_ref),
        ref_to_zero_s: states
            .get(ref_zero)
            .map_or(f64::NAN, |s| (s.t_ns - t0_ns) as f64 * 1e-9),
    }
}

/// The velocity commands the loop took in `[from_ns, to_ns)`: (t_ns, v, ω).
pub fn velocity_inputs(rec: &Recording, from_ns: u64, to_ns: u64) -> Vec<(u64, f64, f64)> {
    rec.states
        .iter()
        .filter(|s| s.t_ns >= from_ns && s.t_ns < to_ns)
        .filter(|s| s.input == LoopInput::SetVelocity.code())
        .map(|s| (s.t_ns, s.input_v, s.input_omega))
        .collect()
}

/// Median and 99th percentile (nearest rank) of `xs`.
pub fn p50_p99(xs: &mut [f64]) -> (f64, f64) {
    assert!(!xs.is_empty());
    xs.sort_by(f64::total_cmp);
    let rank = |q: f64| xs[((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len()) - 1];
    (rank(0.5), rank(0.99))
}

/// The number `key = …` in the daemon's configuration file `system` was started with (the
/// first such line, comments left out).
pub fn config_number(system: &System, key: &str) -> Option<f64> {
    let text = std::fs::read_to_string(system.dir.join("paper.toml")).unwrap();
    text.lines()
        .filter_map(|l| l.split('#').next())
        .filter_map(|l| l.trim().strip_prefix(key))
        .filter_map(|l| l.trim().strip_prefix('='))
        .find_map(|v| v.trim().parse().ok())
}

/// When the reference must be at rest after the last renewal of a velocity `v_ref`: the lease
/// (500 ms, its documented default, where the file leaves it out), then the ramp at
/// `health.stop_decel_m_s2`, and 10 % on top.
pub fn lease_stop_bound_s(system: &System, v_ref: f64) -> f64 {
    let lease_s = config_number(system, "velocity_lease_ms").unwrap_or(500.0) * 1e-3;
    let decel = config_number(system, "stop_decel_m_s2").expect("health.stop_decel_m_s2");
    1.1 * (lease_s + v_ref.abs() / decel)
}

/// Waits up to `timeout` for `cond`.
pub fn wait_for(timeout: Duration, cond: impl Fn() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}
