//! CLOCK_MONOTONIC: it never goes back, and an absolute sleep never returns early. Only lower
//! bounds are asserted: how late a wake-up is depends on the (shared) machine.

use os::clock::{monotonic_ns, sleep_until_ns, Clock, FakeClock, MonotonicClock};

#[test]
fn the_clock_never_goes_back() {
    let mut prev = monotonic_ns();
    assert!(prev > 0);
    for _ in 0..100_000 {
        let now = monotonic_ns();
        assert!(now >= prev, "{now} < {prev}");
        prev = now;
    }
    // The trait's clock is the same clock.
    let via_trait = MonotonicClock.now();
    assert!(via_trait >= prev && monotonic_ns() >= via_trait);
}

#[test]
fn an_absolute_sleep_never_returns_early() {
    for step_ns in [0, 1, 50_000, 2_000_000] {
        let deadline = monotonic_ns() + step_ns;
        sleep_until_ns(deadline);
        assert!(monotonic_ns() >= deadline);
        let deadline = monotonic_ns() + step_ns;
        MonotonicClock.sleep_until(deadline);
        assert!(MonotonicClock.now() >= deadline);
    }
    // A deadline in the past returns at once rather than failing.
    sleep_until_ns(0);
}

#[test]
fn the_fake_clock_moves_only_when_told() {
    let clock = FakeClock::new(10);
    assert_eq!(clock.now(), 10);
    clock.advance(5);
    assert_eq!(clock.now(), 15);
    clock.set_wake_latency(3);
    clock.sleep_until(100);
    assert_eq!((clock.now(), clock.sleeps()), (103, 1));
    // Sleeping until a past time only adds the latency.
    clock.sleep_until(50);
    assert_eq!((clock.now(), clock.sleeps()), (106, 2));
}
