//! A computer's timing in an offline run: when the control loop really wakes, and how old the
//! sensor samples it reads are (docs/compensated-surface.md §9). The loop is modelled as the
//! daemon's `os::PeriodicTimer` runs it: deadlines on a fixed grid, each wake-up late by a
//! latency drawn from a seeded distribution, a deadline passed by a whole period skipped (a
//! missed period), never a burst of catch-up cycles. The sensors sample on their own clock,
//! once a nominal period on the same grid, so the newest sample a period reads is as old as
//! the wake-up is late (plus a period per missed deadline).

use std::cell::{Cell, RefCell};

use os::clock::Clock;
use os::timer::{PeriodicTimer, Tick};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Most points of a latency distribution.
pub const MAX_QUANTILES: usize = 16;

/// Why a timing model was refused.
#[derive(Debug, Error, PartialEq)]
pub enum TimingError {
    #[error("a timing model needs 1 to {MAX_QUANTILES} latency points (got {0})")]
    Points(usize),
    #[error(
        "latency point {index}: probability {p} must be in (0, 1] and above the previous point's"
    )]
    Probability { index: usize, p: f64 },
    #[error(
        "latency point {index}: {latency_us} µs must be finite, ≥ 0, not below the previous \
         point's and at most 1 s"
    )]
    Latency { index: usize, latency_us: f64 },
    #[error("the last latency point must have probability 1 (got {0}): the distribution's end")]
    Open(f64),
}

/// The wake-up latency's distribution as points (probability, latency µs) of its cumulative
/// distribution function, linear in between and from (0, 0): the form in which the latency
/// harness's percentiles are quoted (p50, p90, p99, p99.9, max).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingModel {
    points: [(f64, f64); MAX_QUANTILES],
    len: usize,
    pub seed: u64,
}

impl TimingModel {
    /// Validates the points: probabilities increasing to exactly 1, latencies not decreasing,
    /// each within 0–1 s.
    pub fn new(points: &[(f64, f64)], seed: u64) -> Result<Self, TimingError> {
        if points.is_empty() || points.len() > MAX_QUANTILES {
            return Err(TimingError::Points(points.len()));
        }
        let mut prev = (0.0, 0.0);
        for (index, &(p, latency_us)) in points.iter().enumerate() {
            if !(p.is_finite() && p > prev.0 && p <= 1.0) {
                return Err(TimingError::Probability { index, p });
            }
            if !(latency_us.is_finite() && latency_us >= prev.1 && latency_us <= 1e6) {
                return Err(TimingError::Latency { index, latency_us });
            }
            prev = (p, latency_us);
        }
        if prev.0 != 1.0 {
            return Err(TimingError::Open(prev.0));
        }
        let mut table = [(0.0, 0.0); MAX_QUANTILES];
        table[..points.len()].copy_from_slice(points);
        Ok(Self {
            points: table,
            len: points.len(),
            seed,
        })
    }

    /// Its points.
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points[..self.len]
    }

    /// The latency, µs, at cumulative probability `u` in [0, 1].
    pub fn quantile_us(&self, u: f64) -> f64 {
        let mut lo = (0.0, 0.0);
        for &(p, l) in self.points() {
            if u <= p {
                let span = p - lo.0;
                return lo.1 + (l - lo.1) * ((u - lo.0) / span).clamp(0.0, 1.0);
            }
            lo = (p, l);
        }
        lo.1
    }

    /// The share of wake-ups later than `latency_us`.
    pub fn share_later_than(&self, latency_us: f64) -> f64 {
        let mut lo = (0.0, 0.0);
        for &(p, l) in self.points() {
            if latency_us < l {
                let u = lo.0 + (p - lo.0) * ((latency_us - lo.1) / (l - lo.1)).max(0.0);
                return 1.0 - u;
            }
            lo = (p, l);
        }
        0.0
    }
}

/// A named timing of the computers this runs on, for `balanced-sim offline --timing` and the
/// study's timing axis. The figures are shapes measured here (docs/benchmarks.md): the
/// harness's wake-up percentiles on a quiet and on a loaded machine, and the share of missed
/// periods of the emulated VM of the vcan tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimingPreset {
    /// Lock-step: every period exactly on its deadline, sensors read at the deadline.
    Quiet,
    /// A machine loaded by other processes: wake-ups of tens of µs, 9 % of them later than a
    /// period, 8 % of the deadlines missed (`stress-ng --cpu 2 --io 1 --vm 1` beside the loop).
    Loaded,
    /// The emulated VM of the vcan tests: wake-ups of hundreds of µs, 12 % of them later than
    /// a period, some by several, 16 % of the deadlines missed.
    Vm,
}

impl TimingPreset {
    pub const ALL: [TimingPreset; 3] = [Self::Quiet, Self::Loaded, Self::Vm];

    pub fn name(self) -> &'static str {
        match self {
            Self::Quiet => "quiet",
            Self::Loaded => "loaded",
            Self::Vm => "vm",
        }
    }

    /// The preset of this name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Its latency model for a loop of period `period_s` (None: lock-step). The points are in
    /// periods of the 1 kHz loop they were measured on, scaled to `period_s`.
    pub fn model(self, period_s: f64, seed: u64) -> Option<TimingModel> {
        // (cumulative probability, latency in periods)
        let shape: &[(f64, f64)] = match self {
            Self::Quiet => return None,
            Self::Loaded => &[
                (0.5, 0.015),
                (0.8, 0.06),
                (0.91, 1.0),
                (0.99, 2.5),
                (0.999, 6.0),
                (1.0, 12.0),
            ],
            Self::Vm => &[
                (0.5, 0.15),
                (0.8, 0.6),
                (0.88, 1.0),
                (0.98, 3.0),
                (0.999, 8.0),
                (1.0, 20.0),
            ],
        };
        let mut points = [(0.0, 0.0); MAX_QUANTILES];
        for (out, &(p, periods)) in points.iter_mut().zip(shape) {
            *out = (p, periods * period_s * 1e6);
        }
        TimingModel::new(&points[..shape.len()], seed).ok()
    }
}

/// The clock the modelled loop sleeps on: a sleep until a deadline returns a drawn latency
/// after it (or at once, when the deadline has passed).
#[derive(Debug, Clone)]
struct LatencyClock {
    model: TimingModel,
    rng: RefCell<ChaCha8Rng>,
    now_ns: Cell<u64>,
}

impl Clock for LatencyClock {
    fn now(&self) -> u64 {
        self.now_ns.get()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        // 53 random bits: a uniform draw in [0, 1).
        let u = (self.rng.borrow_mut().next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let latency_ns = (self.model.quantile_us(u) * 1e3).round() as u64;
        let woke = self
            .now_ns
            .get()
            .max(deadline_ns)
            .saturating_add(latency_ns);
        self.now_ns.set(woke);
    }
}

/// The modelled loop: the daemon's own `os::PeriodicTimer` on a clock whose sleeps end late by
/// the model's latencies, each cycle ending where it woke (its compute time, microseconds, is
/// left out).
#[derive(Debug, Clone)]
pub struct LoopClock {
    timer: PeriodicTimer<LatencyClock>,
    period_ns: u64,
}

impl LoopClock {
    /// The first deadline is at 0, where the clock starts: the first period runs on time.
    pub fn new(model: TimingModel, period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        let clock = LatencyClock {
            rng: RefCell::new(ChaCha8Rng::seed_from_u64(model.seed)),
            model,
            now_ns: Cell::new(0),
        };
        let timer = PeriodicTimer::starting_at(period_ns, 0, clock)
            .expect("a period of at least 1 ns is valid");
        Self { timer, period_ns }
    }

    /// The next wake-up, as the timer gives it to the loop.
    pub fn next_wake(&mut self) -> Tick {
        self.timer.wait_next()
    }

    /// The newest sensor sample's time at `woke_ns`: the last grid point not after it.
    pub fn sampled_ns(&self, woke_ns: u64) -> u64 {
        woke_ns - woke_ns % self.period_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_points_are_refused_by_name() {
        assert_eq!(TimingModel::new(&[], 0), Err(TimingError::Points(0)));
        assert_eq!(
            TimingModel::new(&[(0.5, 10.0), (0.4, 20.0), (1.0, 30.0)], 0),
            Err(TimingError::Probability { index: 1, p: 0.4 })
        );
        assert_eq!(
            TimingModel::new(&[(0.5, 10.0), (1.0, 5.0)], 0),
            Err(TimingError::Latency {
                index: 1,
                latency_us: 5.0
            })
        );
        assert!(matches!(
            TimingModel::new(&[(0.5, f64::NAN), (1.0, 5.0)], 0),
            Err(TimingError::Latency { index: 0, .. })
        ));
        assert!(matches!(
            TimingModel::new(&[(f64::NAN, 1.0)], 0),
            Err(TimingError::Probability { index: 0, .. })
        ));
        assert_eq!(
            TimingModel::new(&[(0.5, 10.0), (0.9, 20.0)], 0),
            Err(TimingError::Open(0.9))
        );
        assert!(TimingModel::new(&[(1.0, 2e6)], 0).is_err(), "a 2 s latency");
    }

    #[test]
    fn quantiles_interpolate_the_points() {
        let m = TimingModel::new(&[(0.5, 10.0), (0.9, 100.0), (1.0, 1000.0)], 0).unwrap();
        assert_eq!(m.quantile_us(0.0), 0.0);
        assert_eq!(m.quantile_us(0.25), 5.0);
        assert_eq!(m.quantile_us(0.5), 10.0);
        assert!((m.quantile_us(0.7) - 55.0).abs() < 1e-9);
        assert_eq!(m.quantile_us(1.0), 1000.0);
        assert!((m.share_later_than(100.0) - 0.1).abs() < 1e-12);
        assert!((m.share_later_than(550.0) - 0.05).abs() < 1e-12);
        assert_eq!(m.share_later_than(1000.0), 0.0);
    }

    /// The presets' missed-period shares are what their names promise, and the modelled timer
    /// skips deadlines as the daemon's does: the grid keeps its phase, no catch-up burst.
    #[test]
    fn the_clock_misses_the_share_of_periods_its_model_gives() {
        let period_ns = 1_000_000;
        for (preset, low, high) in [
            (TimingPreset::Loaded, 0.06, 0.11),
            (TimingPreset::Vm, 0.12, 0.18),
        ] {
            let model = preset.model(1e-3, 7).unwrap();
            let mut clock = LoopClock::new(model, period_ns);
            let mut prev = clock.next_wake();
            assert_eq!(
                (prev.woke_ns, prev.missed),
                (0, 0),
                "the first period is on time"
            );
            let (mut late, mut missed, n) = (0u64, 0u64, 100_000u64);
            for _ in 0..n {
                let w = clock.next_wake();
                assert!(w.woke_ns >= w.deadline_ns && w.deadline_ns.is_multiple_of(period_ns));
                assert!(w.deadline_ns > prev.deadline_ns, "no deadline twice");
                assert!(w.woke_ns >= prev.woke_ns);
                // A late wake-up runs at once; otherwise the loop slept to its deadline.
                assert!(w.woke_ns == prev.woke_ns || w.deadline_ns > prev.woke_ns);
                if w.woke_ns - prev.woke_ns > 3 * period_ns / 2 {
                    late += 1;
                }
                missed += w.missed;
                let sampled = clock.sampled_ns(w.woke_ns);
                assert!(sampled <= w.woke_ns && w.woke_ns - sampled < period_ns);
                prev = w;
            }
            // Missed: deadlines skipped, the daemon's `overruns`, per deadline.
            let share = missed as f64 / (prev.deadline_ns / period_ns) as f64;
            let late = late as f64 / n as f64;
            println!(
                "{}: {share} of deadlines missed, {late} of periods late",
                preset.name()
            );
            assert!(
                (low..high).contains(&share),
                "{}: {share} of deadlines missed",
                preset.name()
            );
        }
        assert!(TimingPreset::Quiet.model(1e-3, 0).is_none());
    }

    #[test]
    fn a_seed_fixes_the_wake_ups() {
        let model = TimingPreset::Vm.model(1e-3, 3).unwrap();
        let run = |model| {
            let mut c = LoopClock::new(model, 1_000_000);
            (0..1000).map(|_| c.next_wake().woke_ns).collect::<Vec<_>>()
        };
        assert_eq!(run(model), run(model));
        assert_ne!(run(model), run(TimingModel { seed: 4, ..model }));
    }
}
