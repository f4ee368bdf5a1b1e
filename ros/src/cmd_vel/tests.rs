use super::*;
use crate::msg::Vector3;

fn config() -> CmdVel {
    CmdVel {
        enabled: true,
        forward_hz: 50.0,
        timeout_ms: 250.0,
        max_stamp_age_ms: 250.0,
        max_stamp_future_ms: 50.0,
        ..CmdVel::default()
    }
}

fn bounds() -> Bounds {
    Bounds {
        max_speed: Some(0.5),
        max_yaw_rate: Some(1.0),
    }
}

fn twist(v: f64, omega: f64) -> Twist {
    Twist {
        linear: Vector3 {
            x: v,
            y: 0.0,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: omega,
        },
    }
}

const REAL: Time = Time {
    sec: 1_800_000_000,
    nanosec: 0,
};

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

#[test]
fn a_valid_message_is_forwarded_at_once_then_once_a_period() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    assert_eq!(gate.due(t0), None, "nothing before a message");
    gate.offer(&twist(0.3, 0.2), None, t0, REAL).unwrap();
    assert_eq!(gate.due(t0), Some(Forward::Velocity { v: 0.3, omega: 0.2 }));
    assert_eq!(gate.due(t0 + ms(10)), None);
    assert_eq!(
        gate.due(t0 + ms(20)),
        Some(Forward::Velocity { v: 0.3, omega: 0.2 })
    );
}

#[test]
fn a_flood_reaches_the_daemon_at_the_forward_rate() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    let mut forwarded = 0;
    // 10 kHz for one second.
    for k in 0..10_000u64 {
        let now = t0 + Duration::from_micros(100 * k);
        gate.offer(&twist(0.1, 0.0), None, now, REAL).unwrap();
        if gate.due(now).is_some() {
            forwarded += 1;
        }
    }
    assert!(
        (50..=51).contains(&forwarded),
        "{forwarded} forwarded in 1 s at 50 Hz"
    );
    assert_eq!(gate.counts().accepted, 10_000);
}

#[test]
fn silence_gives_one_zero_after_the_timeout_then_nothing() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    gate.offer(&twist(0.3, 0.0), None, t0, REAL).unwrap();
    let mut last = None;
    let mut t = t0;
    while t < t0 + ms(250) {
        if let Some(f) = gate.due(t) {
            last = Some(f);
        }
        t += ms(1);
    }
    assert_eq!(last, Some(Forward::Velocity { v: 0.3, omega: 0.0 }));
    assert_eq!(gate.due(t0 + ms(251)), Some(Forward::TimedOut));
    assert_eq!(gate.due(t0 + ms(300)), None);
    assert_eq!(gate.due(t0 + ms(5000)), None);
    assert_eq!(gate.counts().timeouts, 1);
    assert_eq!(gate.next_deadline(), None);
}

#[test]
fn non_finite_and_out_of_bounds_are_refused_and_never_forwarded() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    let mut nan_y = twist(0.1, 0.0);
    nan_y.linear.y = f64::NAN;
    for (t, why) in [
        (twist(f64::NAN, 0.0), Refusal::NotFinite),
        (twist(0.0, f64::INFINITY), Refusal::NotFinite),
        (nan_y, Refusal::NotFinite),
        (twist(0.51, 0.0), Refusal::OutOfBounds),
        (twist(-1e9, 0.0), Refusal::OutOfBounds),
        (twist(0.0, -1.01), Refusal::OutOfBounds),
    ] {
        assert_eq!(gate.offer(&t, None, t0, REAL), Err(why), "{t:?}");
    }
    assert_eq!(gate.due(t0), None);
    assert_eq!(gate.counts().refused(Refusal::NotFinite), 3);
    assert_eq!(gate.counts().refused(Refusal::OutOfBounds), 3);
    // At the bounds is within them.
    gate.offer(&twist(-0.5, 1.0), None, t0, REAL).unwrap();
    assert_eq!(
        gate.due(t0),
        Some(Forward::Velocity {
            v: -0.5,
            omega: 1.0
        })
    );
}

#[test]
fn unknown_bounds_leave_the_bound_to_the_daemon() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), Bounds::default());
    gate.offer(&twist(3.0, 5.0), None, t0, REAL).unwrap();
    assert!(gate.offer(&twist(f64::NAN, 0.0), None, t0, REAL).is_err());
}

#[test]
fn stamps_too_old_too_new_or_zero_are_refused() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    let at = |offset_ms: i64| Time::from_ns(REAL.ns() + offset_ms as i128 * 1_000_000);
    assert_eq!(
        gate.offer(&twist(0.1, 0.0), Some(at(-251)), t0, REAL),
        Err(Refusal::StaleStamp)
    );
    assert_eq!(
        gate.offer(&twist(0.1, 0.0), Some(at(51)), t0, REAL),
        Err(Refusal::FutureStamp)
    );
    assert_eq!(
        gate.offer(&twist(0.1, 0.0), Some(Time::default()), t0, REAL),
        Err(Refusal::StaleStamp)
    );
    assert_eq!(gate.due(t0), None);
    gate.offer(&twist(0.1, 0.0), Some(at(-249)), t0, REAL)
        .unwrap();
    gate.offer(&twist(0.1, 0.0), Some(at(49)), t0, REAL)
        .unwrap();
    assert_eq!(gate.counts().accepted, 2);
}

#[test]
fn malformed_payloads_are_counted() {
    let mut gate = Gate::new(&config(), bounds());
    assert_eq!(gate.malformed(), Refusal::Malformed);
    assert_eq!(gate.counts().refused(Refusal::Malformed), 1);
    assert_eq!(gate.counts().received, 1);
}

#[test]
fn after_a_stall_the_schedule_does_not_catch_up() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    gate.offer(&twist(0.2, 0.0), None, t0, REAL).unwrap();
    assert!(gate.due(t0).is_some());
    // 200 ms without a call (the bridge stalled) but messages kept coming.
    gate.offer(&twist(0.2, 0.0), None, t0 + ms(200), REAL)
        .unwrap();
    assert!(gate.due(t0 + ms(200)).is_some());
    assert_eq!(
        gate.due(t0 + ms(201)),
        None,
        "one command, not the ten missed"
    );
}

#[test]
fn a_new_message_goes_out_at_once_unless_one_went_out_within_the_period() {
    let t0 = Instant::now();
    let mut gate = Gate::new(&config(), bounds());
    gate.offer(&twist(0.1, 0.0), None, t0, REAL).unwrap();
    assert!(gate.due(t0).is_some());
    // 5 ms later: within the period, held until it ends, then the newest.
    gate.offer(&twist(0.2, 0.0), None, t0 + ms(5), REAL)
        .unwrap();
    assert_eq!(gate.due(t0 + ms(5)), None);
    gate.offer(&twist(0.25, 0.0), None, t0 + ms(10), REAL)
        .unwrap();
    assert_eq!(
        gate.due(t0 + ms(20)),
        Some(Forward::Velocity {
            v: 0.25,
            omega: 0.0
        })
    );
    // A period after the last new one (a renewal went out between): out at once, not at the
    // next renewal.
    assert_eq!(
        gate.due(t0 + ms(40)),
        Some(Forward::Velocity {
            v: 0.25,
            omega: 0.0
        })
    );
    gate.offer(&twist(0.3, 0.0), None, t0 + ms(45), REAL)
        .unwrap();
    assert_eq!(
        gate.due(t0 + ms(45)),
        Some(Forward::Velocity { v: 0.3, omega: 0.0 })
    );
}
