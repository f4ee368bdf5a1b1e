//! F and G of (1) against an independent derivation: the Lagrangian of body and wheels,
//! differentiated by finite differences, solved for the accelerations by Euler–Lagrange.
//!
//! Modelling assumptions shared with the paper's decoupled model: rolling without slipping,
//! a planar body pendulum on the axle, and a constant body yaw inertia Jδ.

use control::{paper_defaults, Model, PlantState, RobotParams, Torques};
use nalgebra::{Matrix3, Vector3};
use rand::{rngs::StdRng, Rng, SeedableRng};

/// Kinetic minus potential energy at generalised coordinates q = (x, θ, δ) and rates q̇.
fn lagrangian(p: &RobotParams, q: Vector3<f64>, qd: Vector3<f64>) -> f64 {
    let (theta, xd, thd, dd) = (q[1], qd[0], qd[1], qd[2]);
    // Body centre of gravity: (x + L sinθ, R + L cosθ) in the sagittal plane.
    let vbx = xd + p.l * theta.cos() * thd;
    let vbz = -p.l * theta.sin() * thd;
    let body =
        0.5 * p.mp * (vbx * vbx + vbz * vbz) + 0.5 * p.jp * thd * thd + 0.5 * p.j_delta * dd * dd;
    // Each wheel: translation at ẋ ± D̄δ̇/2 and rolling spin (ẋ ± D̄δ̇/2)/R.
    let wheels: f64 = [1.0, -1.0]
        .iter()
        .map(|side| {
            let vw = xd + side * p.d_bar * dd / 2.0;
            0.5 * p.mr * vw * vw + 0.5 * p.jr * (vw / p.r) * (vw / p.r)
        })
        .sum();
    let potential = p.mp * p.g * p.l * theta.cos();
    body + wheels - potential
}

/// Angle of each wheel relative to the body, φ = ψ − θ: what a motor torque works against.
fn relative_wheel_angles(p: &RobotParams, q: Vector3<f64>) -> [f64; 2] {
    let right = (q[0] + p.d_bar * q[2] / 2.0) / p.r - q[1];
    let left = (q[0] - p.d_bar * q[2] / 2.0) / p.r - q[1];
    [right, left]
}

const H: f64 = 1e-4;

fn unit(i: usize) -> Vector3<f64> {
    let mut e = Vector3::zeros();
    e[i] = 1.0;
    e
}

/// q̈ from M(q, q̇)·q̈ = Q + ∂L/∂q − (∂²L/∂q̇∂q)·q̇, every derivative by central differences.
fn euler_lagrange(
    p: &RobotParams,
    q: Vector3<f64>,
    qd: Vector3<f64>,
    tau: [f64; 2],
) -> Vector3<f64> {
    let l = |q, qd| lagrangian(p, q, qd);
    let mut mass = Matrix3::zeros();
    let mut mixed = Matrix3::zeros();
    let mut dl_dq = Vector3::zeros();
    for i in 0..3 {
        let ei = unit(i) * H;
        dl_dq[i] = (l(q + ei, qd) - l(q - ei, qd)) / (2.0 * H);
        for j in 0..3 {
            let ej = unit(j) * H;
            mass[(i, j)] = (l(q, qd + ei + ej) - l(q, qd + ei - ej) - l(q, qd - ei + ej)
                + l(q, qd - ei - ej))
                / (4.0 * H * H);
            mixed[(i, j)] = (l(q + ej, qd + ei) - l(q + ej, qd - ei) - l(q - ej, qd + ei)
                + l(q - ej, qd - ei))
                / (4.0 * H * H);
        }
    }
    // Generalised forces by virtual work: Q_i = Σ τ_w ∂φ_w/∂q_i.
    let mut forces = Vector3::zeros();
    for i in 0..3 {
        let ei = unit(i) * H;
        let (plus, minus) = (
            relative_wheel_angles(p, q + ei),
            relative_wheel_angles(p, q - ei),
        );
        for w in 0..2 {
            forces[i] += tau[w] * (plus[w] - minus[w]) / (2.0 * H);
        }
    }
    let rhs = forces + dl_dq - mixed * qd;
    mass.lu()
        .solve(&rhs)
        .expect("the mass matrix is positive definite")
}

fn model_accelerations(
    model: &Model,
    q: Vector3<f64>,
    qd: Vector3<f64>,
    tau: [f64; 2],
) -> Vector3<f64> {
    let u = Torques {
        c_theta: 0.5 * (tau[0] + tau[1]),
        c_delta: 0.5 * (tau[0] - tau[1]),
    };
    let a = model.dynamics(q[1], qd[1]).accelerations(u, [0.0; 3]);
    Vector3::new(a[0], a[1], a[2])
}

#[test]
fn f_and_g_match_the_lagrangian_at_random_states() {
    let params = paper_defaults().robot;
    let model = Model::new(params);
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..200 {
        let q = Vector3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.4..1.4),
            rng.random_range(-3.0..3.0),
        );
        let qd = Vector3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-6.0..6.0),
            rng.random_range(-3.0..3.0),
        );
        let tau = [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)];
        let reference = euler_lagrange(&params, q, qd, tau);
        let ours = model_accelerations(&model, q, qd, tau);
        let err = (reference - ours).norm();
        assert!(
            err <= 1e-5 * (1.0 + reference.norm()),
            "q = {q:?}, q̇ = {qd:?}, τ = {tau:?}: Lagrangian gives {reference:?}, the model {ours:?}"
        );
    }
}

#[test]
fn each_column_of_g_matches_the_lagrangian() {
    // F and G separately: u = 0 isolates F; unit torques isolate the columns of G.
    let params = paper_defaults().robot;
    let model = Model::new(params);
    let q = Vector3::new(0.3, 0.4, -0.7);
    let qd = Vector3::new(0.5, -1.5, 0.8);
    let f = euler_lagrange(&params, q, qd, [0.0, 0.0]);
    let d = model.dynamics(q[1], qd[1]);
    assert!(
        (f - Vector3::new(d.f1, d.f2, 0.0)).norm() < 1e-5 * (1.0 + f.norm()),
        "F: {f:?} vs ({}, {})",
        d.f1,
        d.f2
    );
    // Cθ = 1: both wheels 1 N·m. Cδ = 1: right +1, left −1.
    let g_theta = euler_lagrange(&params, q, qd, [1.0, 1.0]) - f;
    let g_delta = euler_lagrange(&params, q, qd, [1.0, -1.0]) - f;
    assert!(
        (g_theta - Vector3::new(d.g11, d.g21, 0.0)).norm() < 1e-5 * (1.0 + g_theta.norm()),
        "G col 1: {g_theta:?}"
    );
    assert!(
        (g_delta - Vector3::new(0.0, 0.0, d.g32)).norm() < 1e-5 * (1.0 + g_delta.norm()),
        "G col 2: {g_delta:?}"
    );
    assert!(d.g21 < 0.0, "a forward torque must pitch the body backward");
}

#[test]
fn unforced_plant_conserves_energy_under_rk4() {
    // Tolerance: RK4's global error at h = 0.25 ms over 5 s of a fall and swing is far below
    // 1e-7 of the energy scale; a wrong f1/f2 (e.g. the printed θ̇ in f1) drifts by percent.
    let model = Model::new(paper_defaults().robot);
    let mut s = PlantState {
        v: 0.3,
        theta: 0.3,
        theta_dot: -0.5,
        omega: 0.4,
        ..Default::default()
    };
    let e0 = model.energy(&s);
    let scale = model.params.mp * model.params.g * model.params.l;
    let h = 2.5e-4;
    let mut worst: f64 = 0.0;
    for k in 0..20_000 {
        s = model.rk4_step(&s, k as f64 * h, h, Torques::default(), |_| [0.0; 3]);
        worst = worst.max((model.energy(&s) - e0).abs());
    }
    assert!(
        s.theta.abs() > 1.0,
        "the unforced robot must fall: θ = {}",
        s.theta
    );
    assert!(
        worst / scale < 1e-7,
        "energy drift {worst} J, relative {}",
        worst / scale
    );
}
