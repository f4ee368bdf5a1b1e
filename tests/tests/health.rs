//! Drive and battery health against the simulator's battery and motors, real processes on the
//! shm bus: a weak battery refuses the arm, stops tracking while the robot keeps balancing,
//! refuses velocity commands, recovers, and at its stop level comes to rest before idling; a
//! hot motor derates its wheel and the robot keeps balancing; a motor whose torque estimate
//! stays at zero is a fault; drives that send no telemetry by themselves are asked for it.

use std::time::Duration;

use e2e::*;
use ipc_types::{Cause, EventSample, HealthLevel, HealthSample, Mode};

fn cause(e: &EventSample) -> Cause {
    Cause::try_from(e.cause).unwrap_or(Cause::None)
}

fn events(rec: &Recording) -> String {
    let t0 = rec.events.first().map_or(0, |e| e.t_ns);
    rec.events
        .iter()
        .map(|e| {
            let t = e.t_ns.saturating_sub(t0) as f64 * 1e-9;
            format!("{t:7.3} s {} -> {}: {}\n", cause(e), e.to, e.detail)
        })
        .collect()
}

fn last_health(rec: &Recording) -> Option<HealthSample> {
    rec.health.last().copied()
}

/// A weak battery (nearly empty, 0.35 Ω) with accessory loads on it: at rest 3.55 V a cell;
/// 3 A over [0, 8) s and [16, 24) s sag it to 3.38 V, below the limp level; 5.5 A from 34 s
/// to 3.23 V, below the stop level.
fn weak_battery() -> Vec<(&'static str, String)> {
    vec![
        ("soc_start = 0.9", "soc_start = 0.09".into()),
        (
            "internal_resistance_ohm = 0.1",
            "internal_resistance_ohm = 0.35".into(),
        ),
        (
            "dead_motor = \"none\"",
            "dead_motor = \"none\"\naccessory_loads = [\
             { from_s = 0.0, to_s = 8.0, current_a = 3.0 }, \
             { from_s = 16.0, to_s = 24.0, current_a = 3.0 }, \
             { from_s = 34.0, to_s = 60.0, current_a = 5.5 }]"
                .into(),
        ),
    ]
}

#[test]
fn a_weak_battery_refuses_the_arm_stops_tracking_upright_recovers_and_stops_in_control() {
    let System {
        name, daemon, sim, ..
    } = System::start(
        "health-battery",
        None,
        "circle",
        &[("arm_on_start = true", "arm_on_start = false".into())],
        &weak_battery(),
    );
    let logs = || format!("{}\n--- sim ---\n{}", daemon.log(), sim.log());
    let collector = Collector::start(&name, Duration::from_secs(20));
    let limp =
        |r: &Recording| last_health(r).is_some_and(|h| h.battery_level == HealthLevel::Limp.code());
    assert!(
        collector.wait_until(Duration::from_secs(6), limp),
        "the sagging battery never read Limp\n{}",
        logs()
    );

    // 1. On the stand, sagging under the accessory: the arm is refused, with the reason.
    let (status, out) = monitor_command(&name, &["arm"]);
    assert!(!status.success(), "arm accepted on a low battery: {out}");
    assert!(out.contains("the battery is low"), "{out}");
    std::thread::sleep(Duration::from_millis(300));
    assert_ne!(
        collector.snapshot().states.last().unwrap().mode,
        Mode::Arming.code()
    );

    // 2. The accessory stops at 8 s: the battery recovers past the hysteresis; arming works.
    let recovered =
        |r: &Recording| last_health(r).is_some_and(|h| h.battery_level <= HealthLevel::Warn.code());
    assert!(
        collector.wait_until(Duration::from_secs(12), recovered),
        "the battery never recovered\n{}",
        logs()
    );
    let (status, out) = monitor_command(&name, &["arm"]);
    assert!(
        status.success(),
        "arm refused after recovery: {out}\n{}",
        logs()
    );
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(5)),
        "not Running\n{}",
        logs()
    );

    // 3. From 16 s the accessory again: tracking stops, the robot keeps balancing.
    let running_at = collector
        .snapshot()
        .first_event_to(Mode::Running)
        .unwrap()
        .t_ns;
    let is_limp = |e: &EventSample| {
        cause(e) == Cause::LowBattery && e.t_ns > running_at && e.detail.as_str().contains("limp")
    };
    let stopped = |r: &Recording| r.events.iter().any(is_limp);
    assert!(
        collector.wait_until(Duration::from_secs(16), stopped),
        "tracking never stopped\n{}",
        logs()
    );
    // The ramp from 0.2 m/s at 0.5 m/s² takes 0.4 s: let its samples arrive.
    std::thread::sleep(Duration::from_millis(600));
    let rec = collector.snapshot();
    let event = rec.events.iter().find(|e| is_limp(e)).unwrap();
    // The reference starts coming to rest in the period of the event, or the next.
    let ramp_from = rec
        .states
        .windows(2)
        .find(|w| w[0].t_ns >= event.t_ns && w[1].v_ref < w[0].v_ref)
        .map(|w| w[0].seq)
        .expect("the reference never slowed");
    let event_seq = rec
        .states
        .iter()
        .find(|s| s.t_ns == event.t_ns)
        .unwrap()
        .seq;
    assert!(
        ramp_from <= event_seq + 1,
        "reference slowed at period {ramp_from}, event at {event_seq}"
    );
    let (status, out) = monitor_command(&name, &["velocity", "0.1", "0.0"]);
    assert!(
        !status.success() && out.contains("velocity command refused"),
        "{out}"
    );
    std::thread::sleep(Duration::from_secs(2));
    let rec = collector.snapshot();
    let last = rec.states.last().unwrap();
    assert_eq!(
        last.mode,
        Mode::Running.code(),
        "still balancing\n{}",
        events(&rec)
    );
    assert_eq!(
        (last.v_ref, last.omega_ref),
        (0.0, 0.0),
        "the reference is at rest"
    );
    let max_theta = rec
        .states
        .iter()
        .filter(|s| s.t_ns >= event.t_ns)
        .map(|s| s.theta.abs())
        .fold(0.0, f64::max);
    assert!(
        max_theta < 0.2,
        "|theta| reached {max_theta} rad while stopping"
    );

    // 4. The accessory stops at 24 s: velocity commands are taken again.
    assert!(
        collector.wait_until(Duration::from_secs(12), |r| {
            r.events
                .iter()
                .filter(|e| cause(e) == Cause::LowBattery)
                .count()
                >= 3
                && recovered(r)
        }),
        "no recovery while running\n{}",
        events(&collector.snapshot())
    );
    // Zero: a velocity step on this battery would sag it into the drives' undervoltage trip
    // (the simulator's 0.35 Ω pack sags 7 V under the 21 A of a 0.1 m/s step).
    let (status, out) = monitor_command(&name, &["velocity", "0.0", "0.0"]);
    assert!(status.success(), "velocity refused after recovery: {out}");

    // 5. 5.5 A from 34 s: the stop level. The reference comes to rest, then the drives idle.
    let idled = |r: &Recording| {
        r.events
            .iter()
            .any(|e| e.to == Mode::Fault.code() && cause(e) == Cause::LowBattery)
    };
    assert!(
        collector.wait_until(Duration::from_secs(20), idled),
        "no controlled stop\n{}",
        logs()
    );
    let rec = collector.finish();
    let fault = rec
        .events
        .iter()
        .find(|e| e.to == Mode::Fault.code())
        .unwrap();
    assert_eq!(cause(fault), Cause::LowBattery, "{}", events(&rec));
    assert!(
        fault.detail.as_str().starts_with("controlled stop after"),
        "{}",
        fault.detail
    );
    // The period that idles the drives measured the robot nearly still, the reference at rest.
    let stop_period = rec.states.iter().find(|s| s.t_ns == fault.t_ns).unwrap();
    let before = rec
        .states
        .iter()
        .rev()
        .find(|s| s.t_ns < fault.t_ns)
        .unwrap();
    assert_eq!(before.v_ref, 0.0, "at rest before idling");
    assert!(stop_period.v.abs() < 0.05, "v = {}", stop_period.v);
    assert!(
        rec.events
            .iter()
            .all(|e| !(e.to == Mode::Fault.code() && cause(e) == Cause::Tilt)),
        "fell: {}",
        events(&rec)
    );
    eprintln!("{}", events(&rec));
}

#[test]
fn a_hot_motor_derates_its_wheel_and_the_robot_keeps_balancing() {
    let System {
        name, daemon, sim, ..
    } = System::start(
        "health-hot",
        None,
        "circle",
        &[],
        &[(
            "motor_temp_start_c = [25.0, 25.0]",
            "motor_temp_start_c = [90.0, 25.0]".into(),
        )],
    );
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "not Running\n{}\n{}",
        daemon.log(),
        sim.log()
    );
    std::thread::sleep(Duration::from_secs(10));
    let rec = collector.finish();
    let h = last_health(&rec).unwrap();
    // 90 °C between 80 and 100 is three quarters of the torque limit (the motor cools slowly
    // from there), on the right wheel only.
    let expected = 1.0 - 0.5 * (h.drives[0].motor_temp_c - 80.0) / 20.0;
    assert!((h.drives[0].derate - expected).abs() < 0.002, "{h:?}");
    assert!(h.drives[0].derate < 0.8, "{h:?}");
    assert_eq!(h.drives[1].derate, 1.0);
    assert_eq!(h.thermal_level, HealthLevel::Warn.code());
    assert!(
        rec.events
            .iter()
            .any(|e| cause(e) == Cause::OverTemperature && e.detail.as_str().contains("at 75 %")),
        "{}",
        events(&rec)
    );
    let t = rec.tracking();
    assert!(t.running_s > 9.0, "{t:?}\n{}", events(&rec));
    assert!(t.max_abs_theta < 0.2, "{t:?}");
    assert!(
        rec.events.iter().all(|e| e.to != Mode::Fault.code()),
        "{}",
        events(&rec)
    );
    eprintln!(
        "hot motor: derate {:.3}, motor {:.1} C, tracking {t:?}",
        h.drives[0].derate, h.drives[0].motor_temp_c
    );
}

#[test]
fn a_motor_whose_torque_estimate_stays_at_zero_is_a_stall_fault() {
    let System {
        name, daemon, sim, ..
    } = System::start(
        "health-dead",
        None,
        "circle",
        &[],
        &[("dead_motor = \"none\"", "dead_motor = \"right\"".into())],
    );
    let collector = Collector::start(&name, Duration::from_secs(20));
    let faulted = |r: &Recording| r.events.iter().any(|e| e.to == Mode::Fault.code());
    assert!(
        collector.wait_until(Duration::from_secs(20), faulted),
        "no fault\n{}\n{}",
        daemon.log(),
        sim.log()
    );
    let rec = collector.finish();
    let fault = rec.first_event_to(Mode::Fault).unwrap();
    assert_eq!(cause(fault), Cause::MotorStall, "{}", events(&rec));
    assert!(
        fault.detail.as_str().starts_with("right motor:"),
        "{}",
        fault.detail
    );
    let armed = rec.first_event_to(Mode::Running).unwrap();
    let after_ms = (fault.t_ns - armed.t_ns) as f64 * 1e-6;
    // The stall time (200 ms) from the first telemetry that disagrees, which comes within a
    // telemetry period of the first torque that cannot be produced.
    assert!(
        after_ms < 1000.0,
        "the fault came {after_ms:.0} ms after arming"
    );
    eprintln!(
        "dead motor: MotorStall {after_ms:.0} ms after Running: {}",
        fault.detail
    );
}

#[test]
fn drives_that_send_no_telemetry_are_asked_for_it() {
    let System {
        name, daemon, sim, ..
    } = System::start(
        "health-rtr",
        None,
        "circle",
        &[],
        &[(
            "telemetry_interval_ms = 50.0",
            "telemetry_interval_ms = 0.0".into(),
        )],
    );
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running without cyclic telemetry\n{}\n{}",
        daemon.log(),
        sim.log()
    );
    std::thread::sleep(Duration::from_secs(4));
    let rec = collector.finish();
    assert!(
        rec.events.iter().all(|e| cause(e) != Cause::TelemetryStale),
        "{}",
        events(&rec)
    );
    let h = last_health(&rec).unwrap();
    for d in h.drives {
        // Each message asked for once it is 75 ms old, answered within a period or two.
        assert!(d.oldest_ms <= 120, "{h:?}");
        assert!(d.bus_voltage_v > 20.0 && d.fw == [0, 6, 10, 0], "{h:?}");
    }
}
