//! The samples a regression can use: Running, in the window, without gaps, the torques
//! aligned in time with the states.

use crate::error::IdentifyError;
use crate::estimation::Options;
use crate::regression::Signals;

/// One control period of a recording: the measured state and the commanded wheel torques.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Control period counter: a gap in it is a gap in the data.
    pub seq: u64,
    /// Time of the period's start, s.
    pub t: f64,
    /// Whether the daemon was in Running (balancing) this period.
    pub running: bool,
    pub v: f64,
    pub theta: f64,
    pub theta_dot: f64,
    pub omega: f64,
    /// Commanded torques, N·m, held over the period.
    pub tau_right: f64,
    pub tau_left: f64,
}

impl Sample {
    /// Period `seq` at `t` as the daemon records it: what the controller measured and the wheel
    /// torques (right, left) it commanded.
    pub fn measured(seq: u64, t: f64, m: &control::Measurement, tau: [f64; 2]) -> Self {
        Self {
            seq,
            t,
            running: true,
            v: m.v,
            theta: m.theta,
            theta_dot: m.theta_dot,
            omega: m.omega,
            tau_right: tau[0],
            tau_left: tau[1],
        }
    }
}

fn finite(s: &Sample) -> bool {
    [
        s.t,
        s.v,
        s.theta,
        s.theta_dot,
        s.omega,
        s.tau_right,
        s.tau_left,
    ]
    .iter()
    .all(|x| x.is_finite())
}

/// A loop that misses a deadline or wakes late (a loaded machine) leaves a gap of a few periods:
/// up to this many are bridged, a longer gap ends a stretch.
const MAX_GAP_PERIODS: f64 = 10.0;

/// The Running samples in the window, in seq order, cut into stretches (a gap of more than
/// [`MAX_GAP_PERIODS`] or a non-finite value ends one), each resampled on a uniform grid of the
/// median sample period, which it returns too.
pub(crate) fn stretches(
    samples: &[Sample],
    opts: &Options,
) -> Result<(Vec<Vec<Sample>>, f64), IdentifyError> {
    let mut running: Vec<Sample> = samples.iter().filter(|s| s.running).copied().collect();
    running.sort_by_key(|s| s.seq);
    let t0 = running.first().map(|s| s.t).unwrap_or(0.0);
    let from = opts.from_s.unwrap_or(f64::NEG_INFINITY);
    let to = opts.to_s.unwrap_or(f64::INFINITY);
    running.retain(|s| (from..=to).contains(&(s.t - t0)));
    if running.is_empty() {
        let window = match (opts.from_s, opts.to_s) {
            (None, None) => String::new(),
            (f, t) => format!(
                " between {} s and {} s",
                f.unwrap_or(0.0),
                t.map_or("the end".into(), |t| t.to_string())
            ),
        };
        return Err(IdentifyError::NoRunningSamples { window });
    }
    let mut steps: Vec<f64> = running
        .windows(2)
        .filter(|w| w[1].seq == w[0].seq + 1)
        .map(|w| w[1].t - w[0].t)
        .filter(|d| d.is_finite())
        .collect();
    steps.sort_by(f64::total_cmp);
    let h = steps.get(steps.len() / 2).copied().unwrap_or(f64::NAN);
    if !(h.is_finite() && h > 0.0) {
        return Err(IdentifyError::BadTimeStamps { step_s: h });
    }
    let mut out: Vec<Vec<Sample>> = Vec::new();
    let mut cur: Vec<Sample> = Vec::new();
    for s in running {
        let joins = cur.last().is_some_and(|p| {
            let dt = s.t - p.t;
            s.seq > p.seq && dt > 0.0 && dt <= MAX_GAP_PERIODS * h
        });
        if !joins && !cur.is_empty() {
            out.push(uniform(&std::mem::take(&mut cur), h));
        }
        if finite(&s) {
            cur.push(s);
        } else if !cur.is_empty() {
            out.push(uniform(&std::mem::take(&mut cur), h));
        }
    }
    if !cur.is_empty() {
        out.push(uniform(&cur, h));
    }
    Ok((out, h))
}

/// `stretch` on the grid t_0 + k·h: the states interpolated linearly between the samples around
/// each grid time, the torque the one commanded at the sample before it (a drive holds its last
/// set-point until the next arrives).
fn uniform(stretch: &[Sample], h: f64) -> Vec<Sample> {
    let (first, last) = (stretch[0], stretch[stretch.len() - 1]);
    let n = ((last.t - first.t) / h + 1e-3).floor() as usize + 1;
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    for k in 0..n {
        let t = first.t + k as f64 * h;
        // A sample within a thousandth of a period of the grid time is at it (time stamps summed
        // period by period drift by rounding): its own torque, not the one before, goes with it.
        while i + 1 < stretch.len() && stretch[i + 1].t <= t + 1e-3 * h {
            i += 1;
        }
        let a = stretch[i];
        let Some(b) = stretch.get(i + 1) else {
            out.push(Sample {
                seq: first.seq + k as u64,
                t,
                ..a
            });
            break;
        };
        let w = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
        let lerp = |x: f64, y: f64| x + w * (y - x);
        out.push(Sample {
            seq: first.seq + k as u64,
            t,
            running: true,
            v: lerp(a.v, b.v),
            theta: lerp(a.theta, b.theta),
            theta_dot: lerp(a.theta_dot, b.theta_dot),
            omega: lerp(a.omega, b.omega),
            tau_right: a.tau_right,
            tau_left: a.tau_left,
        });
    }
    out
}

/// The torque commanded in period k is held over [t_k, t_k+1]; the state is sampled at t_k.
/// Their mean over the two periods around t_k is the torque at t_k, half a period earlier than
/// the raw column would put it.
fn aligned(tau: impl Iterator<Item = f64>) -> Vec<f64> {
    let tau: Vec<f64> = tau.collect();
    (0..tau.len())
        .map(|k| 0.5 * (tau[k.saturating_sub(1)] + tau[k]))
        .collect()
}

pub(crate) fn signals(stretch: &[Sample]) -> Signals {
    Signals {
        v: stretch.iter().map(|s| s.v).collect(),
        theta: stretch.iter().map(|s| s.theta).collect(),
        theta_dot: stretch.iter().map(|s| s.theta_dot).collect(),
        omega: stretch.iter().map(|s| s.omega).collect(),
        tau_right: aligned(stretch.iter().map(|s| s.tau_right)),
        tau_left: aligned(stretch.iter().map(|s| s.tau_left)),
    }
}
