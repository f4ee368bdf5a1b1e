//! The latency histogram every process shares: log-linear, 8 buckets per octave from 1.024 µs
//! to 134 ms, so any bucket is at most 1/8 of its lower edge wide (a percentile read off it is
//! within 12.5 %), and a p99.9 wake-up latency of 60 µs is told from one of 68 µs.
//!
//! Bucket 0 holds everything under 1024 ns; bucket `1 + 8·o + s` holds
//! `[(8 + s)·2^(7 + o), (9 + s)·2^(7 + o))` ns; the last bucket (2^27 ns ≈ 134 ms and more) has
//! no upper edge.

/// Sub-buckets per octave.
const SUB: usize = 8;
/// log2 of the first octave's lower edge (1024 ns).
const FIRST_LOG2: u32 = 10;
/// Octaves with sub-buckets: 2^10 … 2^27 ns.
const OCTAVES: usize = 17;

/// Number of histogram buckets.
pub const HISTOGRAM_BUCKETS: usize = 1 + SUB * OCTAVES + 1;

/// Inclusive lower edge of each bucket, ns.
pub const HISTOGRAM_LOWER_NS: [u64; HISTOGRAM_BUCKETS] = lower_edges();

/// Exclusive upper edge of each bucket, ns (`u64::MAX` for the last).
pub const HISTOGRAM_UPPER_NS: [u64; HISTOGRAM_BUCKETS] = upper_edges();

const fn lower_edges() -> [u64; HISTOGRAM_BUCKETS] {
    let mut edges = [0u64; HISTOGRAM_BUCKETS];
    let mut i = 1;
    while i < HISTOGRAM_BUCKETS - 1 {
        let octave = (i - 1) / SUB;
        let sub = (i - 1) % SUB;
        edges[i] = ((SUB + sub) as u64) << (FIRST_LOG2 as usize - 3 + octave);
        i += 1;
    }
    edges[HISTOGRAM_BUCKETS - 1] = 1 << (FIRST_LOG2 as usize + OCTAVES);
    edges
}

const fn upper_edges() -> [u64; HISTOGRAM_BUCKETS] {
    let lower = lower_edges();
    let mut edges = [u64::MAX; HISTOGRAM_BUCKETS];
    let mut i = 0;
    while i < HISTOGRAM_BUCKETS - 1 {
        edges[i] = lower[i + 1];
        i += 1;
    }
    edges
}

/// The bucket a duration of `ns` falls in. Constant time: a leading-zero count and a shift.
pub const fn histogram_bucket(ns: u64) -> usize {
    if ns < 1 << FIRST_LOG2 {
        return 0;
    }
    let log2 = 63 - ns.leading_zeros();
    let octave = (log2 - FIRST_LOG2) as usize;
    if octave >= OCTAVES {
        return HISTOGRAM_BUCKETS - 1;
    }
    let sub = ((ns >> (log2 - 3)) as usize) & (SUB - 1);
    1 + SUB * octave + sub
}

/// The bucket holding the sample of rank ⌈q·n⌉ (`q` in 0..=1, clamped; NaN reads as 1) of the
/// `n` samples counted in `histogram`; `None` when it is empty.
pub fn histogram_rank_bucket(histogram: &[u64; HISTOGRAM_BUCKETS], q: f64) -> Option<usize> {
    let count: u64 = histogram.iter().sum();
    if count == 0 {
        return None;
    }
    let q = if q.is_nan() { 1.0 } else { q.clamp(0.0, 1.0) };
    let rank = ((q * count as f64).ceil() as u64).clamp(1, count);
    let mut seen = 0;
    histogram.iter().position(|&n| {
        seen += n;
        seen >= rank
    })
}

/// An upper bound on the `q`-quantile of the samples counted in `histogram` whose largest is
/// `max_ns`: the upper edge of the bucket [`histogram_rank_bucket`] names, or `max_ns` when that
/// is smaller (always so in the last bucket). `None` when the histogram is empty.
pub fn histogram_quantile_ns(
    histogram: &[u64; HISTOGRAM_BUCKETS],
    max_ns: u64,
    q: f64,
) -> Option<u64> {
    histogram_rank_bucket(histogram, q).map(|bucket| HISTOGRAM_UPPER_NS[bucket].min(max_ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_tile_the_line_without_gaps() {
        assert_eq!(HISTOGRAM_LOWER_NS[0], 0);
        assert_eq!(HISTOGRAM_UPPER_NS[0], 1024);
        assert_eq!(HISTOGRAM_LOWER_NS[1], 1024);
        assert_eq!(HISTOGRAM_UPPER_NS[1], 1152);
        assert_eq!(HISTOGRAM_LOWER_NS[HISTOGRAM_BUCKETS - 1], 1 << 27);
        assert_eq!(HISTOGRAM_UPPER_NS[HISTOGRAM_BUCKETS - 1], u64::MAX);
        for i in 0..HISTOGRAM_BUCKETS - 1 {
            assert_eq!(
                HISTOGRAM_UPPER_NS[i],
                HISTOGRAM_LOWER_NS[i + 1],
                "gap at {i}"
            );
            assert!(HISTOGRAM_LOWER_NS[i] < HISTOGRAM_UPPER_NS[i]);
            if i > 0 {
                // No bucket wider than an eighth of its lower edge.
                let width = HISTOGRAM_UPPER_NS[i] - HISTOGRAM_LOWER_NS[i];
                assert!(width * 8 <= HISTOGRAM_LOWER_NS[i], "bucket {i} too wide");
            }
        }
    }

    #[test]
    fn every_edge_lands_in_its_own_bucket() {
        for i in 0..HISTOGRAM_BUCKETS {
            assert_eq!(histogram_bucket(HISTOGRAM_LOWER_NS[i]), i);
            if i + 1 < HISTOGRAM_BUCKETS {
                assert_eq!(histogram_bucket(HISTOGRAM_UPPER_NS[i] - 1), i);
            }
        }
        assert_eq!(histogram_bucket(u64::MAX), HISTOGRAM_BUCKETS - 1);
        // Against a linear search over the edges, at values spread over the whole range.
        let mut ns = 1u64;
        while ns < 1 << 30 {
            let expected = HISTOGRAM_UPPER_NS.partition_point(|&e| e <= ns);
            assert_eq!(histogram_bucket(ns), expected, "at {ns} ns");
            ns = ns * 21 / 20 + 1;
        }
    }

    #[test]
    fn quantiles_read_the_bucket_of_the_ranked_sample() {
        let mut h = [0u64; HISTOGRAM_BUCKETS];
        assert_eq!(histogram_quantile_ns(&h, 0, 0.5), None);
        // 998 samples of 30 µs, one of 150 µs, one 8 ms stall.
        h[histogram_bucket(30_000)] += 998;
        h[histogram_bucket(150_000)] += 1;
        h[histogram_bucket(8_000_000)] += 1;
        let upper = |ns| HISTOGRAM_UPPER_NS[histogram_bucket(ns)];
        let max = 8_000_000;
        assert_eq!(histogram_quantile_ns(&h, max, 0.5), Some(upper(30_000)));
        assert_eq!(histogram_quantile_ns(&h, max, 0.998), Some(upper(30_000)));
        assert_eq!(histogram_quantile_ns(&h, max, 0.999), Some(upper(150_000)));
        assert_eq!(histogram_quantile_ns(&h, max, 1.0), Some(max));
        assert_eq!(histogram_quantile_ns(&h, max, f64::NAN), Some(max));
        assert_eq!(histogram_quantile_ns(&h, max, -1.0), Some(upper(30_000)));
        assert!(upper(30_000) > 30_000 && upper(30_000) <= 30_000 * 9 / 8);
        // A maximum below the bucket's edge is the tighter bound.
        assert_eq!(histogram_quantile_ns(&h, 8_000_001, 1.0), Some(8_000_001));
    }

    #[test]
    fn the_rank_bucket_is_where_the_cumulative_count_reaches_the_rank() {
        let mut h = [0u64; HISTOGRAM_BUCKETS];
        assert_eq!(histogram_rank_bucket(&h, 0.5), None);
        h[3] = 5;
        h[10] = 4;
        h[20] = 1;
        assert_eq!(histogram_rank_bucket(&h, 0.5), Some(3));
        assert_eq!(histogram_rank_bucket(&h, 0.51), Some(10));
        assert_eq!(histogram_rank_bucket(&h, 0.9), Some(10));
        assert_eq!(histogram_rank_bucket(&h, 0.91), Some(20));
        assert_eq!(histogram_rank_bucket(&h, f64::NAN), Some(20));
        assert_eq!(histogram_rank_bucket(&h, 0.0), Some(3));
    }

    #[test]
    fn the_unbounded_bucket_reads_as_the_maximum() {
        let mut h = [0u64; HISTOGRAM_BUCKETS];
        h[histogram_bucket(3_000_000_000)] = 1;
        assert_eq!(
            histogram_quantile_ns(&h, 3_000_000_000, 0.5),
            Some(3_000_000_000)
        );
    }
}
