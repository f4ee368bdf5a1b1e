//! Zero-phase low-pass filtering and differentiation of uniformly sampled signals: a Butterworth
//! filter run forward and backward (no phase lag, so the filtered columns of a regression stay
//! aligned in time), and central differences.

use std::f64::consts::PI;

/// One second-order section in transposed direct form II, a₀ = 1.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    /// The low-pass section ω_c² / (s² + s·ω_c/Q + ω_c²) by the bilinear transform, the cutoff
    /// pre-warped so that it lands at `cutoff_hz` exactly.
    fn low_pass(cutoff_hz: f64, sample_hz: f64, q: f64) -> Self {
        let k = (PI * cutoff_hz / sample_hz).tan();
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Self {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
        }
    }

    /// Filters `x` in place, the state started at the steady state of `x[0]` (unit DC gain),
    /// so that a signal that starts away from zero does not ring.
    fn run(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let mut z2 = (b2 - a2) * x0;
        let mut z1 = (b1 - a1) * x0 + z2;
        for xi in x.iter_mut() {
            let u = *xi;
            let y = b0 * u + z1;
            z1 = b1 * u - a1 * y + z2;
            z2 = b2 * u - a2 * y;
            *xi = y;
        }
    }
}

/// A Butterworth low-pass of even order as a cascade of second-order sections.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth {
    sections: Vec<Biquad>,
    /// Samples of padding at each end: a few time constants of the filter.
    pad: usize,
}

impl Butterworth {
    /// Order `order` (2 or 4 are the useful ones; any even order ≥ 2), cutoff `cutoff_hz` below
    /// the Nyquist frequency of `sample_hz`; `None` otherwise. The poles of the k-th section
    /// have Q = 1 / (2·cos((2k − 1)·π / (2n))).
    pub fn new(order: usize, cutoff_hz: f64, sample_hz: f64) -> Option<Self> {
        let valid = order >= 2
            && order.is_multiple_of(2)
            && cutoff_hz.is_finite()
            && sample_hz.is_finite()
            && cutoff_hz > 0.0
            && cutoff_hz < 0.5 * sample_hz;
        if !valid {
            return None;
        }
        let n = order as f64;
        let sections = (1..=order / 2)
            .map(|k| {
                let q = 1.0 / (2.0 * ((2.0 * k as f64 - 1.0) * PI / (2.0 * n)).cos());
                Biquad::low_pass(cutoff_hz, sample_hz, q)
            })
            .collect();
        let pad = (3.0 * sample_hz / cutoff_hz).ceil() as usize;
        Some(Self { sections, pad })
    }

    /// Samples at each end of a filtered signal still marked by its edges: what a regression
    /// should leave out.
    pub fn settling(&self) -> usize {
        self.pad
    }

    fn run(&self, x: &mut [f64]) {
        for s in &self.sections {
            s.run(x);
        }
    }

    /// Zero-phase filtering (forward, then backward: the squared magnitude, no phase). The
    /// signal is extended at both ends by its point reflection about the end value, so that
    /// the edges start from a continuation of the signal's slope rather than a step.
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n < 2 {
            return x.to_vec();
        }
        let pad = self.pad.min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        ext.extend((1..=pad).rev().map(|i| 2.0 * x[0] - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
        self.run(&mut ext);
        ext.reverse();
        self.run(&mut ext);
        ext.reverse();
        ext[pad..pad + n].to_vec()
    }
}

/// dx/dt by central differences at step `h` (one-sided at the two ends).
pub fn derivative(x: &[f64], h: f64) -> Vec<f64> {
    let n = x.len();
    match n {
        0 => Vec::new(),
        1 => vec![0.0],
        _ => (0..n)
            .map(|k| {
                let (lo, hi) = (k.saturating_sub(1), (k + 1).min(n - 1));
                (x[hi] - x[lo]) / ((hi - lo) as f64 * h)
            })
            .collect(),
    }
}
