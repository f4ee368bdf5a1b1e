//! Checks of the paper's claims that need its misprinted forms (χ and the sign of g21 as
//! printed), in the offline simulator.

use rand::{rngs::StdRng, Rng, SeedableRng};

use control::gaincheck::{check, GainFault};
use control::smc::{c_theta, chi, chi_printed, sigma, switch};
use control::{paper_defaults, ControlConfig, Controller, Model, Reference, Torques};
use sim::{Disturbance, Metrics, OfflineSim};

/// σ̇ computed from the plant with the true disturbance, minus what (35) says it is.
fn sigma_dot_residual(printed: bool, rng: &mut StdRng) -> (f64, f64) {
    let cfg = paper_defaults();
    let g = cfg.gains;
    let model = Model::new(cfg.robot);
    let (v, theta, theta_dot) = (
        rng.random_range(-1.0..1.0),
        rng.random_range(-0.8..0.8),
        rng.random_range(-3.0..3.0),
    );
    let (v_c, vc_dot) = (rng.random_range(-1.0..1.0), rng.random_range(-2.0..2.0));
    let d: [f64; 3] = [
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        0.0,
    ];
    let d_hat: [f64; 3] = [
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        0.0,
    ];

    let dyn_ = model.dynamics(theta, theta_dot);
    let sig = sigma(v, v_c, theta, theta_dot, g.lambda2, g.lambda3);
    let chi = if printed {
        chi_printed(&dyn_, vc_dot, theta_dot, g.lambda2, g.lambda3)
    } else {
        chi(&dyn_, vc_dot, theta_dot, g.lambda2, g.lambda3)
    };
    let sw = switch(g.switching, sig, g.boundary_layer);
    let c = c_theta(&dyn_, sig, sw, chi, d_hat, &g);
    let [v_dot, theta_ddot, _] = dyn_.accelerations(
        Torques {
            c_theta: c,
            c_delta: 0.0,
        },
        d,
    );
    // (32): σ̇ = v̇ − v̇_c + λ3(θ̈ + λ2θ̇).
    let sigma_dot = v_dot - vc_dot + g.lambda3 * (theta_ddot + g.lambda2 * theta_dot);
    // (35): σ̇ = −k1σ − k2 sign(σ) + d̃1 + λ3 d̃2.
    let expected = -g.k1 * sig - g.k2 * sw + (d[0] - d_hat[0]) + g.lambda3 * (d[1] - d_hat[1]);
    (sigma_dot - expected, theta_dot)
}

#[test]
fn corrected_chi_gives_the_sliding_dynamics_35() {
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..1000 {
        let (residual, _) = sigma_dot_residual(false, &mut rng);
        assert!(residual.abs() < 1e-9, "residual {residual}");
    }
}

#[test]
fn printed_chi_breaks_the_sliding_dynamics() {
    let cfg = paper_defaults();
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..1000 {
        let (residual, theta_dot) = sigma_dot_residual(true, &mut rng);
        // The printed sign leaves 2·λ2·λ3·θ̇ in σ̇.
        let leftover = 2.0 * cfg.gains.lambda2 * cfg.gains.lambda3 * theta_dot;
        assert!(
            (residual - leftover).abs() < 1e-9,
            "residual {residual}, expected {leftover}"
        );
    }
}

fn run(
    cfg: &ControlConfig,
    plant: Model,
    controller_model: Model,
    reference: Reference,
    seconds: f64,
) -> Metrics {
    let controller = Controller::new(controller_model, cfg.gains, cfg.limits, cfg.period());
    let mut sim = OfflineSim::new(
        plant,
        controller,
        reference,
        Disturbance::Paper { scale: 1.0 },
        cfg.limits.tilt_rad,
    );
    let mut rows = Vec::new();
    sim.run(seconds, |r| rows.push(*r));
    Metrics::from_rows(&rows, sim.fell_at())
}

#[test]
fn gain_check_rejects_lambda3_0_1_and_the_robot_does_fall_with_it() {
    let mut cfg = paper_defaults();
    let model = Model::new(cfg.robot);
    let report = check(&model, &cfg.gains, cfg.period());
    assert!(report.is_stable(), "the paper's gains pass: {report}");
    assert!(
        (report.lambda3_crit - 0.172).abs() < 0.001,
        "λ3_crit = {}",
        report.lambda3_crit
    );

    cfg.gains.lambda3 = 0.1;
    let report = check(&model, &cfg.gains, cfg.period());
    assert!(
        matches!(
            report.faults.as_slice(),
            [GainFault::Lambda3BelowCritical { .. }]
        ),
        "{:?}",
        report.faults
    );
    let m = run(&cfg, model, model, Reference::paper_line(), 20.0);
    assert!(
        m.fell,
        "λ3 = 0.1 should fall, max |θ| = {}",
        m.max_abs_theta
    );

    // Just above the critical value the same run balances: the check is right, not just strict.
    cfg.gains.lambda3 = 0.3;
    assert!(check(&model, &cfg.gains, cfg.period()).is_stable());
    let m = run(&cfg, model, model, Reference::paper_line(), 20.0);
    assert!(
        !m.fell,
        "λ3 = 0.3 should balance, fell at {:?}",
        m.fell_at_s
    );
}

#[test]
fn printed_g21_sign_makes_the_paper_gains_fall() {
    let cfg = paper_defaults();
    let model = Model::new(cfg.robot);
    // The paper's model as printed, used for both the plant and the controller: fell within 2 s.
    let printed = model.with_printed_g21();
    let m = run(&cfg, printed, printed, Reference::paper_line(), 10.0);
    let fell_at = m.fell_at_s.expect("the printed model must fall");
    assert!(fell_at < 2.0, "fell at {fell_at} s");
    // A controller built on the printed model cannot balance the real robot either.
    let m = run(&cfg, model, printed, Reference::paper_line(), 10.0);
    assert!(
        m.fell,
        "controller with printed g21 on the true plant balanced"
    );
}
