//! Exact order statistics of a set of durations.

use serde::Serialize;

/// The percentiles every table row reports.
pub const QUANTILES: [(&str, f64); 3] = [("p50", 0.5), ("p99", 0.99), ("p99.9", 0.999)];

/// Durations in nanoseconds, sorted once.
#[derive(Debug, Clone, Default)]
pub struct Distribution {
    sorted: Vec<u64>,
}

/// A row of the table: count, min, the [`QUANTILES`] and max, in ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Summary {
    pub count: u64,
    pub min_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl Distribution {
    pub fn new(mut samples: Vec<u64>) -> Self {
        samples.sort_unstable();
        Self { sorted: samples }
    }

    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }

    pub fn samples(&self) -> &[u64] {
        &self.sorted
    }

    /// The nearest-rank `q`-quantile: the sample of rank ⌈q·n⌉ (the same rank the histogram
    /// quantiles of `ipc_types` use). `None` when empty.
    pub fn quantile(&self, q: f64) -> Option<u64> {
        let n = self.sorted.len();
        if n == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as usize).clamp(1, n);
        Some(self.sorted[rank - 1])
    }

    /// Samples strictly greater than `ns`.
    pub fn count_above(&self, ns: u64) -> u64 {
        (self.sorted.len() - self.sorted.partition_point(|&x| x <= ns)) as u64
    }

    pub fn summary(&self) -> Option<Summary> {
        Some(Summary {
            count: self.sorted.len() as u64,
            min_ns: *self.sorted.first()?,
            p50_ns: self.quantile(0.5)?,
            p99_ns: self.quantile(0.99)?,
            p999_ns: self.quantile(0.999)?,
            max_ns: *self.sorted.last()?,
        })
    }

    /// The samples of both.
    pub fn merged(&self, other: &Distribution) -> Distribution {
        let mut all = Vec::with_capacity(self.len() + other.len());
        all.extend_from_slice(&self.sorted);
        all.extend_from_slice(&other.sorted);
        Distribution::new(all)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let d = Distribution::new((1..=1000).rev().collect());
        assert_eq!(d.quantile(0.5), Some(500));
        assert_eq!(d.quantile(0.99), Some(990));
        assert_eq!(d.quantile(0.999), Some(999));
        assert_eq!(d.quantile(1.0), Some(1000));
        assert_eq!(d.quantile(0.0), Some(1));
        let s = d.summary().unwrap();
        assert_eq!((s.count, s.min_ns, s.max_ns), (1000, 1, 1000));
        assert_eq!(d.count_above(990), 10);
        assert_eq!(d.count_above(1000), 0);
        assert!(Distribution::default().summary().is_none());
    }

    #[test]
    fn merging_keeps_every_sample() {
        let a = Distribution::new(vec![5, 1, 3]);
        let b = Distribution::new(vec![4, 2]);
        assert_eq!(a.merged(&b).samples(), &[1, 2, 3, 4, 5]);
    }
}
