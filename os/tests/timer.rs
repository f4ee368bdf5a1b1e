//! The periodic timer: its arithmetic on an injected clock (grid, latency, skipped deadlines,
//! no drift), real absolute-deadline wake-ups, a real stall counted as missed periods, and no
//! allocation in `wait_next`. Nothing here asserts how long a wake-up took: the machine is shared.

use os::clock::{Clock, FakeClock, MonotonicClock};
use os::timer::{PeriodicTimer, Tick, TimerError};

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

const MS: u64 = 1_000_000;

// ---- timer on an injected clock -------------------------------------------------------------

#[test]
fn on_time_ticks_follow_the_grid_and_report_latency() {
    let clock = FakeClock::new(5 * MS);
    clock.set_wake_latency(30_000);
    let mut timer = PeriodicTimer::new(2 * MS, &clock).unwrap();
    assert_eq!(timer.next_deadline_ns(), 7 * MS);
    for k in 0..10u64 {
        let tick = timer.wait_next();
        assert_eq!(tick.seq, k);
        assert_eq!(tick.deadline_ns, 7 * MS + k * 2 * MS);
        assert_eq!(tick.woke_ns, tick.deadline_ns + 30_000);
        assert_eq!(tick.latency_ns, 30_000);
        assert_eq!(tick.missed, 0);
        clock.advance(500_000); // compute time, well inside the period
    }
    assert_eq!(clock.sleeps(), 10);
    assert_eq!(timer.missed_total(), 0);
}

#[test]
fn a_tick_late_by_less_than_a_period_runs_at_once_without_skipping() {
    let clock = FakeClock::new(0);
    let mut timer = PeriodicTimer::starting_at(MS, MS, &clock).unwrap();
    assert_eq!(timer.wait_next().deadline_ns, MS);
    // The cycle overran into the next period by 0.6 ms.
    clock.set(2 * MS + 600_000);
    let sleeps = clock.sleeps();
    let tick = timer.wait_next();
    assert_eq!(clock.sleeps(), sleeps, "a late tick must not sleep");
    assert_eq!((tick.seq, tick.deadline_ns, tick.missed), (1, 2 * MS, 0));
    assert_eq!(tick.latency_ns, 600_000);
    // The next deadline is in the future again: it is slept for, not run back-to-back.
    let tick = timer.wait_next();
    assert_eq!(clock.sleeps(), sleeps + 1);
    assert_eq!((tick.seq, tick.deadline_ns, tick.missed), (2, 3 * MS, 0));
}

#[test]
fn a_stall_skips_to_the_next_future_deadline_and_counts_the_missed_periods() {
    let clock = FakeClock::new(0);
    let mut timer = PeriodicTimer::starting_at(MS, MS, &clock).unwrap();
    assert_eq!(timer.wait_next().deadline_ns, MS);
    // A 10.3 ms stall: deadlines 2..=11 ms have all passed.
    clock.set(11 * MS + 300_000);
    let tick = timer.wait_next();
    assert_eq!(tick.missed, 10);
    assert_eq!(tick.deadline_ns, 12 * MS);
    assert_eq!(tick.seq, 11);
    assert_eq!(tick.woke_ns, 12 * MS);
    assert_eq!(timer.missed_total(), 10);
    // And no burst afterwards: every later tick sleeps once and serves the next grid point.
    for k in 1..=5 {
        let before = clock.sleeps();
        let tick = timer.wait_next();
        assert_eq!(clock.sleeps(), before + 1);
        assert_eq!((tick.deadline_ns, tick.missed), ((12 + k) * MS, 0));
    }
}

#[test]
fn late_by_exactly_one_period_skips_rather_than_running_two_cycles_back_to_back() {
    let clock = FakeClock::new(0);
    let mut timer = PeriodicTimer::starting_at(MS, MS, &clock).unwrap();
    timer.wait_next();
    clock.set(3 * MS); // the 2 ms deadline is exactly one period late, 3 ms is due now
    let tick = timer.wait_next();
    assert_eq!((tick.deadline_ns, tick.missed, tick.seq), (4 * MS, 2, 3));
}

#[test]
fn deadlines_never_drift_whatever_the_wake_latency() {
    let clock = FakeClock::new(0);
    let mut timer = PeriodicTimer::starting_at(1_000_003, 10, &clock).unwrap();
    let mut expected_seq = 0;
    for k in 0..1000u64 {
        // Latency and compute time that vary, sometimes beyond a period.
        clock.set_wake_latency((k * 7919) % 300_000);
        let tick = timer.wait_next();
        assert_eq!(tick.seq, expected_seq + tick.missed);
        assert_eq!(tick.deadline_ns, 10 + tick.seq * 1_000_003);
        assert!(tick.woke_ns >= tick.deadline_ns);
        expected_seq = tick.seq + 1;
        clock.advance((k * 104_729) % 2_500_000);
    }
    assert!(
        timer.missed_total() > 0,
        "the schedule above includes overruns"
    );
}

#[test]
fn a_zero_period_is_refused() {
    assert_eq!(
        PeriodicTimer::new(0, FakeClock::new(0)).err(),
        Some(TimerError::InvalidPeriod)
    );
}

// ---- timer on the real clock ----------------------------------------------------------------

#[test]
fn real_wake_ups_come_in_order_on_the_period_grid() {
    let mut timer = PeriodicTimer::new(MS, MonotonicClock).unwrap();
    let first = timer.next_deadline_ns();
    let mut prev: Option<Tick> = None;
    for _ in 0..20 {
        let tick = timer.wait_next();
        // An absolute sleep never returns early, and the clock is monotonic.
        assert!(tick.woke_ns >= tick.deadline_ns);
        assert!(MonotonicClock.now() >= tick.woke_ns);
        assert_eq!(tick.deadline_ns, first + tick.seq * MS);
        if let Some(p) = prev {
            // Spaced by exactly one period, or by whole periods across a stall.
            assert_eq!(tick.deadline_ns - p.deadline_ns, (tick.missed + 1) * MS);
            assert!(tick.woke_ns > p.woke_ns);
        }
        prev = Some(tick);
    }
}

#[test]
fn a_real_stall_is_counted_as_missed_periods_and_the_grid_keeps_its_phase() {
    let mut timer = PeriodicTimer::new(MS, MonotonicClock).unwrap();
    let first = timer.wait_next();
    // Ten periods at least pass before the next wait: the deadline after `first` is then at
    // least nine periods behind, whatever else the machine does.
    std::thread::sleep(std::time::Duration::from_millis(10));
    let tick = timer.wait_next();
    assert!(tick.missed >= 9, "{tick:?}");
    assert_eq!(tick.seq, first.seq + tick.missed + 1);
    assert_eq!(tick.deadline_ns, first.deadline_ns + (tick.missed + 1) * MS);
    assert!(tick.woke_ns >= tick.deadline_ns);
    assert_eq!(timer.missed_total(), tick.missed);
}

#[test]
fn wait_next_allocates_nothing_on_either_clock() {
    let mut timer = PeriodicTimer::new(100_000, MonotonicClock).unwrap();
    let fake = FakeClock::new(0);
    let mut fake_timer = PeriodicTimer::new(MS, &fake).unwrap();
    let (ticks, n) = alloc_count::allocations_during(|| {
        let mut last = None;
        for _ in 0..100u64 {
            last = Some(timer.wait_next());
            let fake_tick = fake_timer.wait_next();
            fake.advance(fake_tick.seq % 3 * MS);
        }
        last
    });
    assert_eq!(n, 0, "wait_next allocated {n} times");
    assert!(ticks.is_some_and(|t| t.seq >= 99));
}
