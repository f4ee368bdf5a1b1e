//! The window between two snapshots of one running latency summary.

use ipc_types::{histogram_bucket, LatencySummary, HISTOGRAM_BUCKETS, HISTOGRAM_LOWER_NS};

/// A running summary as the daemon keeps it, after `samples`.
fn summary(samples: &[u64]) -> LatencySummary {
    let mut s = LatencySummary::default();
    for &ns in samples {
        s.histogram[histogram_bucket(ns)] += 1;
        s.max_ns = s.max_ns.max(ns);
    }
    s.count = samples.len() as u64;
    if !samples.is_empty() {
        s.min_ns = *samples.iter().min().unwrap();
        s.mean_ns = samples.iter().sum::<u64>() / s.count;
    }
    s
}

#[test]
fn the_window_holds_exactly_the_samples_between_the_snapshots() {
    let first = [20_000, 30_000, 5_000_000];
    let then = [40_000, 44_000, 60_000, 2_000];
    let all: Vec<u64> = first.iter().chain(&then).copied().collect();
    let (a, b) = (summary(&first), summary(&all));
    let w = b.since(&a).expect("a later snapshot");
    assert_eq!(w.count, 4);
    assert_eq!(w.histogram, summary(&then).histogram);
    // The two means are rounded to whole nanoseconds.
    assert!(w.mean_ns.abs_diff(36_500) <= 2, "{}", w.mean_ns);
    // Bounds: the running maximum (from the first window), the lowest bucket's lower edge.
    assert_eq!(w.max_ns, 5_000_000);
    assert_eq!(w.min_ns, HISTOGRAM_LOWER_NS[histogram_bucket(2_000)]);
    assert!(w.min_ns <= 2_000);
    assert_eq!(
        w.quantile_ns(0.5),
        summary(&then).quantile_ns(0.5).map(|q| q.min(5_000_000))
    );
    let empty = b.since(&b).unwrap();
    assert_eq!((empty.count, empty.mean_ns, empty.max_ns), (0, 0, 0));
    assert_eq!(empty.histogram, [0; HISTOGRAM_BUCKETS]);
    assert_eq!(empty.quantile_ns(0.99), None);
}

#[test]
fn snapshots_in_the_wrong_order_are_no_window() {
    let (a, b) = (summary(&[20_000]), summary(&[20_000, 30_000]));
    assert_eq!(a.since(&b), None);
}
