//! `balanced-monitor drive`'s logic on injected time, no sleeping: the ramp and the rate of the
//! command stream, when a key counts as held, the gamepad's sticks, dead-man and silence, and
//! the daemon's bounds.

use std::time::{Duration, Instant};

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyEventState, KeyModifiers};
use evdev::{AbsoluteAxisCode, KeyCode as Btn};
use monitor::drive::bounds::DaemonBounds;
use monitor::drive::gamepad::{AxisRange, Mapping, PadAction, PadState};
use monitor::drive::keyboard::{action_of, Action, HoldTimes, Key, KeyHold};
use monitor::drive::sender::{ramp, Sender, SEND_PERIOD};
use monitor::drive::{Limits, Twist};

const LIMITS: Limits = Limits {
    max_speed: 0.3,
    max_yaw_rate: 0.8,
    accel: 0.5,
    yaw_accel: 1.0,
};

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

#[test]
fn the_ramp_moves_within_the_acceleration_limits_and_lands_on_the_target_exactly() {
    let mut t = Twist::ZERO;
    let target = Twist::new(0.3, -0.8);
    let mut steps = 0;
    while t != target {
        let next = ramp(t, target, &LIMITS, SEND_PERIOD);
        assert!(
            (next.v - t.v).abs() <= 0.5 * 0.05 + 1e-12,
            "{t:?} → {next:?}"
        );
        assert!((next.omega - t.omega).abs() <= 1.0 * 0.05 + 1e-12);
        assert!(next.v <= 0.3 && next.omega >= -0.8);
        t = next;
        steps += 1;
        assert!(steps < 100, "never got there: {t:?}");
    }
    // 0.3 m/s at 0.025 a step: 12 steps; -0.8 rad/s at 0.05 a step: 16.
    assert_eq!(steps, 16);
    let mut down = 0;
    while !t.is_zero() {
        t = ramp(t, Twist::ZERO, &LIMITS, SEND_PERIOD);
        down += 1;
    }
    assert_eq!(down, 16);
    assert_eq!(t, Twist::ZERO, "lands on zero exactly");
}

#[test]
fn a_target_beyond_the_limits_or_not_finite_is_clamped() {
    assert_eq!(
        Twist::new(5.0, -9.0).clamped(&LIMITS),
        Twist::new(0.3, -0.8)
    );
    assert_eq!(
        Twist::new(f64::NAN, f64::INFINITY).clamped(&LIMITS),
        Twist::ZERO
    );
}

/// Ticks `sender` every millisecond from `from` for `span` toward `target`; what it sent, with
/// the time.
fn run(
    sender: &mut Sender,
    from: Instant,
    span: Duration,
    target: Twist,
) -> Vec<(Duration, Twist)> {
    let mut sent = Vec::new();
    let mut t = Duration::ZERO;
    while t < span {
        if let Some(cmd) = sender.tick(from + t, target) {
            sent.push((t, cmd));
        }
        t += ms(1);
    }
    sent
}

#[test]
fn commands_go_out_at_most_once_a_period_only_while_moving_then_one_zero_then_nothing() {
    let t0 = Instant::now();
    let mut s = Sender::new(LIMITS, SEND_PERIOD);
    // At rest with nothing asked: nothing sent.
    assert!(run(&mut s, t0, ms(500), Twist::ZERO).is_empty());

    // Asked forward: the first command at once, then one every 50 ms, rising 0.025 a period.
    let t1 = t0 + ms(500);
    let up = run(&mut s, t1, ms(1000), Twist::new(0.3, 0.0));
    assert_eq!(
        up[0].0,
        Duration::ZERO,
        "the first command goes out at once"
    );
    assert_eq!(up.len(), 20, "20 Hz for 1 s: {up:?}");
    for (i, w) in up.windows(2).enumerate() {
        assert_eq!(w[1].0 - w[0].0, SEND_PERIOD, "period at {i}");
        assert!(w[1].1.v >= w[0].1.v);
    }
    assert!((up[0].1.v - 0.025).abs() < 1e-12, "{:?}", up[0]);
    assert_eq!(up[11].1.v, 0.3, "at the maximum after 12 periods");
    assert!(up.iter().all(|(_, c)| c.v <= 0.3));

    // Let go: the ramp down, the last command exactly zero, and then silence.
    let t2 = t1 + ms(1000);
    let down = run(&mut s, t2, ms(2000), Twist::ZERO);
    assert_eq!(down.len(), 12, "{down:?}");
    assert!(down[..11].iter().all(|(_, c)| c.v > 0.0));
    assert_eq!(down[11].1, Twist::ZERO);
    assert!(!s.is_streaming());
    assert!(run(&mut s, t2 + ms(2000), ms(1000), Twist::ZERO).is_empty());
}

#[test]
fn a_late_tick_ramps_no_more_than_two_periods_and_stop_and_cut_give_zero_without_a_ramp() {
    let t0 = Instant::now();
    let mut s = Sender::new(LIMITS, SEND_PERIOD);
    let target = Twist::new(0.3, 0.0);
    assert!(s.tick(t0, target).is_some());
    // A 1 s stall: one step of two periods, 0.05 m/s, not 0.5.
    let late = s.tick(t0 + ms(1000), target).unwrap();
    assert!((late.v - 0.075).abs() < 1e-12, "{late:?}");

    // The stop key: zero now, the stream ends; nothing more while nothing is asked.
    assert_eq!(s.stop_now(t0 + ms(1010)), Twist::ZERO);
    assert!(!s.is_streaming());
    assert!(run(&mut s, t0 + ms(1010), ms(500), Twist::ZERO).is_empty());

    // A cut while moving: the next due command is zero, then nothing.
    let t1 = t0 + ms(2000);
    run(&mut s, t1, ms(300), target);
    assert!(s.commanded().v > 0.1);
    s.cut();
    let after = run(&mut s, t1 + ms(300), ms(500), Twist::ZERO);
    assert_eq!(after.len(), 1, "{after:?}");
    assert_eq!(after[0].1, Twist::ZERO);
    assert!(
        after[0].0 <= SEND_PERIOD,
        "within the next period: {after:?}"
    );

    // A zero the daemon was too busy to take goes out again at the next due tick, once.
    s.zero_again();
    let again = run(&mut s, t1 + ms(800), ms(500), Twist::ZERO);
    assert_eq!(again.len(), 1, "{again:?}");
    assert_eq!(again[0].1, Twist::ZERO);
}

#[test]
fn a_key_is_held_until_its_repeats_stop_or_it_is_released() {
    let times = HoldTimes {
        first: ms(700),
        gap: ms(150),
    };
    let t0 = Instant::now();
    let mut k = KeyHold::new(times);
    k.hold(Key::Forward, t0);
    // Before the auto-repeat starts: held for the first 700 ms.
    assert_eq!(k.target(t0 + ms(699), &LIMITS), Twist::new(0.3, 0.0));
    assert_eq!(k.target(t0 + ms(700), &LIMITS), Twist::ZERO, "a tap ends");

    // Held: a press, the repeat delay (500 ms), repeats every 33 ms for a second.
    k.hold(Key::Forward, t0);
    let mut t = ms(500);
    while t <= ms(1500) {
        k.hold(Key::Forward, t0 + t);
        assert!(k.is_held(Key::Forward));
        t += ms(33);
    }
    let last = t - ms(33);
    assert!(k.target(t0 + last + ms(149), &LIMITS).v > 0.0);
    assert_eq!(
        k.target(t0 + last + ms(150), &LIMITS),
        Twist::ZERO,
        "released"
    );

    // With release events, released at once; opposite keys cancel; left is positive ω.
    k.hold(Key::Left, t0);
    k.hold(Key::Back, t0);
    assert_eq!(k.target(t0 + ms(1), &LIMITS), Twist::new(-0.3, 0.8));
    k.hold(Key::Forward, t0);
    assert_eq!(k.target(t0 + ms(1), &LIMITS), Twist::new(0.0, 0.8));
    k.release(Key::Left);
    k.hold(Key::Right, t0);
    assert_eq!(k.target(t0 + ms(1), &LIMITS).omega, -0.8);
    k.release_all();
    assert_eq!(k.target(t0 + ms(1), &LIMITS), Twist::ZERO);

    // The speed scale: tenths of the maxima, 10 % at the least.
    for _ in 0..20 {
        k.slower();
    }
    k.hold(Key::Forward, t0);
    assert!((k.target(t0, &LIMITS).v - 0.03).abs() < 1e-12);
    k.faster();
    assert!((k.target(t0, &LIMITS).v - 0.06).abs() < 1e-12);
}

fn key(code: KeyCode, modifiers: KeyModifiers, kind: KeyEventKind) -> KeyEvent {
    KeyEvent {
        code,
        modifiers,
        kind,
        state: KeyEventState::NONE,
    }
}

#[test]
fn keys_map_to_their_actions() {
    use KeyEventKind::{Press, Release, Repeat};
    let none = KeyModifiers::NONE;
    let cases = [
        (KeyCode::Up, none, Press, Some(Action::Hold(Key::Forward))),
        (
            KeyCode::Char('w'),
            none,
            Repeat,
            Some(Action::Hold(Key::Forward)),
        ),
        (
            KeyCode::Char('W'),
            KeyModifiers::SHIFT,
            Press,
            Some(Action::Hold(Key::Forward)),
        ),
        (
            KeyCode::Char('s'),
            none,
            Press,
            Some(Action::Hold(Key::Back)),
        ),
        (KeyCode::Left, none, Press, Some(Action::Hold(Key::Left))),
        (
            KeyCode::Char('d'),
            none,
            Release,
            Some(Action::Release(Key::Right)),
        ),
        (KeyCode::Char(' '), none, Press, Some(Action::Stop)),
        (KeyCode::Esc, none, Press, Some(Action::EStop)),
        (KeyCode::Esc, none, Release, None),
        (KeyCode::Char('q'), none, Press, Some(Action::Quit)),
        (
            KeyCode::Char('c'),
            KeyModifiers::CONTROL,
            Press,
            Some(Action::Quit),
        ),
        (KeyCode::Char('w'), KeyModifiers::CONTROL, Press, None),
        (KeyCode::Char('x'), none, Press, None),
        (KeyCode::Char('+'), none, Press, Some(Action::Faster)),
        (KeyCode::Char('-'), none, Press, Some(Action::Slower)),
    ];
    for (code, m, kind, want) in cases {
        assert_eq!(
            action_of(&key(code, m, kind)),
            want,
            "{code:?} {m:?} {kind:?}"
        );
    }
}

#[test]
fn sticks_normalise_by_their_absinfo_with_a_dead_zone_and_clamp() {
    let r = AxisRange::new(-32768, 32767, 0).unwrap();
    assert_eq!(r.normalise(0, 0.1), 0.0);
    assert_eq!(r.normalise(3000, 0.1), 0.0, "inside the dead zone");
    assert_eq!(r.normalise(32767, 0.1), 1.0);
    assert_eq!(r.normalise(-32768, 0.1), -1.0);
    let half = r.normalise(16384, 0.1);
    assert!((half - (0.5 - 0.1) / 0.9).abs() < 1e-3, "{half}");
    // A byte-wide axis centred at 127.5, its own flat wider than the dead zone asked for.
    let b = AxisRange::new(0, 255, 32).unwrap();
    assert_eq!(b.normalise(140, 0.05), 0.0, "within flat = 32 of 127.5");
    assert_eq!(b.normalise(255, 0.05), 1.0);
    // Garbage beyond the range clamps.
    assert_eq!(b.normalise(100_000, 0.05), 1.0);
    assert_eq!(b.normalise(i32::MIN, 0.05), -1.0);
    assert!(AxisRange::new(5, 5, 0).is_none());
}

fn mapping() -> Mapping {
    Mapping {
        speed_axis: AbsoluteAxisCode::ABS_Y,
        turn_axis: AbsoluteAxisCode::ABS_RX,
        enable: Btn::BTN_TL,
        estop: Btn::BTN_SELECT,
        dead_zone: 0.1,
        invert_speed: false,
        invert_turn: false,
        silence: ms(1000),
    }
}

const STICK: AxisRange = AxisRange {
    min: -32768,
    max: 32767,
    flat: 0,
};

#[test]
fn the_gamepad_moves_only_while_enable_is_held_after_a_fresh_press() {
    let t0 = Instant::now();
    // Enable already held at the start: no motion until let go and pressed again.
    let mut p = PadState::new(mapping(), (STICK, -32768), (STICK, 0), true, t0);
    assert_eq!(p.target(&LIMITS), Twist::ZERO);
    assert_eq!(p.on_key(Btn::BTN_TL, 2, t0), None, "a repeat is no press");
    assert_eq!(p.target(&LIMITS), Twist::ZERO);
    assert_eq!(
        p.on_key(Btn::BTN_TL, 0, t0),
        None,
        "not engaged: nothing to cut"
    );
    assert_eq!(p.on_key(Btn::BTN_TL, 1, t0), None);
    // Stick up (evdev's minimum) is forward; right stick left (minimum) turns left.
    assert_eq!(p.target(&LIMITS), Twist::new(0.3, 0.0));
    p.on_abs(AbsoluteAxisCode::ABS_RX, -32768, t0);
    assert_eq!(p.target(&LIMITS), Twist::new(0.3, 0.8));
    p.on_abs(AbsoluteAxisCode::ABS_Y, 32767, t0);
    p.on_abs(AbsoluteAxisCode::ABS_RX, 32767, t0);
    assert_eq!(p.target(&LIMITS), Twist::new(-0.3, -0.8));
    // Garbage far beyond absinfo never drives beyond the maxima.
    p.on_abs(AbsoluteAxisCode::ABS_Y, i32::MIN, t0);
    assert_eq!(p.target(&LIMITS).v, 0.3);
    // Released: the cut, and zero.
    assert_eq!(
        p.on_key(Btn::BTN_TL, 0, t0),
        Some(PadAction::EnableReleased)
    );
    assert_eq!(p.target(&LIMITS), Twist::ZERO);

    // Inverted axes for pads that read the other way.
    let inverted = Mapping {
        invert_speed: true,
        invert_turn: true,
        ..mapping()
    };
    let mut q = PadState::new(inverted, (STICK, 32767), (STICK, 32767), false, t0);
    q.on_key(Btn::BTN_TL, 1, t0);
    assert_eq!(q.target(&LIMITS), Twist::new(0.3, 0.8));
}

#[test]
fn a_silent_gamepad_with_enable_held_stops_until_pressed_again_and_estop_always_works() {
    let t0 = Instant::now();
    let mut p = PadState::new(mapping(), (STICK, -32768), (STICK, 0), false, t0);
    // Not engaged: silence is no event.
    assert_eq!(p.check_silence(t0 + ms(5000)), None);
    p.on_key(Btn::BTN_TL, 1, t0 + ms(5000));
    let t1 = t0 + ms(5000);
    p.on_other(t1 + ms(900));
    assert_eq!(p.check_silence(t1 + ms(1899)), None);
    assert_eq!(p.check_silence(t1 + ms(1900)), Some(PadAction::Silent));
    assert_eq!(p.check_silence(t1 + ms(1901)), None, "said once");
    assert_eq!(p.target(&LIMITS), Twist::ZERO);
    assert!(p.enable_down() && !p.engaged());
    // Events again, enable still down: still stopped until a fresh press.
    p.on_abs(AbsoluteAxisCode::ABS_Y, -32768, t1 + ms(2000));
    assert_eq!(p.target(&LIMITS), Twist::ZERO);
    p.on_key(Btn::BTN_TL, 0, t1 + ms(2100));
    p.on_key(Btn::BTN_TL, 1, t1 + ms(2200));
    assert_eq!(p.target(&LIMITS).v, 0.3);
    // The e-stop button, with or without enable.
    assert_eq!(
        p.on_key(Btn::BTN_SELECT, 1, t1 + ms(2300)),
        Some(PadAction::EStop)
    );
    assert_eq!(p.target(&LIMITS), Twist::ZERO);
    assert_eq!(p.on_key(Btn::BTN_SELECT, 0, t1 + ms(2400)), None);
    assert_eq!(
        p.on_key(Btn::BTN_SELECT, 1, t1 + ms(2500)),
        Some(PadAction::EStop)
    );
}

#[test]
fn the_daemons_bounds_come_from_its_configuration_and_cap_the_limits() {
    let main = "[reference]\nkind = \"commands\"\nmax_speed_m_s = 0.25\nmax_yaw_rate_rad_s = 1\n\
                [commands]\nvelocity_lease_ms = 500.0\naccel_limit_m_s2 = 0.4\n";
    let doc = toml::to_string(&toml::toml! {
        sha256 = "00"
        [[files]]
        path = "/etc/balanced/balanced.toml"
        text = main
    })
    .unwrap();
    let b = DaemonBounds::from_document(&doc).unwrap();
    assert_eq!(
        b,
        DaemonBounds {
            max_speed: Some(0.25),
            max_yaw_rate: Some(1.0),
            accel: Some(0.4),
            yaw_accel: None,
            lease_ms: Some(500.0),
        }
    );
    assert_eq!(
        LIMITS.within(&b),
        Limits {
            max_speed: 0.25,
            max_yaw_rate: 0.8,
            accel: 0.4,
            yaw_accel: 1.0,
        }
    );
    assert_eq!(LIMITS.within(&DaemonBounds::default()), LIMITS);
    assert!(DaemonBounds::from_document("sha256 = 1").is_err());
}
