use super::*;

const MS: u64 = 1_000_000;

/// The shipped `[health]`: 6 cells at 3.5 / 3.4 / 3.3 V, FET 80–95 °C, motor 80–100 °C.
fn limits() -> HealthLimits {
    HealthLimits {
        telemetry_period_ns: 50 * MS,
        stale_ns: 150 * MS,
        publish_every_ns: 50 * MS,
        cells: 6.0,
        internal_resistance_ohm: 0.1,
        filter_s: 0.5,
        cell_v: [3.5, 3.4, 3.3],
        cell_hysteresis_v: 0.1,
        fet_c: (80.0, 95.0),
        motor_c: (80.0, 100.0),
        derate_floor: 0.5,
        temperature_hysteresis_c: 5.0,
        stall_torque_nm: 0.3,
        stall_iq_a: 4.0,
        stall_relative: 0.3,
        stall_ns: 200 * MS,
        stop_timeout_ns: 4000 * MS,
    }
}

/// Drives that have just reported: `volts` on the bus, these temperatures, torques on target.
fn drives(at: u64, volts: f32, motor_c: [f32; 2]) -> [DriveTelemetry; 2] {
    let one = |motor: f32| DriveTelemetry {
        readings: [
            Some(Stamped {
                at_ns: at,
                values: [volts, 1.0],
            }),
            Some(Stamped {
                at_ns: at,
                values: [40.0, motor],
            }),
            Some(Stamped {
                at_ns: at,
                values: [5.0, 5.1],
            }),
            Some(Stamped {
                at_ns: at,
                values: [0.4, 0.41],
            }),
        ],
        fw: None,
        torque_command_nm: 0.4,
    };
    [one(motor_c[0]), one(motor_c[1])]
}

/// Runs 50 ms telemetry at `volts` from `from` for `for_ms`, returning the last decision.
fn feed(h: &mut Health, from: u64, for_ms: u64, volts: f32, running: bool) -> HealthDecision {
    let mut last = None;
    for k in 0..=for_ms / 50 {
        let at = from + k * 50 * MS;
        last = Some(h.step(at, &drives(at, volts, [40.0; 2]), running, false));
    }
    last.unwrap()
}

#[test]
fn a_level_is_entered_at_its_threshold_and_left_past_the_hysteresis() {
    use HealthLevel::*;
    let t = [3.5, 3.4, 3.3];
    let l = |v, now| level_with_hysteresis(v, now, &t, true, 0.1);
    assert_eq!(l(3.6, Ok), Ok);
    assert_eq!(l(3.49, Ok), Warn);
    assert_eq!(l(3.39, Ok), Limp, "straight to the level the value is at");
    assert_eq!(l(3.29, Warn), Stop);
    assert_eq!(
        l(3.45, Limp),
        Limp,
        "above the limp threshold, not past the hysteresis"
    );
    assert_eq!(l(3.51, Limp), Warn);
    assert_eq!(l(3.61, Limp), Ok);
    // Rising values (temperatures) the other way round.
    let hot = |c, now| level_with_hysteresis(c, now, &[80.0, 100.0], false, 5.0);
    assert_eq!(hot(100.5, Warn), Limp);
    assert_eq!(hot(97.0, Limp), Limp);
    assert_eq!(hot(94.0, Limp), Warn);
    assert_eq!(hot(74.0, Warn), Ok);
}

#[test]
fn a_sag_shorter_than_the_filter_does_not_stop_a_sustained_one_does_in_its_own_period() {
    let mut h = Health::new(limits());
    let d = feed(&mut h, 0, 2000, 22.8, true);
    assert_eq!(d.level, HealthLevel::Ok, "3.8 V/cell");
    // One telemetry period at 20.0 V (3.33 V/cell): the filter moves a tenth of the way.
    let d = h.step(2050 * MS, &drives(2050 * MS, 20.0, [40.0; 2]), true, false);
    assert!(d.level <= HealthLevel::Warn && !d.stop_tracking, "{d:?}");
    let d = feed(&mut h, 2100 * MS, 300, 22.8, true);
    assert_eq!(d.level, HealthLevel::Ok, "recovered from the blip");
    // A reading below the stop level (19 V, 3.17 V/cell) stops tracking in its own period.
    let mut sag = Health::new(limits());
    feed(&mut sag, 0, 2000, 22.8, true);
    let d = sag.step(2050 * MS, &drives(2050 * MS, 19.0, [40.0; 2]), true, false);
    assert!(d.stop_tracking && d.level == HealthLevel::Limp, "{d:?}");
    assert!(d.gate.fault.is_none(), "no controlled stop on one reading");
    // Held at 20.1 V (3.35 V/cell): limp once the filtered value crosses 3.4, and the
    // decision comes in the period of the reading that crosses it.
    let mut at = 2500 * MS;
    let crossed = loop {
        at += 50 * MS;
        let d = h.step(at, &drives(at, 20.1, [40.0; 2]), true, false);
        if d.stop_tracking {
            break at;
        }
        assert!(at < 6000 * MS, "never stopped tracking");
    };
    let (v, _, _) = h.battery();
    assert!(v / 6.0 < 3.4 && v / 6.0 > 3.35, "{v}");
    // A first-order filter of 0.5 s reaches 3.4 from 3.8 on a 3.35 step at ln(9) τ ≈ 1.1 s.
    let lag_ms = (crossed - 2550 * MS) / MS;
    assert!((950..=1250).contains(&lag_ms), "{lag_ms} ms");
    let d = h.step(crossed + MS, &drives(crossed, 20.1, [40.0; 2]), true, false);
    assert_eq!(d.level, HealthLevel::Limp);
    assert_eq!(d.tracking_blocked, Some(Cause::LowBattery));
    assert_eq!(
        d.gate.arm_refusal.map(|r| r.cause()),
        Some(Cause::LowBattery)
    );
    assert!(d.gate.fault.is_none(), "limp keeps balancing");
}

#[test]
fn arming_is_refused_on_a_low_battery_but_only_waits_for_missing_telemetry() {
    let mut h = Health::new(limits());
    let d = h.step(0, &[DriveTelemetry::default(); 2], false, false);
    assert_eq!(
        d.gate.arm_refusal, None,
        "nothing measured: arming will ask"
    );
    assert!(!d.gate.ready, "but does not complete without it");
    assert_eq!(d.event, None, "no event for telemetry while not running");
    let d = feed(&mut h, 0, 3000, 20.0, false);
    let refusal = d.gate.arm_refusal.unwrap();
    let why = refusal.describe();
    assert_eq!(refusal.cause(), Cause::LowBattery);
    assert!(
        why.as_str().starts_with("arm refused: battery 3.3"),
        "{why}"
    );
    assert!(!d.gate.ready);
    let d = feed(&mut h, 3050 * MS, 3000, 21.3, false);
    assert_eq!(
        d.level,
        HealthLevel::Warn,
        "3.55 V/cell: past the limp hysteresis"
    );
    assert!(d.gate.arm_refusal.is_none() && d.gate.ready);
}

#[test]
fn a_hot_motor_derates_its_wheel_linearly_and_stops_tracking_over_the_maximum() {
    let mut h = Health::new(limits());
    let at = 10 * MS;
    let d = h.step(at, &drives(at, 24.0, [90.0, 40.0]), true, false);
    assert_eq!(
        d.torque_scale,
        [0.75, 1.0],
        "halfway from 80 to 100 °C: 75 %"
    );
    assert_eq!(d.level, HealthLevel::Warn);
    assert!(!d.stop_tracking);
    let (cause, text) = d.event.unwrap();
    assert_eq!(cause, Cause::OverTemperature);
    assert!(
        text.as_str()
            .contains("right drive warning: torque limit at 75 %"),
        "{text}"
    );
    let d = h.step(
        at + 50 * MS,
        &drives(at + 50 * MS, 24.0, [101.0, 40.0]),
        true,
        false,
    );
    assert_eq!(d.torque_scale, [0.5, 1.0], "the floor at the maximum");
    assert!(d.stop_tracking && d.gate.fault.is_none());
    assert_eq!(d.tracking_blocked, Some(Cause::OverTemperature));
    // Back below the maximum but not past the hysteresis: still stopped.
    let d = h.step(
        at + 100 * MS,
        &drives(at + 100 * MS, 24.0, [97.0, 40.0]),
        true,
        false,
    );
    assert!(d.stop_tracking);
    let d = h.step(
        at + 150 * MS,
        &drives(at + 150 * MS, 24.0, [94.0, 40.0]),
        true,
        false,
    );
    assert!(!d.stop_tracking && d.level == HealthLevel::Warn);
    // FETs count too: 87.5 °C is halfway from 80 to 95.
    let mut hot_fet = drives(at + 200 * MS, 24.0, [40.0; 2]);
    hot_fet[1].readings[Telemetry::Temperature as usize] = Some(Stamped {
        at_ns: at + 200 * MS,
        values: [87.5, 40.0],
    });
    let d = h.step(at + 200 * MS, &hot_fet, true, false);
    assert_eq!(d.torque_scale, [1.0, 0.75]);
}

#[test]
fn a_motor_whose_estimate_stays_at_zero_is_a_fault_after_the_stall_time() {
    let mut h = Health::new(limits());
    let mut dead = |at: u64, target: f32| {
        let mut d = drives(at, 24.0, [40.0; 2]);
        d[0].readings[Telemetry::Torques as usize] = Some(Stamped {
            at_ns: at,
            values: [target, 0.0],
        });
        h.step(at + MS, &d, true, false)
    };
    assert!(dead(0, 1.0).gate.fault.is_none());
    // A set-point within the tolerance neither counts nor clears.
    assert!(dead(50 * MS, 0.1).gate.fault.is_none());
    assert!(dead(100 * MS, -1.2).gate.fault.is_none());
    assert!(dead(150 * MS, 0.9).gate.fault.is_none());
    let d = dead(200 * MS, 1.1);
    let (cause, text) = d.gate.fault.expect("200 ms of disagreement");
    assert_eq!(cause, Cause::MotorStall);
    assert!(
        text.as_str()
            .starts_with("right motor: torque estimate 0.00 N·m against 1.10"),
        "{text}"
    );
    // A motor that agrees resets the clock.
    let mut h = Health::new(limits());
    let mut step = |at: u64, estimate: f32| {
        let mut d = drives(at, 24.0, [40.0; 2]);
        d[1].readings[Telemetry::Torques as usize] = Some(Stamped {
            at_ns: at,
            values: [1.0, estimate],
        });
        h.step(at + MS, &d, true, false).gate.fault
    };
    for k in 0..20 {
        let estimate = if k % 3 == 2 { 0.95 } else { 0.0 };
        assert_eq!(step(k * 50 * MS, estimate), None, "period {k}");
    }
    // And a stopped robot is not judged.
    let mut h = Health::new(limits());
    for k in 0..10 {
        let mut d = drives(k * 50 * MS, 24.0, [40.0; 2]);
        d[0].readings[Telemetry::Iq as usize] = Some(Stamped {
            at_ns: k * 50 * MS,
            values: [10.0, 0.0],
        });
        assert!(h.step(k * 50 * MS, &d, false, false).gate.fault.is_none());
    }
}

#[test]
fn silent_telemetry_stops_tracking_while_running_with_its_name_and_age() {
    let mut h = Health::new(limits());
    feed(&mut h, 0, 500, 24.0, true);
    let mut d = drives(500 * MS, 24.0, [40.0; 2]);
    d[1].readings[Telemetry::Temperature as usize] = Some(Stamped {
        at_ns: 400 * MS,
        values: [40.0, 40.0],
    });
    let decision = h.step(551 * MS, &d, true, false);
    assert!(decision.stop_tracking);
    assert_eq!(decision.tracking_blocked, Some(Cause::TelemetryStale));
    let (cause, text) = decision.event.unwrap();
    assert_eq!(cause, Cause::TelemetryStale);
    assert_eq!(
        text.as_str(),
        "left drive's Get_Temperature silent for 151 ms (limit 150 ms)"
    );
    let decision = h.step(600 * MS, &drives(600 * MS, 24.0, [40.0; 2]), true, false);
    assert!(!decision.stop_tracking);
    assert_eq!(
        decision.event.map(|(c, t)| (c, t.to_string())),
        Some((
            Cause::HealthRecovered,
            "drive telemetry arriving again".into()
        ))
    );
}

#[test]
fn a_battery_at_its_stop_level_comes_to_rest_then_idles() {
    let mut h = Health::new(limits());
    let d = feed(&mut h, 0, 3000, 19.5, true);
    assert_eq!(d.level, HealthLevel::Stop, "3.25 V/cell");
    assert!(
        d.stop_tracking && d.gate.fault.is_none(),
        "ramping down first"
    );
    // Even if the voltage recovers as the current falls, the stop goes on.
    let d = feed(&mut h, 3050 * MS, 500, 20.5, true);
    assert!(d.stop_tracking && d.gate.fault.is_none());
    let at = 3600 * MS;
    let d = h.step(at, &drives(at, 20.5, [40.0; 2]), true, true);
    let (cause, text) = d.gate.fault.expect("at rest: idle");
    assert_eq!(cause, Cause::LowBattery);
    assert!(text.as_str().starts_with("controlled stop after"), "{text}");
    // Without coming to rest, the timeout idles it: the stop began with the first reading.
    let mut h = Health::new(limits());
    let d = feed(&mut h, 0, 3950, 19.5, true);
    assert!(d.stop_tracking && d.gate.fault.is_none());
    let d = feed(&mut h, 4000 * MS, 0, 19.5, true);
    assert!(d.gate.fault.is_some(), "4 s after the stop began");
}

#[test]
fn each_change_is_told_once_and_recovery_as_such() {
    let mut h = Health::new(limits());
    let mut events = Vec::new();
    for (from, volts) in [
        (0, 24.0),
        (3000, 20.9),
        (6000, 20.1),
        (9000, 22.0),
        (12000, 24.0),
    ] {
        for k in 0..60 {
            let at = (from + k * 50) * MS;
            if let Some((cause, _)) = h.step(at, &drives(at, volts, [40.0; 2]), true, false).event {
                events.push((cause, h.levels().0));
            }
        }
    }
    use HealthLevel::*;
    assert_eq!(
        events,
        [
            (Cause::LowBattery, Warn),
            (Cause::LowBattery, Limp),
            (Cause::LowBattery, Warn),
            (Cause::HealthRecovered, Ok),
        ]
    );
}
