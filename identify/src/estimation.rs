//! From samples to parameters: the Running stretches, the filtered regression, the two-step
//! weighted solve, the intervals and the diagnosis (docs/identification.md).

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::error::IdentifyError;
use crate::filter::Butterworth;
use crate::regression::{append_rows, singular_values, solve, Known, Param, Rows, P};
pub use crate::stretches::Sample;
use crate::stretches::{signals, stretches};

/// The figure that fixes the scale. The model's equations hold unchanged when every inertia,
/// Mp·L and every torque scale are multiplied by one factor and Jr and Jδ shift to keep the
/// measured masses' share (docs/identification.md, "Why one more figure"): the data fix all but
/// this factor, the anchor fixes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AnchorKind {
    /// Jr measured (or taken from the drive's and wheel's data), kg·m².
    WheelInertia,
    /// L measured (the body hung or balanced on an edge), m.
    ComHeight,
    /// The drives' mean torque scale (k_R + k_L)/2 known, e.g. 1 for calibrated motor constants.
    TorqueScale,
}

impl AnchorKind {
    pub fn name(self) -> &'static str {
        match self {
            AnchorKind::WheelInertia => "jr",
            AnchorKind::ComHeight => "l",
            AnchorKind::TorqueScale => "torque scale",
        }
    }

    /// a with aᵀθ = the anchor's value.
    fn row(self, known: &Known) -> [f64; P] {
        let mut a = [0.0; P];
        match self {
            AnchorKind::WheelInertia => a[Param::Jr.index()] = 1.0,
            AnchorKind::ComHeight => a[Param::MpL.index()] = 1.0 / known.mp,
            AnchorKind::TorqueScale => {
                a[Param::KRight.index()] = 0.5;
                a[Param::KLeft.index()] = 0.5;
            }
        }
        a
    }

    fn param(self) -> Option<Param> {
        match self {
            AnchorKind::WheelInertia => Some(Param::Jr),
            AnchorKind::ComHeight => Some(Param::MpL),
            AnchorKind::TorqueScale => None,
        }
    }
}

/// The scale's anchor: its kind, value and relative standard deviation. The solve holds it
/// exactly; its uncertainty is added to the covariance along the direction the data cannot see,
/// so it reaches every interval without the noise pulling the scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Anchor {
    pub kind: AnchorKind,
    pub value: f64,
    pub rel_sd: f64,
}

/// How the identification is run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Options {
    /// Butterworth cutoff, Hz.
    pub cutoff_hz: f64,
    /// Butterworth order (even).
    pub order: usize,
    pub anchor: Anchor,
    /// Window, s since the first Running sample.
    pub from_s: Option<f64>,
    pub to_s: Option<f64>,
    /// A parameter whose sd is above this fraction of its value is "not excited".
    pub rel_sd_limit: f64,
    /// A singular value below this fraction of the largest is a weak direction.
    pub weak_ratio: f64,
    /// Fewest rows per equation.
    pub min_rows: usize,
    /// How much earlier the instruments are taken, s; 0 for plain least squares (biased by
    /// the measurement noise the controller feeds back). Default: one period of the cutoff
    /// ([`Options::LAG_CUTOFF_PERIODS`]).
    pub instrument_lag_s: Option<f64>,
    /// Instrument sets: the rows at the lag, 1.5 times the lag, twice the lag…
    pub instruments: usize,
}

impl Options {
    pub const DEFAULT_CUTOFF_HZ: f64 = 5.0;
    /// The default instrument lag in periods of the cutoff: past the filter's reach on both
    /// sides, so the noise in an instrument and in its row never overlap.
    pub const LAG_CUTOFF_PERIODS: f64 = 1.0;

    pub fn new(anchor: Anchor) -> Self {
        Self {
            cutoff_hz: Self::DEFAULT_CUTOFF_HZ,
            order: 4,
            anchor,
            from_s: None,
            to_s: None,
            rel_sd_limit: 0.1,
            weak_ratio: 0.01,
            min_rows: 100,
            instrument_lag_s: None,
            instruments: 3,
        }
    }
}

/// A value with its standard deviation and its 95 % half-interval (1.96·sd).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    pub value: f64,
    pub sd: f64,
    pub ci95: f64,
}

impl Estimate {
    fn new(value: f64, var: f64) -> Self {
        let sd = var.max(0.0).sqrt();
        Self {
            value,
            sd,
            ci95: 1.96 * sd,
        }
    }

    /// sd / |value| (infinite at 0).
    pub fn rel_sd(&self) -> f64 {
        self.sd / self.value.abs()
    }

    pub fn contains(&self, x: f64) -> bool {
        (x - self.value).abs() <= self.ci95
    }
}

/// A base parameter as identified.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BaseEstimate {
    pub param: Param,
    #[serde(flatten)]
    pub estimate: Estimate,
    /// Fixed by the anchor rather than by the data.
    pub anchored: bool,
    /// Informed by the data: relative sd under the limit, in no weak direction.
    pub excited: bool,
}

/// How well one equation fits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EquationFit {
    pub equation: &'static str,
    pub rows: usize,
    pub rms_residual: f64,
    /// 1 − Σe² / Σ(u − ū)², u the equation's torque term: the share of the torque's variation
    /// the model explains.
    pub r_squared: f64,
    /// The weight of the second step, 1/σ_e².
    pub weight: f64,
}

/// A combination of parameters the data hardly inform.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WeakDirection {
    /// Singular value over the largest (columns scaled to unit norm).
    pub ratio: f64,
    /// The parameters the direction is made of (|component| ≥ 0.3), largest first.
    pub params: Vec<(Param, f64)>,
}

/// A result the physics refuses: most often a sign wrong in the setup.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    pub what: &'static str,
    pub detail: String,
}

/// Everything an identification found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identification {
    pub known: Known,
    pub options: Options,
    pub base: Vec<BaseEstimate>,
    /// θ's covariance, σ²·(ΦᵀWΦ)⁻¹, in the order of [`Param::ALL`].
    pub covariance: [[f64; P]; P],
    /// L = MpL/Mp.
    pub l: Estimate,
    /// Jp = I − MpL²/Mp.
    pub jp: Estimate,
    pub fits: Vec<EquationFit>,
    /// σ² of the second step's weighted residuals (≈ 1 when the weights are right).
    pub sigma2: f64,
    pub weak: Vec<WeakDirection>,
    /// Smallest over largest singular value of the data's rows alone, without the anchor:
    /// the unobservable scale makes it small.
    pub data_condition: f64,
    pub segments: usize,
    pub samples: usize,
    pub sample_period_s: f64,
    /// Rows are kept every `stride` samples: about twice the cutoff's rate.
    pub stride: usize,
    pub problems: Vec<Problem>,
}

impl Identification {
    pub fn get(&self, p: Param) -> &BaseEstimate {
        &self.base[p.index()]
    }

    /// The robot parameters: the measured ones and L, Jp, Jr, Jδ as identified.
    pub fn robot_params(&self) -> control::RobotParams {
        let k = self.known;
        control::RobotParams {
            mp: k.mp,
            l: self.l.value,
            jp: self.jp.value,
            jr: self.get(Param::Jr).estimate.value,
            r: k.r,
            mr: k.mr,
            g: k.g,
            d_bar: k.d_bar,
            j_delta: self.get(Param::JDelta).estimate.value,
        }
    }
}

fn check_known(k: &Known) -> Result<(), IdentifyError> {
    for (name, value) in [
        ("mp", k.mp),
        ("mr", k.mr),
        ("r", k.r),
        ("d_bar", k.d_bar),
        ("g", k.g),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(IdentifyError::BadKnown { name, value });
        }
    }
    Ok(())
}

/// The stacked system √W·Φ, √W·y of the equations with weights `w` (Φ or the instruments Z).
fn stack<R: AsRef<[f64]>>(
    rows: &Rows,
    m: &[Vec<R>; 3],
    w: [f64; 3],
) -> (DMatrix<f64>, DVector<f64>) {
    let n = rows.len();
    let cols = m[0].first().map_or(P, |r| r.as_ref().len());
    let mut a = DMatrix::zeros(3 * n, cols);
    let mut b = DVector::zeros(3 * n);
    for e in 0..3 {
        let sw = w[e].sqrt();
        for (k, (phi, y)) in m[e].iter().zip(&rows.y[e]).enumerate() {
            for (j, x) in phi.as_ref().iter().enumerate() {
                a[(e * n + k, j)] = sw * x;
            }
            b[e * n + k] = sw * y;
        }
    }
    (a, b)
}

/// The regressor projected on the instruments' span (the first stage of two-stage least
/// squares), Φ̂ = Z·Z⁺·Φ (by SVD), with the anchor row (a, value) at weight `w_anchor` appended.
fn projected(
    rows: &Rows,
    w: [f64; 3],
    (a_row, value, w_anchor): ([f64; P], f64, f64),
) -> Option<(DMatrix<f64>, DVector<f64>)> {
    let (a, b) = stack(rows, &rows.phi, w);
    let (z, _) = stack(rows, &rows.z, w);
    let x = z.clone().svd(true, true).solve(&a, 0.0).ok()?;
    let fitted = &z * x;
    let n = fitted.nrows();
    let mut a = fitted.insert_row(n, 0.0);
    let mut b = b.insert_row(n, 0.0);
    let sw = w_anchor.sqrt();
    for j in 0..P {
        a[(n, j)] = sw * a_row[j];
    }
    b[n] = sw * value;
    Some((a, b))
}

fn residuals(rows: &Rows, e: usize, theta: &[f64; P]) -> Vec<f64> {
    rows.phi[e]
        .iter()
        .zip(&rows.y[e])
        .map(|(phi, y)| phi.iter().zip(theta).map(|(p, t)| p * t).sum::<f64>() - y)
        .collect()
}

fn mean_square(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64
}

fn variance(x: &[f64]) -> f64 {
    let m = x.iter().sum::<f64>() / x.len().max(1) as f64;
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len().max(1) as f64
}

/// Identifies θ from `samples` (docs/identification.md, "The regression"): (E1)–(E3) stacked,
/// filtered and decimated, solved by two-stage least squares with the rows of earlier samples as
/// instruments (the controller feeds the measurement noise back into the torques, which biases
/// plain least squares towards zero); first with the equations scaled only to balance their
/// units, then each weighted by the inverse of its residual variance; 95 % intervals from
/// σ²·(Φ̂ᵀWΦ̂)⁻¹ plus the anchor's share.
pub fn identify(
    samples: &[Sample],
    known: &Known,
    opts: &Options,
) -> Result<Identification, IdentifyError> {
    check_known(known)?;
    let anchor = opts.anchor;
    if !(anchor.value.is_finite()
        && anchor.value > 0.0
        && anchor.rel_sd.is_finite()
        && anchor.rel_sd > 0.0)
    {
        return Err(IdentifyError::BadAnchor {
            name: anchor.kind.name(),
            value: anchor.value,
            rel_sd: anchor.rel_sd,
        });
    }
    let (stretches, h) = stretches(samples, opts)?;
    let filter =
        Butterworth::new(opts.order, opts.cutoff_hz, 1.0 / h).ok_or(IdentifyError::BadFilter {
            cutoff_hz: opts.cutoff_hz,
            order: opts.order,
            sample_hz: 1.0 / h,
        })?;
    let stride = ((0.5 / opts.cutoff_hz / h).round() as usize).max(1);
    let lag_s = opts
        .instrument_lag_s
        .unwrap_or(Options::LAG_CUTOFF_PERIODS / opts.cutoff_hz);
    let lag = if lag_s.is_finite() && lag_s > 0.0 {
        (lag_s / h).round() as usize
    } else {
        0
    };
    let lags: Vec<usize> = (0..opts.instruments.max(1))
        .map(|i| lag + i * lag / 2)
        .collect();
    let per_segment = 2 * filter.settling() + lags.last().copied().unwrap_or(0) + 1;
    let mut rows = Rows::default();
    let mut used = 0;
    let mut segments = 0;
    for s in stretches.iter().filter(|s| s.len() >= per_segment) {
        append_rows(&mut rows, &signals(s), known, h, &filter, stride, &lags);
        used += s.len();
        segments += 1;
    }
    if rows.len() < opts.min_rows.max(P) {
        return Err(IdentifyError::TooFewSamples {
            usable: used,
            per_segment,
            needed: opts.min_rows.max(P) * stride + 2 * filter.settling(),
        });
    }

    // Step 1: each equation scaled by its torque term's size (they are in N and N·m), the
    // anchor nearly hard.
    let a_row = anchor.kind.row(known);
    let w1: [f64; 3] = std::array::from_fn(|e| {
        let ms = mean_square(&rows.torque[e]);
        if ms > 0.0 {
            1.0 / ms
        } else {
            1.0
        }
    });
    let hard = 1.0 / (1e-6 * anchor.value).powi(2);
    let rcond = 1e-13;
    let singular = |w: [f64; 3]| {
        let sv = singular_values(&stack(&rows, &rows.phi, w).0);
        IdentifyError::Singular {
            ratio: sv.last().copied().unwrap_or(0.0) / sv.first().copied().unwrap_or(1.0),
        }
    };
    let (a, b) = projected(&rows, w1, (a_row, anchor.value, hard)).ok_or_else(|| singular(w1))?;
    let first = solve(&a, &b, rcond).ok_or_else(|| singular(w1))?;

    // Step 2: W_e = 1/σ_e², the anchor at its own variance.
    let w2: [f64; 3] = std::array::from_fn(|e| {
        let floor = (1e-12 * mean_square(&rows.torque[e])).max(1e-300);
        1.0 / mean_square(&residuals(&rows, e, &first.theta)).max(floor)
    });
    let (a, b) = projected(&rows, w2, (a_row, anchor.value, hard)).ok_or_else(|| singular(w2))?;
    let sol = solve(&a, &b, rcond).ok_or_else(|| singular(w2))?;
    let theta = sol.theta;

    let n = rows.len();
    let chi2: f64 = (0..3)
        .map(|e| {
            w2[e]
                * residuals(&rows, e, &theta)
                    .iter()
                    .map(|r| r * r)
                    .sum::<f64>()
        })
        .sum();
    let dof = (3 * n).saturating_sub(P - 1).max(1);
    let sigma2 = chi2 / dof as f64;
    // The data's covariance at the anchor's value, plus the anchor's own uncertainty carried
    // along the direction the data cannot see.
    let scale = scale_direction(&theta, known);
    let along: f64 = a_row.iter().zip(&scale).map(|(a, d)| a * d).sum();
    let var_alpha = (anchor.rel_sd * anchor.value / along).powi(2);
    let cov: [[f64; P]; P] = std::array::from_fn(|i| {
        std::array::from_fn(|j| sigma2 * sol.inv_normal[i][j] + var_alpha * scale[i] * scale[j])
    });

    let fits = (0..3)
        .map(|e| {
            let res = residuals(&rows, e, &theta);
            let ss_tot = variance(&rows.torque[e]) * n as f64;
            let ss_res: f64 = res.iter().map(|r| r * r).sum();
            EquationFit {
                equation: ["E1 (forward)", "E2 (pitch)", "E3 (yaw)"][e],
                rows: n,
                rms_residual: mean_square(&res).sqrt(),
                r_squared: if ss_tot > 0.0 {
                    1.0 - ss_res / ss_tot
                } else {
                    f64::NAN
                },
                weight: w2[e],
            }
        })
        .collect();

    let weak: Vec<WeakDirection> = sol
        .singular
        .iter()
        .filter(|(s, _)| *s < opts.weak_ratio * sol.singular[0].0)
        .map(|(s, v)| {
            let mut params: Vec<(Param, f64)> = Param::ALL
                .iter()
                .map(|&p| (p, v[p.index()]))
                .filter(|(_, c)| c.abs() >= 0.3)
                .collect();
            params.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
            WeakDirection {
                ratio: s / sol.singular[0].0,
                params,
            }
        })
        .collect();
    let in_weak = |p: Param| weak.iter().any(|w| w.params.iter().any(|(q, _)| *q == p));

    let base: Vec<BaseEstimate> = Param::ALL
        .iter()
        .map(|&p| {
            let estimate = Estimate::new(theta[p.index()], cov[p.index()][p.index()]);
            let anchored = anchor.kind.param() == Some(p);
            BaseEstimate {
                param: p,
                estimate,
                anchored,
                excited: anchored || (estimate.rel_sd() <= opts.rel_sd_limit && !in_weak(p)),
            }
        })
        .collect();

    let (mpl_i, i_i) = (Param::MpL.index(), Param::I.index());
    let mpl = theta[mpl_i];
    let l = Estimate::new(mpl / known.mp, cov[mpl_i][mpl_i] / (known.mp * known.mp));
    // Jp = I − MpL²/Mp; gradient (∂/∂I, ∂/∂MpL) = (1, −2·MpL/Mp).
    let g_mpl = -2.0 * mpl / known.mp;
    let jp = Estimate::new(
        theta[i_i] - mpl * mpl / known.mp,
        cov[i_i][i_i] + 2.0 * g_mpl * cov[i_i][mpl_i] + g_mpl * g_mpl * cov[mpl_i][mpl_i],
    );

    let (data_a, _) = stack(&rows, &rows.phi, w2);
    let sv = singular_values(&data_a);
    let data_condition = sv.last().copied().unwrap_or(0.0) / sv.first().copied().unwrap_or(1.0);

    let problems = problems(&theta, &jp);
    Ok(Identification {
        known: *known,
        options: *opts,
        base,
        covariance: cov,
        l,
        jp,
        fits,
        sigma2,
        weak,
        data_condition,
        segments,
        samples: used,
        sample_period_s: h,
        stride,
        problems,
    })
}

/// dθ/dα along the family of parameters that move the robot identically: Mp·L, I, k and b
/// scaled by α, M = Mp + 2Mr + 2Jr/R² and Iδ = Jδ + (Mr + Jr/R²)·D̄²/2 scaled by α through Jr
/// and Jδ alone (the weighed masses stay). At α = 1: d(Jr)/dα = R²·M/2, d(Jδ)/dα = Iδ − M·D̄²/4.
fn scale_direction(theta: &[f64; P], known: &Known) -> [f64; P] {
    let t = |p: Param| theta[p.index()];
    let (r2, d2) = (known.r * known.r, known.d_bar * known.d_bar);
    let m = known.mp + 2.0 * known.mr + 2.0 * t(Param::Jr) / r2;
    let i_delta = t(Param::JDelta) + (known.mr + t(Param::Jr) / r2) * d2 / 2.0;
    let mut d = *theta;
    d[Param::Jr.index()] = r2 * m / 2.0;
    d[Param::JDelta.index()] = i_delta - m * d2 / 4.0;
    d
}

/// The results no real robot can have, each with the setup fault that usually causes it.
fn problems(theta: &[f64; P], jp: &Estimate) -> Vec<Problem> {
    let mut out = Vec::new();
    let mut say = |ok: bool, what: &'static str, detail: String| {
        if !ok {
            out.push(Problem { what, detail });
        }
    };
    let t = |p: Param| theta[p.index()];
    say(
        t(Param::MpL) > 0.0,
        "mp_l",
        format!("Mp·L = {:.4} ≤ 0: the centre of gravity below the axle; the sign of theta (and theta_dot) is most likely flipped", t(Param::MpL)),
    );
    say(
        jp.value > 0.0,
        "jp",
        format!("I < Mp·L²/Mp (Jp = {:.4} < 0): the pitch equation is inconsistent; check the sign of theta_dot against theta, and the drives' direction", jp.value),
    );
    say(
        t(Param::JDelta) > 0.0,
        "j_delta",
        format!("Jδ = {:.4} < 0: the yaw equation has the wrong sign; the IMU's yaw rate (omega) is most likely flipped, or the right and left wheels swapped", t(Param::JDelta)),
    );
    for (p, side) in [(Param::KRight, "right"), (Param::KLeft, "left")] {
        say(
            t(p) > 0.0,
            p.name(),
            format!("k_{side} = {:.4} ≤ 0: the {side} drive turns against its command; its direction is flipped in the drive or the node map", t(p)),
        );
    }
    say(
        t(Param::Jr) > 0.0,
        "jr",
        format!("Jr = {:.5} ≤ 0: the forward equation is inconsistent; check the sign and scale of v, and the scale anchor", t(Param::Jr)),
    );
    say(
        t(Param::B) >= 0.0,
        "b",
        format!("b = {:.4} < 0: friction that drives the wheels; the wheel speeds or the torque signs disagree", t(Param::B)),
    );
    out
}
