//! The compensated surface of docs/compensated-surface.md in closed loop: constant disturbances
//! leave no x_e residual where the paper's surface keeps the one (E12) predicts, and the gain
//! check's verdict still holds.

use control::compensated::equilibrium_pitch;
use control::gaincheck::{check, GainFault};
use control::{paper_defaults, ControlConfig, Model, Reference, Surface};
use sim::{simulate, Disturbance, TraceRow};

fn model() -> Model {
    Model::new(paper_defaults().robot)
}

fn with_surface(surface: Surface) -> ControlConfig {
    let mut cfg = paper_defaults();
    cfg.gains.surface = surface;
    cfg
}

/// The rows of the last `seconds` of a run.
fn tail(rows: &[TraceRow], seconds: f64) -> impl Iterator<Item = &TraceRow> {
    let t_end = rows.last().map_or(0.0, |r| r.t);
    rows.iter().filter(move |r| r.t >= t_end - seconds)
}

#[test]
fn constant_disturbances_leave_no_x_e_with_the_compensated_surface() {
    let model = model();
    let g = paper_defaults().gains;
    for d in [
        [0.3, 0.5],
        [-0.3, -0.5],
        [0.3, -0.5],
        [-0.3, 0.5],
        [0.0, 0.8],
        [-0.5, 0.0],
    ] {
        let disturbance = Disturbance::Constant([d[0], d[1], 0.1]);
        // The lean that holds d; the paper's surface settles on it too, with a speed error
        // −λ2λ3θ_eq that the velocity law (17) answers with x_e = λ2λ3θ_eq/β2 (E12).
        let theta_eq = equilibrium_pitch(&model, d[0], d[1], 0.0, 1.0).theta_star;
        let residual = g.lambda2 * g.lambda3 * theta_eq / g.beta2;

        let (rows, m) = simulate(
            &with_surface(Surface::Paper),
            Reference::paper_line(),
            disturbance,
            30.0,
        );
        assert!(!m.fell, "{d:?}: the paper's surface fell");
        for r in tail(&rows, 5.0) {
            assert!(
                (r.x_e - residual).abs() < 0.02 * residual.abs() + 1e-3,
                "{d:?}, paper: x_e = {} at {} s, (E12) predicts {residual}",
                r.x_e,
                r.t
            );
            assert!(
                (r.theta - theta_eq).abs() < 1e-3,
                "{d:?}, paper: θ = {}, θ_eq = {theta_eq}",
                r.theta
            );
        }

        let (rows, m) = simulate(
            &with_surface(Surface::Compensated),
            Reference::paper_line(),
            disturbance,
            30.0,
        );
        assert!(!m.fell, "{d:?}: the compensated surface fell");
        // y_e and δ_e still converge here, slowly, as the velocity law makes them with either
        // surface; x_e is what the surface decides.
        for r in tail(&rows, 5.0) {
            assert!(
                r.x_e.abs() < 1e-3,
                "{d:?}, compensated: x_e = {} at {} s",
                r.x_e,
                r.t
            );
        }
    }
}

#[test]
fn a_constant_disturbance_on_the_circle_leaves_no_pose_error_either() {
    let (rows, m) = simulate(
        &with_surface(Surface::Compensated),
        Reference::paper_circle(),
        Disturbance::Constant([-0.2, 0.4, -0.1]),
        40.0,
    );
    assert!(!m.fell);
    for r in tail(&rows, 5.0) {
        assert!(
            r.x_e.abs() < 1e-3 && r.y_e.abs() < 1e-3 && r.delta_e.abs() < 1e-3,
            "(x_e, y_e, δ_e) = ({}, {}, {}) at {} s",
            r.x_e,
            r.y_e,
            r.delta_e,
            r.t
        );
    }
}

#[test]
fn the_paper_cases_meet_the_x_e_goal_with_the_compensated_surface() {
    for reference in [Reference::paper_line(), Reference::paper_circle()] {
        let cfg = with_surface(Surface::Compensated);
        let (_, m) = simulate(
            &cfg,
            reference.clone(),
            Disturbance::Paper { scale: 1.0 },
            40.0,
        );
        let (_, paper) = simulate(
            &with_surface(Surface::Paper),
            reference,
            Disturbance::Paper { scale: 1.0 },
            40.0,
        );
        assert!(!m.fell);
        assert!(m.x_e_rms_last10 <= 0.02, "x_e RMS {}", m.x_e_rms_last10);
        assert!(
            m.x_e_rms_last10 < paper.x_e_rms_last10 / 4.0,
            "x_e RMS {} vs the paper's {}",
            m.x_e_rms_last10,
            paper.x_e_rms_last10
        );
        assert!(
            m.chattering_index <= paper.chattering_index,
            "chattering {} vs the paper's {}",
            m.chattering_index,
            paper.chattering_index
        );
    }
}

#[test]
fn the_gain_check_verdict_holds_for_the_compensated_surface() {
    // The check does not look at the surface: docs §6 shows the zero dynamics on σ = 0 are the
    // paper's. The robot agrees on both sides of λ3_crit = 0.172.
    let model = model();
    for (lambda3, stable) in [(0.1, false), (0.15, false), (0.2, true), (0.3, true)] {
        let mut cfg = with_surface(Surface::Compensated);
        cfg.gains.lambda3 = lambda3;
        let report = check(&model, &cfg.gains, cfg.period());
        assert_eq!(report.is_stable(), stable, "λ3 = {lambda3}: {report}");
        if !stable {
            assert!(matches!(
                report.faults.as_slice(),
                [GainFault::Lambda3BelowCritical { .. }]
            ));
        }
        let (_, m) = simulate(
            &cfg,
            Reference::paper_line(),
            Disturbance::Paper { scale: 1.0 },
            20.0,
        );
        assert_eq!(
            m.fell, !stable,
            "λ3 = {lambda3}: fell at {:?}, max |θ| {}",
            m.fell_at_s, m.max_abs_theta
        );
    }
}
