//! Whatever configuration `DaemonConfig::load` (the one path of `check-config` and `run`)
//! accepts stays inside the documented bounds, gives a loop that `run` builds, and stops the
//! robot within the documented time of a silent sensor or drive; whatever it refuses names
//! the key.

use std::path::{Path, PathBuf};

use daemon::config::{bounds, DaemonConfig, LoadError};
use daemon::run::loop_setup;
use daemon::safety::{DriveStatus, Observation, Request, Safety};
use ipc_types::Mode;
use proptest::prelude::*;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One randomised configuration: the keys that bound the robot's protection.
#[derive(Debug, Clone)]
struct Knobs {
    rate_hz: f64,
    heartbeat_timeout_ms: f64,
    arming_timeout_ms: f64,
    sensor_stale_periods: u32,
    sensor_stale_min_ms: f64,
    torque_per_wheel_nm: f64,
    motor_torque_max_nm: f64,
    gear_ratio: f64,
    bitrate: u32,
    stats_interval_ms: f64,
    max_speed_m_s: f64,
    velocity_lease_ms: f64,
}

/// Plausible values, values just past a bound and absurd ones, in one strategy.
fn number(plausible: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
    prop_oneof![
        40 => plausible,
        1 => prop::sample::select(vec![
            0.0, -1.0, 1e-9, 1e9, 1e30, 1e300, f64::INFINITY, f64::NAN, 100.0, 100.1, 500.0,
            500.1, 50.0, 49.9, 10_000.0, 10_000.1,
        ]),
        1 => 0.0..1e6f64,
    ]
}

fn knobs() -> impl Strategy<Value = Knobs> {
    (
        (
            number(45.0..1100.0),
            number(5.0..550.0),
            number(10.0..10_500.0),
            prop_oneof![40 => 1u32..60, 1 => Just(0u32), 1 => Just(u32::MAX)],
            number(1.0..110.0),
        ),
        (
            number(0.5..12.0),
            number(0.5..20.0),
            number(0.5..8.0),
            prop_oneof![40 => 500_000u32..1_050_000, 1 => Just(0u32), 1 => Just(u32::MAX)],
            number(5.0..2000.0),
            number(0.1..5.0),
            number(90.0..2100.0),
        ),
    )
        .prop_map(
            |(
                (
                    rate_hz,
                    heartbeat_timeout_ms,
                    arming_timeout_ms,
                    sensor_stale_periods,
                    sensor_stale_min_ms,
                ),
                (
                    torque_per_wheel_nm,
                    motor_torque_max_nm,
                    gear_ratio,
                    bitrate,
                    stats_interval_ms,
                    max_speed_m_s,
                    velocity_lease_ms,
                ),
            )| Knobs {
                rate_hz,
                heartbeat_timeout_ms,
                arming_timeout_ms,
                sensor_stale_periods,
                sensor_stale_min_ms,
                torque_per_wheel_nm,
                motor_torque_max_nm,
                gear_ratio,
                bitrate,
                stats_interval_ms,
                max_speed_m_s,
                velocity_lease_ms,
            },
        )
}

/// TOML's spelling of a float (it has `nan` and `inf`, not Rust's `NaN`).
fn toml_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{v:?}")
    }
}

/// paper.toml with the knobs substituted, written beside a copy of robot.toml.
fn write_config(dir: &Path, k: &Knobs) -> PathBuf {
    let mut text = std::fs::read_to_string(repo().join("deploy/config/paper.toml")).unwrap();
    let mut set = |key: &str, value: String| {
        let at = text
            .lines()
            .find(|l| l.starts_with(&format!("{key} = ")))
            .unwrap_or_else(|| panic!("{key} not in paper.toml"))
            .to_string();
        text = text.replacen(&at, &format!("{key} = {value}"), 1);
    };
    set("rate_hz", toml_f64(k.rate_hz));
    set("heartbeat_timeout_ms", toml_f64(k.heartbeat_timeout_ms));
    set("arming_timeout_ms", toml_f64(k.arming_timeout_ms));
    set("sensor_stale_periods", k.sensor_stale_periods.to_string());
    set("sensor_stale_min_ms", toml_f64(k.sensor_stale_min_ms));
    set("torque_per_wheel_nm", toml_f64(k.torque_per_wheel_nm));
    set("motor_torque_max_nm", toml_f64(k.motor_torque_max_nm));
    set("gear_ratio", toml_f64(k.gear_ratio));
    set("bitrate", k.bitrate.to_string());
    set("stats_interval_ms", toml_f64(k.stats_interval_ms));
    set("max_speed_m_s", toml_f64(k.max_speed_m_s));
    set("velocity_lease_ms", toml_f64(k.velocity_lease_ms));
    std::fs::create_dir_all(dir).unwrap();
    std::fs::copy(
        repo().join("deploy/config/robot.toml"),
        dir.join("robot.toml"),
    )
    .unwrap();
    let path = dir.join("paper.toml");
    std::fs::write(&path, text).unwrap();
    path
}

const MS: f64 = 1e6;

/// Drives the safety machine of an accepted configuration to Running, lets `silent` (a sensor
/// or a drive) go quiet right after a wake-up, and returns the time from its last frame to the
/// first period that commands zero torque, ns.
fn silence_to_zero_torque_ns(cfg: &DaemonConfig, drive_silent: bool) -> u64 {
    let setup = loop_setup(cfg);
    let period = setup.period_ns;
    let mut safety = Safety::new(setup.thresholds);
    let healthy = |now: u64| Observation {
        now_ns: now,
        sensor_last_ns: [Some(now); 4],
        drives: [DriveStatus {
            last_heartbeat_ns: Some(now),
            closed_loop: true,
            axis_error: 0,
        }; 2],
        theta: 0.01,
        measurement_finite: true,
        bus_off: false,
        bus_errors: 0,
        request: None,
        foreign: None,
        health: daemon::health::HealthGate::default(),
    };
    // The daemon listens for another controller first; then it is armed, and Running once the
    // drives have answered the arm's Clear_Errors.
    let mut now = period;
    safety.step(&healthy(now));
    while now < period + setup.thresholds.foreign_quiet_ns {
        now += period;
        safety.step(&healthy(now));
    }
    now += period;
    safety.step(&Observation {
        request: Some(Request::Arm),
        ..healthy(now)
    });
    let armed_at = now;
    while safety.step(&healthy(now)).mode != Mode::Running {
        now += period;
        assert!(
            now - armed_at < 1_000_000_000,
            "not Running 1 s after arming"
        );
    }
    // The last frame arrives just after this wake-up: it is taken off the bus (and stamped)
    // at the next one.
    let last_frame_at = now + 1;
    now += period;
    let stamped = now;
    loop {
        let mut o = healthy(now);
        if drive_silent {
            o.drives[1].last_heartbeat_ns = Some(stamped);
        } else {
            o.sensor_last_ns[0] = Some(stamped);
        }
        let d = safety.step(&o);
        if d.zero_torque {
            assert_eq!(d.mode, Mode::Fault);
            return now - last_frame_at;
        }
        now += period;
        assert!(
            now - last_frame_at < 10_000_000_000,
            "still running 10 s after the silence"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn accepted_configurations_stay_in_bounds_and_stop_in_time(k in knobs()) {
        let dir = std::env::temp_dir().join(format!("balanced-bounds-{}", std::process::id()));
        let path = write_config(&dir, &k);
        match DaemonConfig::load(&path) {
            Ok(cfg) => {
                // An independent reading of each bound.
                prop_assert!(bounds::RATE_HZ.contains(&k.rate_hz), "{k:?}");
                prop_assert!(k.heartbeat_timeout_ms > 0.0 && k.heartbeat_timeout_ms <= 500.0);
                prop_assert!(k.arming_timeout_ms >= 200.0 && k.arming_timeout_ms <= 10_000.0);
                prop_assert!(k.sensor_stale_min_ms > 0.0 && k.sensor_stale_min_ms <= 100.0);
                prop_assert!(k.sensor_stale_periods as f64 * 1e3 / k.rate_hz <= 100.0);
                prop_assert!(k.torque_per_wheel_nm <= k.motor_torque_max_nm * k.gear_ratio);
                prop_assert!(k.motor_torque_max_nm <= 100.0 && k.gear_ratio <= 100.0);
                prop_assert!(cfg.bus_load.load <= 1.0);
                prop_assert!(cfg.sensor_stale_ns() as f64 <= 100.0 * MS);
                // What `run` does with it before the bus: builds the loop, infallibly.
                let setup = loop_setup(&cfg);
                prop_assert_eq!(setup.period_ns, cfg.period_ns());
                // The loop runs on the limits the worst-case figures are computed from.
                prop_assert_eq!(setup.thresholds.sensor_stale_ns, cfg.sensor_stale_ns());
                prop_assert_eq!(setup.thresholds.heartbeat_timeout_ns, cfg.heartbeat_timeout_ns());
                prop_assert!(setup.period_ns > 0);
                // Commanded motion needs a live operator: never held for long, never forever.
                prop_assert!(k.velocity_lease_ms >= 100.0 && k.velocity_lease_ms <= 2000.0, "{k:?}");
                prop_assert_eq!(setup.velocity_lease_ns, (k.velocity_lease_ms * MS) as u64);
                // And the protection holds in time.
                let sensor = silence_to_zero_torque_ns(&cfg, false) as f64;
                let drive = silence_to_zero_torque_ns(&cfg, true) as f64;
                prop_assert!(sensor <= bounds::SENSOR_SILENCE_TO_ZERO_TORQUE_MS_MAX * MS, "{sensor} ns {k:?}");
                prop_assert!(drive <= bounds::DRIVE_SILENCE_TO_ZERO_TORQUE_MS_MAX * MS, "{drive} ns {k:?}");
                prop_assert!(sensor <= cfg.worst_sensor_silence_to_zero_torque_ns() as f64);
                prop_assert!(drive <= cfg.worst_drive_silence_to_zero_torque_ns() as f64);
            }
            Err(e) => {
                let text = e.to_string();
                let named = [
                    "rate_hz", "drives.heartbeat_timeout_ms", "drives.arming_timeout_ms",
                    "safety.sensor_stale_periods", "safety.sensor_stale_min_ms",
                    "limits.torque_per_wheel_nm", "drives.motor_torque_max_nm",
                    "drives.gear_ratio", "bus.bitrate", "ipc.stats_interval_ms",
                    "reference.max_speed_m_s", "reference.v", "controller.",
                    "health.stall.torque_tolerance_nm", "commands.velocity_lease_ms",
                ]
                .iter()
                .any(|key| text.contains(key));
                // TOML itself refuses a u32 out of range or a float where an integer goes.
                let parse = matches!(&e, LoadError::Config(settings::ConfigError::Parse { .. }));
                prop_assert!(named || parse, "{text}");
            }
        }
    }
}

#[test]
fn the_random_configurations_are_both_accepted_and_refused() {
    // The property above says nothing unless it sees both sides often.
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let dir = std::env::temp_dir().join(format!("balanced-bounds-mix-{}", std::process::id()));
    let n = 300;
    let accepted = (0..n)
        .filter(|_| {
            let k = knobs().new_tree(&mut runner).unwrap().current();
            DaemonConfig::load(&write_config(&dir, &k)).is_ok()
        })
        .count();
    eprintln!("{accepted} of {n} random configurations accepted");
    assert!(
        accepted >= n / 15 && accepted <= n * 9 / 10,
        "{accepted} of {n} accepted"
    );
}

#[test]
fn the_documented_worst_cases_are_the_bounds() {
    assert_eq!(bounds::PERIOD_MS_MAX, 20.0);
    assert_eq!(bounds::SENSOR_SILENCE_TO_ZERO_TORQUE_MS_MAX, 140.0);
    assert_eq!(bounds::DRIVE_SILENCE_TO_ZERO_TORQUE_MS_MAX, 540.0);
    let docs = std::fs::read_to_string(repo().join("docs/daemon.md")).unwrap();
    for figure in ["140 ms", "540 ms"] {
        assert!(
            docs.contains(figure),
            "docs/daemon.md does not state {figure}"
        );
    }
}

#[test]
fn the_slowest_accepted_configuration_stops_within_the_bounds() {
    // Every bound at its limit at once: the slowest rate, the longest staleness and timeout.
    let k = Knobs {
        rate_hz: 50.0,
        heartbeat_timeout_ms: 500.0,
        arming_timeout_ms: 10_000.0,
        sensor_stale_periods: 5,
        sensor_stale_min_ms: 100.0,
        torque_per_wheel_nm: 10.0,
        motor_torque_max_nm: 10.0,
        gear_ratio: 1.0,
        bitrate: 1_000_000,
        stats_interval_ms: 200.0,
        max_speed_m_s: 0.5,
        velocity_lease_ms: 2000.0,
    };
    let dir = std::env::temp_dir().join(format!("balanced-bounds-edge-{}", std::process::id()));
    let cfg = DaemonConfig::load(&write_config(&dir, &k)).expect("the edge is accepted");
    let sensor = silence_to_zero_torque_ns(&cfg, false) as f64 / MS;
    let drive = silence_to_zero_torque_ns(&cfg, true) as f64 / MS;
    // The limit is "older than": the first wake-up past 100 ms after the stamp, one period later.
    eprintln!("slowest edge: sensor silent to zero torque {sensor} ms, drive {drive} ms");
    assert!(sensor > 100.0 && sensor <= 140.0, "{sensor} ms");
    assert!(drive > 500.0 && drive <= 540.0, "{drive} ms");
}
