//! The step a period really had, from the loop's own wake-up stamps: what the observers, the
//! differentiators, the θ* filter and the reference integrate over when the computer's timing
//! is imperfect (docs/compensated-surface.md §9, "Timing faults"). Pure: the caller hands in
//! CLOCK_MONOTONIC stamps (the daemon) or simulated ones (the offline simulator), so both
//! decide a late, repeated or absurd period by the same rule.

/// The longest step integrated, in nominal periods. The configuration bounds every observer's
/// bandwidth to p·h ≤ 0.05 (`config::BANDWIDTH_PERIOD_MAX`), so p·dt stays ≤ 0.2, inside the
/// region where the forward-Euler maps are stable and accurate; a longer gap (a stall) is not
/// integrated in one step as if nothing had happened during it.
pub const MAX_STEP_PERIODS: u64 = 4;

/// The longest time the reference and odometry's heading move by in one period, s (or
/// [`MAX_STEP_PERIODS`] periods, when that is longer). A stall of the loop longer than this does
/// not make the reference leap ahead of a robot that, during it, ran on the last torques: the
/// robot is not asked to lunge after it.
pub const MAX_WALL_STEP_S: f64 = 0.1;

/// A period is late when it came more than this many nominal periods after the previous one
/// (numerator / denominator: 3/2).
const LATE: (u64, u64) = (3, 2);

/// How a period's step was judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// The first period after a start or reset: no previous stamp, the nominal step.
    First,
    /// On time, up to jitter: the measured step (exactly the nominal one when on the grid).
    Regular,
    /// More than 1.5 periods after the previous one (a late wake-up or skipped deadlines): the
    /// measured step.
    Late,
    /// Longer than [`MAX_STEP_PERIODS`]: bounded to it.
    Clamped,
    /// No time passed, or the clock went back: a step of zero, nothing to integrate.
    Repeated,
}

/// The step of one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodTiming {
    /// Seconds to integrate over: the measured elapsed time, bounded (observers, filters,
    /// differentiators).
    pub dt: f64,
    /// The measured elapsed time in the same unit, bounded only to [`MAX_WALL_STEP_S`]: how
    /// far the world moved (the reference, which is a function of time alone, and odometry's
    /// heading). Equal to `dt` unless the step was clamped.
    pub wall_dt: f64,
    /// Nanoseconds since the previous period's stamp (0 for the first, or when the clock went
    /// back).
    pub elapsed_ns: u64,
    /// How the step was judged.
    pub kind: StepKind,
}

impl PeriodTiming {
    /// The nominal step `h`: lock-step simulation, and the first period.
    pub fn nominal(h: f64) -> Self {
        Self {
            dt: h,
            wall_dt: h,
            elapsed_ns: 0,
            kind: StepKind::First,
        }
    }

    /// Whether the step is not the schedule's own: late, bounded or empty.
    pub fn irregular(&self) -> bool {
        matches!(
            self.kind,
            StepKind::Late | StepKind::Clamped | StepKind::Repeated
        )
    }
}

/// The step from the previous period's stamp `prev_ns` to this one's `now_ns`, for a loop of
/// nominal period `period_ns` whose controller was designed for the step `h` (seconds, the
/// same period as the controller holds it: 1/rate). A period exactly on the grid gets `h`
/// itself, bit for bit, so that a run without jitter computes what the lock-step simulation
/// does.
pub fn period_timing(prev_ns: Option<u64>, now_ns: u64, period_ns: u64, h: f64) -> PeriodTiming {
    // No previous stamp, or no schedule to judge against (a period is validated ≥ 1 ns).
    let (Some(prev), false) = (prev_ns, period_ns == 0) else {
        return PeriodTiming::nominal(h);
    };
    let elapsed_ns = now_ns.saturating_sub(prev);
    // The measured time in the controller's own unit: the nominal step scaled by the measured
    // fraction of a period, so that h and dt differ only by the timing.
    let measured = h * (elapsed_ns as f64 / period_ns as f64);
    let (kind, dt) = if elapsed_ns == period_ns {
        (StepKind::Regular, h)
    } else if elapsed_ns == 0 {
        (StepKind::Repeated, 0.0)
    } else if elapsed_ns > MAX_STEP_PERIODS.saturating_mul(period_ns) {
        (StepKind::Clamped, MAX_STEP_PERIODS as f64 * h)
    } else {
        let late = elapsed_ns.saturating_mul(LATE.1) > period_ns.saturating_mul(LATE.0);
        let kind = if late {
            StepKind::Late
        } else {
            StepKind::Regular
        };
        (kind, measured)
    };
    PeriodTiming {
        dt,
        wall_dt: if kind == StepKind::Clamped {
            measured.min(MAX_WALL_STEP_S.max(dt))
        } else {
            dt
        },
        elapsed_ns,
        kind,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_period_on_the_grid_is_exactly_h() {
        for rate in [50.0_f64, 500.0, 1000.0, 3000.0] {
            let h = 1.0 / rate;
            let period_ns = (1e9 / rate).round() as u64;
            let t = period_timing(Some(5_000_000_000), 5_000_000_000 + period_ns, period_ns, h);
            assert_eq!(t.kind, StepKind::Regular);
            assert_eq!(t.dt.to_bits(), h.to_bits(), "{rate} Hz");
            assert!(!t.irregular());
        }
    }

    #[test]
    fn the_first_period_is_nominal() {
        let t = period_timing(None, 123, 1_000_000, 1e-3);
        assert_eq!(t, PeriodTiming::nominal(1e-3));
        assert_eq!(t.kind, StepKind::First);
    }

    #[test]
    fn jitter_is_the_measured_fraction_of_a_period() {
        let t = period_timing(Some(0), 1_200_000, 1_000_000, 1e-3);
        assert_eq!(t.kind, StepKind::Regular);
        assert!((t.dt - 1.2e-3).abs() < 1e-15, "{}", t.dt);
        // Right after a late one, the next comes early: a short step, not an error.
        let t = period_timing(Some(0), 300_000, 1_000_000, 1e-3);
        assert_eq!(t.kind, StepKind::Regular);
        assert!((t.dt - 0.3e-3).abs() < 1e-15);
    }

    #[test]
    fn late_beyond_one_and_a_half_periods() {
        let at = |ns: u64| period_timing(Some(10), 10 + ns, 1_000_000, 1e-3);
        assert_eq!(at(1_500_000).kind, StepKind::Regular);
        assert_eq!(at(1_500_001).kind, StepKind::Late);
        let two = at(2_000_000);
        assert_eq!(two.kind, StepKind::Late);
        assert!(
            (two.dt - 2e-3).abs() < 1e-15,
            "a missed period is two steps' time"
        );
        assert!(two.irregular());
    }

    #[test]
    fn a_100_ms_gap_is_bounded_and_flagged() {
        let t = period_timing(Some(0), 100_000_000, 1_000_000, 1e-3);
        assert_eq!(t.kind, StepKind::Clamped);
        assert_eq!(t.elapsed_ns, 100_000_000);
        assert!((t.dt - MAX_STEP_PERIODS as f64 * 1e-3).abs() < 1e-15);
        assert!((t.wall_dt - 0.1).abs() < 1e-15, "the world moved 100 ms");
        // A stall of 2 s moves the reference 100 ms, not 2 s: no leap after it.
        let t = period_timing(Some(0), 2_000_000_000, 1_000_000, 1e-3);
        assert_eq!((t.kind, t.wall_dt), (StepKind::Clamped, MAX_WALL_STEP_S));
        // At 5 Hz four periods are longer than the bound, and stay the step.
        let t = period_timing(Some(0), 5_000_000_000, 200_000_000, 0.2);
        assert!((t.wall_dt - 0.8).abs() < 1e-12, "{t:?}");
        // Exactly the bound is still measured.
        let t = period_timing(Some(0), MAX_STEP_PERIODS * 1_000_000, 1_000_000, 1e-3);
        assert_eq!(t.kind, StepKind::Late);
    }

    #[test]
    fn a_repeated_stamp_or_a_clock_going_back_is_a_zero_step() {
        for now in [7_000, 6_000, 0] {
            let t = period_timing(Some(7_000), now, 1_000_000, 1e-3);
            assert_eq!(t.kind, StepKind::Repeated);
            assert_eq!(t.dt, 0.0);
            assert_eq!(t.elapsed_ns, 0);
        }
    }

    #[test]
    fn absurd_stamps_never_overflow_or_give_a_non_finite_step() {
        for (prev, now, period) in [
            (0, u64::MAX, 1_000_000),
            (u64::MAX, 0, 1_000_000),
            (0, u64::MAX, u64::MAX),
            (1, u64::MAX, 1),
            (0, 5, 0),
        ] {
            let t = period_timing(Some(prev), now, period, 1e-3);
            assert!(t.dt.is_finite() && t.dt >= 0.0, "{t:?}");
            assert!(t.wall_dt.is_finite() && t.wall_dt >= t.dt, "{t:?}");
            assert!(t.dt <= MAX_STEP_PERIODS as f64 * 1e-3 + 1e-15, "{t:?}");
        }
    }
}
