//! The loop statistics the daemon publishes agree with the timing of every period it ran: a
//! real daemon against the simulator over the shm bus, a subscriber taking every state sample,
//! and the published histograms (differences between two snapshots) identical to the
//! per-period durations bucketed the same way. Nothing here depends on how fast the machine is.

use std::time::{Duration, Instant};

use bench::window::{Collector, Window};
use e2e::System;

#[test]
fn published_loop_statistics_match_every_period() {
    let sys = System::start("agreement", None, "circle", &[], &[]);
    let collector = Collector::start(&sys.name, Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}\n{}", sys.logs()));
    let deadline = Instant::now() + Duration::from_secs(60);
    while collector.running_periods() < 3000 {
        assert!(
            Instant::now() < deadline,
            "the daemon did not run 3000 periods in Running within 60 s\n{}",
            sys.logs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let received = collector.finish().expect("collector");
    let window = Window::select_gap_free(&received, 500).unwrap_or_else(|| {
        panic!(
            "no window without lost samples among {} periods and {} snapshots",
            received.periods.len(),
            received.stats.len()
        )
    });
    let agreement = window.agreement().expect("agreement");
    assert!(
        agreement.cycles >= 200,
        "window of {} periods only",
        agreement.cycles
    );
    assert_eq!(agreement.lost, 0);
    assert!(agreement.holds(), "{agreement:#?}");
    // The per-period samples carry real durations: a loop that reported zeros would agree
    // with itself, but not with a clock.
    let compute = window.compute();
    assert!(
        compute.quantile(0.5).unwrap() > 0,
        "compute times are all zero"
    );
    assert!(window.wake().quantile(0.5).unwrap() > 0);
    assert!(
        !window.sense_to_act().is_empty(),
        "no sensor-to-actuation samples"
    );
}
