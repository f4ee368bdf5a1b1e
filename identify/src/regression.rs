//! The model (E1)–(E3) written linear in the base parameters, its rows built from filtered
//! signals, and the weighted least-squares solve (docs/identification.md, "The regression").

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::filter::{derivative, Butterworth};

/// The base parameters θ, in the order of the regressor's columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// Jr: one wheel's rotary inertia (wheel, gear, rotor), kg·m².
    Jr,
    /// Mp·L: the body's mass times its centre of gravity's height above the axle, kg·m.
    MpL,
    /// I = Jp + Mp·L²: the body's pitch inertia about the axle, kg·m².
    I,
    /// Jδ: the body's yaw inertia, kg·m².
    JDelta,
    /// k_R: the right drive's produced over commanded torque.
    KRight,
    /// k_L: the left drive's produced over commanded torque.
    KLeft,
    /// b: viscous friction on each wheel's rate relative to the body, N·m·s/rad.
    B,
}

/// Number of base parameters.
pub const P: usize = 7;

impl Param {
    pub const ALL: [Param; P] = [
        Param::Jr,
        Param::MpL,
        Param::I,
        Param::JDelta,
        Param::KRight,
        Param::KLeft,
        Param::B,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The name in tables and in the JSON report.
    pub fn name(self) -> &'static str {
        match self {
            Param::Jr => "jr",
            Param::MpL => "mp_l",
            Param::I => "i_pitch",
            Param::JDelta => "j_delta",
            Param::KRight => "k_right",
            Param::KLeft => "k_left",
            Param::B => "b",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Param::Jr | Param::I | Param::JDelta => "kg·m²",
            Param::MpL => "kg·m",
            Param::KRight | Param::KLeft => "",
            Param::B => "N·m·s/rad",
        }
    }

    /// What motion of the recording informs the parameter: the advice when it is not excited.
    pub fn excitation(self) -> &'static str {
        match self {
            Param::Jr => "forward acceleration: excite v",
            Param::MpL | Param::I => "pitch: excite v (the body leans to accelerate), up to 2–3 Hz",
            Param::JDelta => "yaw: excite omega",
            Param::KRight | Param::KLeft => {
                "one wheel against the other: excite omega as well as v"
            }
            Param::B => "wheel speed relative to the body: excite v and omega at low frequency",
        }
    }
}

/// What is measured rather than identified: the masses, the wheel's radius and track, gravity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Known {
    /// Mp: body mass, kg.
    pub mp: f64,
    /// Mr: one wheel's mass, kg.
    pub mr: f64,
    /// R: wheel radius, m.
    pub r: f64,
    /// D̄: distance between the wheels, m.
    pub d_bar: f64,
    /// g, m/s².
    pub g: f64,
}

impl From<&control::RobotParams> for Known {
    fn from(p: &control::RobotParams) -> Self {
        Self {
            mp: p.mp,
            mr: p.mr,
            r: p.r,
            d_bar: p.d_bar,
            g: p.g,
        }
    }
}

/// One segment of uniformly sampled signals, torques already aligned with the states.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Signals {
    pub v: Vec<f64>,
    pub theta: Vec<f64>,
    pub theta_dot: Vec<f64>,
    pub omega: Vec<f64>,
    pub tau_right: Vec<f64>,
    pub tau_left: Vec<f64>,
}

/// The stacked regression: rows of (E1), (E2), (E3), each Φ_e·θ = y_e, and the torque term of
/// each row (the side the residual is measured against).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rows {
    /// Per equation, row-major P columns.
    pub phi: [Vec<[f64; P]>; 3],
    /// The instruments of each row: the regressor `lag` samples earlier, whose measurement
    /// noise is that of other samples, and whose torques the controller computed before this
    /// row's noise was measured.
    pub z: [Vec<Vec<f64>>; 3],
    pub y: [Vec<f64>; 3],
    /// The torque side of each row at the nominal drivetrain (k = 1, b = 0), for R².
    pub torque: [Vec<f64>; 3],
}

impl Rows {
    pub fn len(&self) -> usize {
        self.y[0].len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Appends to `rows` the rows of one segment sampled at step `h`: every column is built from
/// raw signals, filtered by `filter`, differentiated where the equation needs a rate, and kept
/// every `stride`-th sample outside the filter's settling at both ends; the instruments are the
/// same rows `lags` samples earlier (the row itself for a lag of 0: plain least squares).
///
/// The products of the model are rewritten so that only filtered signals are differentiated
/// (a linear filter commutes with d/dt, not with a product): cosθ·θ̈ − sinθ·θ̇² = d(cosθ·θ̇)/dt
/// and cosθ·v̇ = d(cosθ·v)/dt + sinθ·θ̇·v.
pub fn append_rows(
    rows: &mut Rows,
    s: &Signals,
    known: &Known,
    h: f64,
    filter: &Butterworth,
    stride: usize,
    lags: &[usize],
) {
    let n = s.v.len();
    let skip = filter.settling();
    let lag = lags.iter().copied().max().unwrap_or(0);
    if n <= 2 * skip + lag {
        return;
    }
    let Known {
        mp,
        mr,
        r,
        d_bar,
        g,
    } = *known;
    let raw = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        filter.filtfilt(&(0..n).map(f).collect::<Vec<_>>())
    };
    let v = raw(&|k| s.v[k]);
    let theta_dot = raw(&|k| s.theta_dot[k]);
    let omega = raw(&|k| s.omega[k]);
    let tr = raw(&|k| s.tau_right[k]);
    let tl = raw(&|k| s.tau_left[k]);
    let c_theta_dot = raw(&|k| s.theta[k].cos() * s.theta_dot[k]);
    let c_v = raw(&|k| s.theta[k].cos() * s.v[k]);
    let gravity = raw(&|k| {
        let st = s.theta[k].sin();
        st * s.theta_dot[k] * s.v[k] - g * st
    });
    let v_dot = derivative(&v, h);
    let theta_ddot = derivative(&theta_dot, h);
    let omega_dot = derivative(&omega, h);
    let d_c_theta_dot = derivative(&c_theta_dot, h);
    let d_c_v = derivative(&c_v, h);

    let yaw_arm = d_bar / (2.0 * r);
    let yaw_wheel = d_bar * d_bar / (2.0 * r * r);
    let row = |k: usize| -> ([[f64; P]; 3], [f64; 3], [f64; 3]) {
        // Σψ̇ = 2v/R − 2θ̇ and ψ̇_R − ψ̇_L = ω·D̄/R: the friction's two combinations.
        let sum_rate = 2.0 * v[k] / r - 2.0 * theta_dot[k];
        let phi = [
            // (E1) M·v̇ + MpL·(cosθ·θ̈ − sinθ·θ̇²) = (τ_R + τ_L)/R, (Mp + 2Mr)·v̇ moved right.
            [
                2.0 * v_dot[k] / (r * r),
                d_c_theta_dot[k],
                0.0,
                0.0,
                -tr[k] / r,
                -tl[k] / r,
                sum_rate / r,
            ],
            // (E2) MpL·(cosθ·v̇ − g·sinθ) + I·θ̈ = −(τ_R + τ_L).
            [
                0.0,
                d_c_v[k] + gravity[k],
                theta_ddot[k],
                0.0,
                tr[k],
                tl[k],
                -sum_rate,
            ],
            // (E3) Iδ_total·ω̇ = D̄/(2R)·(τ_R − τ_L), Mr·D̄²/2·ω̇ moved right.
            [
                yaw_wheel * omega_dot[k],
                0.0,
                0.0,
                omega_dot[k],
                -yaw_arm * tr[k],
                yaw_arm * tl[k],
                yaw_wheel * omega[k],
            ],
        ];
        let y = [
            -(mp + 2.0 * mr) * v_dot[k],
            0.0,
            -mr * d_bar * d_bar / 2.0 * omega_dot[k],
        ];
        let torque = [
            (tr[k] + tl[k]) / r,
            tr[k] + tl[k],
            yaw_arm * (tr[k] - tl[k]),
        ];
        (phi, y, torque)
    };
    for k in (skip + lag..n - skip).step_by(stride.max(1)) {
        let (phi, y, torque) = row(k);
        let z: Vec<[[f64; P]; 3]> = lags.iter().map(|&l| row(k - l).0).collect();
        for e in 0..3 {
            rows.phi[e].push(phi[e]);
            rows.z[e].push(z.iter().flat_map(|z| z[e]).collect());
            rows.y[e].push(y[e]);
            rows.torque[e].push(torque[e]);
        }
    }
}

/// A weighted least-squares solution of A·θ = b (A's rows already multiplied by √w).
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub theta: [f64; P],
    /// (AᵀA)⁻¹, from the singular values (never the normal equations).
    pub inv_normal: [[f64; P]; P],
    /// Singular values of A with unit-norm columns, largest first, and their right singular
    /// vectors (in the scaled columns): the weak directions of the regression.
    pub singular: Vec<(f64, [f64; P])>,
}

/// Solves the stacked, weighted system by SVD after scaling every column to unit norm (which
/// makes the singular values comparable between parameters of different units). `None` when
/// a column is zero or the scaled matrix has a singular value below `rcond` of the largest.
pub fn solve(a: &DMatrix<f64>, b: &DVector<f64>, rcond: f64) -> Option<Solution> {
    let norms: Vec<f64> = (0..P).map(|j| a.column(j).norm()).collect();
    if norms.iter().any(|n| !(n.is_finite() && *n > 0.0)) {
        return None;
    }
    let mut scaled = a.clone();
    for (j, n) in norms.iter().enumerate() {
        scaled.column_mut(j).scale_mut(1.0 / n);
    }
    let svd = scaled.svd(true, true);
    let sv = &svd.singular_values;
    let max = sv.max();
    if !(max.is_finite() && max > 0.0) || sv.min() < rcond * max {
        return None;
    }
    let x = svd.solve(b, 0.0).ok()?;
    let v_t = svd.v_t.as_ref()?;
    let mut theta = [0.0; P];
    let mut inv_normal = [[0.0; P]; P];
    for i in 0..P {
        theta[i] = x[i] / norms[i];
        for j in 0..P {
            let s: f64 = (0..P)
                .map(|k| v_t[(k, i)] * v_t[(k, j)] / (sv[k] * sv[k]))
                .sum();
            inv_normal[i][j] = s / (norms[i] * norms[j]);
        }
    }
    let mut singular: Vec<(f64, [f64; P])> = (0..P)
        .map(|k| (sv[k], std::array::from_fn(|j| v_t[(k, j)])))
        .collect();
    singular.sort_by(|a, b| b.0.total_cmp(&a.0));
    Some(Solution {
        theta,
        inv_normal,
        singular,
    })
}

/// Singular values of the columns-normalised `a`, largest first (for the diagnosis only).
pub fn singular_values(a: &DMatrix<f64>) -> Vec<f64> {
    let mut scaled = a.clone();
    for j in 0..a.ncols() {
        let n = a.column(j).norm();
        if n > 0.0 {
            scaled.column_mut(j).scale_mut(1.0 / n);
        }
    }
    let mut sv: Vec<f64> = scaled.singular_values().iter().copied().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    sv
}
