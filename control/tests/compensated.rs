//! The compensated surface of docs/compensated-surface.md: θ* is the plant's equilibrium pitch
//! and the modified χ gives the sliding dynamics (E10). The closed-loop runs (no x_e residual
//! under constant disturbances, the gain check's verdict) are in sim/tests/compensated_runs.rs.

use control::compensated::{equilibrium_pitch, EquilibriumEquation, ThetaStarFilter};
use control::gaincheck::check;
use control::model::Dynamics;
use control::smc::{
    c_theta_compensated, chi_compensated, shaped_speed_error, sigma_compensated, switch,
};
use control::{paper_defaults, Model, PlantState, Surface, Torques};
use rand::{rngs::StdRng, Rng, SeedableRng};

fn model() -> Model {
    Model::new(paper_defaults().robot)
}

/// The torque that makes θ̈ = 0 at (θ, θ̇ = 0) against d2: Cθ = −(f2 + d2)/g21.
fn holding_torque(dyn_: &Dynamics, d2: f64) -> Torques {
    Torques {
        c_theta: -(dyn_.f2 + d2) / dyn_.g21,
        c_delta: 0.0,
    }
}

#[test]
fn theta_star_is_the_plants_equilibrium_pitch() {
    let model = model();
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..500 {
        let (d1, d2, a) = (
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.0..3.0),
            rng.random_range(-1.0..1.0),
        );
        let eq = equilibrium_pitch(&model, d1, d2, a, 1.0);
        assert!(!eq.saturated, "d = ({d1}, {d2}), a = {a}: {eq:?}");
        let theta = eq.theta_star;
        // With the one torque that holds the pitch, the chassis accelerates at exactly a.
        let dyn_ = model.dynamics(theta, 0.0);
        let u = holding_torque(&dyn_, d2);
        let start = PlantState {
            v: 0.3,
            theta,
            ..Default::default()
        };
        let rates = model.derivative(&start, u, [d1, d2, 0.0]);
        assert!(
            (rates[1] - a).abs() < 1e-9 && rates[3].abs() < 1e-9,
            "d = ({d1}, {d2}), a = {a}, θ* = {theta}: v̇ = {}, θ̈ = {}",
            rates[1],
            rates[3]
        );
        // Integrated with that torque held, the plant stays at θ* for 0.2 s (the equilibrium is
        // unstable, so any error in θ* would grow like e^{6t}).
        let mut s = start;
        for k in 0..200 {
            s = model.rk4_step(&s, k as f64 * 1e-3, 1e-3, u, |_| [d1, d2, 0.0]);
        }
        assert!((s.theta - theta).abs() < 1e-9, "θ drifted to {}", s.theta);
        assert!((s.v - (0.3 + 0.2 * a)).abs() < 1e-9, "v = {}", s.v);
    }
}

#[test]
fn theta_star_sensitivities_match_finite_differences() {
    let model = model();
    let mut rng = StdRng::seed_from_u64(5);
    let eps = 1e-6;
    for _ in 0..200 {
        let q = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.0..1.0),
        ];
        let eq = equilibrium_pitch(&model, q[0], q[1], q[2], 1.0);
        for i in 0..3 {
            let (mut up, mut down) = (q, q);
            up[i] += eps;
            down[i] -= eps;
            let numeric = (equilibrium_pitch(&model, up[0], up[1], up[2], 1.0).theta_star
                - equilibrium_pitch(&model, down[0], down[1], down[2], 1.0).theta_star)
                / (2.0 * eps);
            assert!(
                (eq.sensitivity[i] - numeric).abs() < 1e-7,
                "∂θ*/∂q{i} = {} analytically, {numeric} numerically",
                eq.sensitivity[i]
            );
        }
    }
}

#[test]
fn theta_star_is_upright_without_disturbance_and_held_at_the_bound_beyond_it() {
    let model = model();
    assert_eq!(
        equilibrium_pitch(&model, 0.0, 0.0, 0.0, 0.25).theta_star,
        0.0
    );
    // A forward push (d1 > 0) is held by leaning backward, a backward pitch push by leaning
    // forward.
    assert!(equilibrium_pitch(&model, 0.5, 0.0, 0.0, 0.25).theta_star < 0.0);
    assert!(equilibrium_pitch(&model, 0.0, -0.5, 0.0, 0.25).theta_star > 0.0);
    // Within the bound for the paper's disturbance amplitudes, well beyond it for a 5 m/s² push.
    let eq = equilibrium_pitch(&model, 5.0, 0.0, 0.0, 0.25);
    assert!(eq.saturated && eq.theta_star == -0.25 && eq.rate(1.0, 1.0, 1.0) == 0.0);
    // No lean at all holds a pitch push of 100 rad/s² (more than gravity's largest moment): W has
    // no root, and θ* leans as far as allowed against the push.
    let w = EquilibriumEquation::new(&model, 0.0, 100.0, 0.0);
    assert!(w.gamma.abs() > w.alpha.hypot(w.beta));
    let eq = equilibrium_pitch(&model, 0.0, 100.0, 0.0, 0.25);
    assert!(eq.saturated && eq.theta_star == -0.25);
    let eq = equilibrium_pitch(&model, 0.0, -100.0, 0.0, 0.25);
    assert!(eq.saturated && eq.theta_star == 0.25);
    let eq = equilibrium_pitch(&model, f64::NAN, 0.0, 0.0, 0.25);
    assert!(eq.saturated && eq.theta_star == 0.0);
}

#[test]
fn w_is_the_equilibrium_bracket_times_r_b_over_2() {
    // (E3): g21(f1 + d1 − a) − g11(f2 + d2) at θ̇ = 0 equals 2W(θ)/(R·B(θ)).
    let model = model();
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..200 {
        let (theta, d1, d2, a) = (
            rng.random_range(-1.2..1.2),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
        );
        let dyn_ = model.dynamics(theta, 0.0);
        let bracket = dyn_.g21 * (dyn_.f1 + d1 - a) - dyn_.g11 * (dyn_.f2 + d2);
        let w = EquilibriumEquation::new(&model, d1, d2, a).w(theta);
        let expected = 2.0 * w / (model.params.r * model.b(theta));
        assert!(
            (bracket - expected).abs() < 1e-9 * (1.0 + bracket.abs()),
            "{bracket} vs {expected}"
        );
    }
}

#[test]
fn modified_chi_gives_the_sliding_dynamics_e10() {
    let cfg = paper_defaults();
    let g = cfg.gains;
    let model = Model::new(cfg.robot);
    let mut rng = StdRng::seed_from_u64(13);
    let mut shaped = 0;
    for _ in 0..1000 {
        let (v, theta, theta_dot) = (
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.8..0.8),
            rng.random_range(-3.0..3.0),
        );
        let (v_c, vc_dot) = (rng.random_range(-1.0..1.0), rng.random_range(-2.0..2.0));
        let d = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            0.0,
        ];
        let d_hat = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            0.0,
        ];
        // θ* with its true rate; q, the θ̇* the controller puts in σ, with its true rate; and the
        // feed-forwards the controller supplies (q itself, and a θ̈*, zero half the time).
        let theta_star = rng.random_range(-0.25..0.25);
        let theta_star_dot = rng.random_range(-1.0..1.0);
        let q = rng.random_range(-1.0..1.0);
        let q_dot = rng.random_range(-2.0..2.0);
        let theta_star_ddot_ff = if rng.random_bool(0.5) {
            rng.random_range(-2.0..2.0)
        } else {
            0.0
        };

        let dyn_ = model.dynamics(theta, theta_dot);
        let (speed, w) = shaped_speed_error(v, v_c, g.catch_up_lean_max_rad, g.lambda2, g.lambda3);
        shaped += usize::from(w < 0.5);
        let sig = sigma_compensated(speed, theta, theta_dot, theta_star, q, g.lambda2, g.lambda3);
        let chi = chi_compensated(
            &dyn_,
            w,
            vc_dot,
            theta_dot,
            [q, theta_star_ddot_ff],
            g.lambda2,
            g.lambda3,
        );
        let sw = switch(g.switching, sig, g.boundary_layer);
        let c = c_theta_compensated(&dyn_, w, sig, sw, chi, d_hat, &g);
        let [v_dot, theta_ddot, _] = dyn_.accelerations(
            Torques {
                c_theta: c,
                c_delta: 0.0,
            },
            d,
        );
        // σ̇ = w(v̇ − v̇_c) + λ3(θ̈ − q̇ + λ2(θ̇ − θ̇*)).
        let sigma_dot = w * (v_dot - vc_dot)
            + g.lambda3 * (theta_ddot - q_dot + g.lambda2 * (theta_dot - theta_star_dot));
        // (E10): −k1σ − k2 sw(σ) + w·d̃1 + λ3d̃2 − λ2λ3(θ̇* − q) − λ3(q̇ − θ̈*_ff).
        let expected =
            -g.k1 * sig - g.k2 * sw + w * (d[0] - d_hat[0]) + g.lambda3 * (d[1] - d_hat[1])
                - g.lambda2 * g.lambda3 * (theta_star_dot - q)
                - g.lambda3 * (q_dot - theta_star_ddot_ff);
        assert!(
            (sigma_dot - expected).abs() < 1e-9,
            "residual {}",
            sigma_dot - expected
        );
    }
    // The draws reached the saturated part of the speed term, not only its linear middle.
    assert!(shaped > 100, "{shaped} of 1000 draws had w < 0.5");
}

#[test]
fn the_speed_term_is_the_speed_error_near_zero_and_bounded_by_the_catch_up_lean() {
    let g = paper_defaults().gains;
    let e_max = g.lambda2 * g.lambda3 * g.catch_up_lean_max_rad;
    let term = |e: f64| shaped_speed_error(e, 0.0, g.catch_up_lean_max_rad, g.lambda2, g.lambda3);
    for e in [-0.01, -1e-3, 1e-4, 0.01] {
        let (s, w) = term(e);
        assert!(
            (s - e).abs() < 1e-3 * e.abs() && (w - 1.0).abs() < 1e-3,
            "{e}: {s}, {w}"
        );
    }
    for e in [-100.0, -2.0, -0.5, 0.3, 1.0, 50.0] {
        let (s, w) = term(e);
        assert!(s.abs() <= e_max && s.signum() == e.signum(), "{e}: {s}");
        // w is the slope d(term)/d(ẋ − v_c), which (E9) and (E10) rely on.
        let h = 1e-6;
        let slope = (term(e + h).0 - term(e - h).0) / (2.0 * h);
        assert!((w - slope).abs() < 1e-6, "{e}: w = {w}, slope {slope}");
    }
    // On σ = 0 with θ = θ*, θ̇ = θ̇*, the lean left to the speed error is within the bound.
    let lean = term(-10.0).0 / (g.lambda2 * g.lambda3);
    assert!(lean.abs() <= g.catch_up_lean_max_rad && lean.abs() > 0.99 * g.catch_up_lean_max_rad);
}

#[test]
fn the_torque_denominator_keeps_its_sign_at_any_slope_when_lambda3_passes_the_check() {
    // (E10) divides by w·g11 + λ3g21, w ∈ (0, 1] the slope of the speed term. With g21 < 0 < g11
    // it is never closer to zero than g11 + λ3g21, which stays negative wherever λ3 exceeds
    // λ3_crit(θ). The gain check asks that up to the largest lean the surface asks for, so the
    // smallest λ3 it accepts must keep the sign over that whole range.
    let mut cfg = paper_defaults();
    cfg.gains.surface = Surface::Compensated;
    let model = Model::new(cfg.robot);
    let lean = cfg.gains.theta_star_max_rad + cfg.gains.catch_up_lean_max_rad;
    let d = model.dynamics(lean, 0.0);
    let just_accepted = -d.g11 / d.g21 + 1e-4;
    for (lambda3, accepted) in [(just_accepted, true), (just_accepted - 2e-4, false)] {
        cfg.gains.lambda3 = lambda3;
        let report = check(&model, &cfg.gains, cfg.period());
        assert_eq!(report.is_stable(), accepted, "λ3 = {lambda3}: {report}");
    }
    for lambda3 in [just_accepted, paper_defaults().gains.lambda3] {
        for i in 0..=200 {
            let theta = -lean + 2.0 * lean * i as f64 / 200.0;
            let d = model.dynamics(theta, 0.0);
            assert!(d.g21 < 0.0 && d.g11 > 0.0, "θ = {theta}: {d:?}");
            let paper = d.g11 + lambda3 * d.g21;
            for w in [1e-9, 0.01, 0.3, 0.7, 1.0] {
                let shaped = w * d.g11 + lambda3 * d.g21;
                assert!(
                    shaped <= paper && paper < 0.0,
                    "λ3 = {lambda3}, θ = {theta}, w = {w}: {shaped} vs {paper}"
                );
            }
        }
    }
}

#[test]
fn the_theta_star_filter_is_transparent_to_a_smooth_theta_star_with_known_rates() {
    // With the rates fed forward, (E13)'s input is θ* + 2θ̇*/ω_f + θ̈*/ω_f² and the filter
    // ω_f²/(s + ω_f)² gives back θ* itself: no lag, only the Euler step's error.
    let (h, w) = (1e-3, 10.0);
    let mut f = ThetaStarFilter::new(w);
    let theta = |t: f64| {
        [
            0.04 * (0.6 * t).sin() + 0.016 * (0.8 * t).cos(),
            0.024 * (0.6 * t).cos() - 0.0128 * (0.8 * t).sin(),
            -0.0144 * (0.6 * t).sin() - 0.01024 * (0.8 * t).cos(),
        ]
    };
    let (mut worst, mut lagging) = (0.0f64, ThetaStarFilter::new(w));
    let mut worst_without = 0.0f64;
    for k in 0..20_000 {
        let t = k as f64 * h;
        let target = theta(t);
        let [r, r_dot, _] = f.step(target, 0.25, h);
        let [plain, ..] = lagging.step([target[0], 0.0, 0.0], 0.25, h);
        if t > 2.0 {
            worst = worst
                .max((r - target[0]).abs())
                .max((r_dot - target[1]).abs());
            worst_without = worst_without.max((plain - target[0]).abs());
        }
    }
    assert!(worst < 1e-4, "filtered θ* off by {worst}");
    // Without the rates the same filter lags by 2ω/ω_f rad of phase: millirad of error.
    assert!(worst_without > 5e-3, "{worst_without}");
}

#[test]
fn the_theta_star_filter_answers_a_jump_smoothly_within_the_bound() {
    let (h, w) = (1e-3, 10.0);
    let mut f = ThetaStarFilter::new(w);
    let mut rows = Vec::new();
    for k in 0..3_000 {
        // θ* jumps to 0.1 (D̂ jumped), then asks for 1 rad, beyond the bound of 0.25.
        let target = if k < 1_500 { 0.1 } else { 1.0 };
        let out = f.step([target, 0.0, 0.0], 0.25, h);
        rows.push(out);
    }
    for (k, [r, r_dot, r_ddot]) in rows.iter().copied().enumerate() {
        // Critically damped: no overshoot of either target, rates no larger than a step's
        // A·ω_f/e and A·ω_f².
        let (a, cap) = if k < 1_500 { (0.1, 0.1) } else { (0.15, 0.25) };
        assert!((0.0..=cap + 1e-12).contains(&r), "k = {k}: θ_r = {r}");
        assert!(
            r_dot.abs() <= a * w / std::f64::consts::E + 1e-3,
            "k = {k}: {r_dot}"
        );
        assert!(r_ddot.abs() <= a * w * w + 1e-9, "k = {k}: {r_ddot}");
        // Its rates are its own: θ̇_r is the central difference of θ_r to O(h).
        if k > 0 && k + 1 < rows.len() {
            let central = (rows[k + 1][0] - rows[k - 1][0]) / (2.0 * h);
            assert!((central - r_dot).abs() < 2.0 * h * a * w * w, "k = {k}");
        }
    }
    assert!((rows[1_499][0] - 0.1).abs() < 1e-4 && (rows[2_999][0] - 0.25).abs() < 1e-4);

    // The lead goes through the bound too: a θ* near the bound whose rates push past it.
    let mut f = ThetaStarFilter::new(w);
    for _ in 0..3_000 {
        let [r, ..] = f.step([0.24, 0.5, 5.0], 0.25, h);
        assert!(r <= 0.25 + 1e-12, "θ_r = {r}");
    }
    assert!((f.step([0.24, 0.5, 5.0], 0.25, h)[0] - 0.25).abs() < 1e-4);
}
