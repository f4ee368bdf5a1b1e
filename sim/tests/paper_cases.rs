//! Both reference cases of the paper's §IV with the shipped defaults, against the figures of an
//! independent simulation (docs/control.md, "The reference figures"): max |θ| ≈ 0.11 / 0.12 rad; case 1 y_e, δ_e below 1 mm /
//! 1 mrad; case 2 y_e ≈ 0.024 m, δ_e ≈ 0.013 rad; x_e RMS ≈ 0.10 m in both. The bands are ±15 %.

use control::{paper_defaults, Reference};
use sim::{simulate, Disturbance, Metrics};

fn run(reference: Reference) -> Metrics {
    let (rows, metrics) = simulate(
        &paper_defaults(),
        reference,
        Disturbance::Paper { scale: 1.0 },
        40.0,
    );
    assert_eq!(rows.len(), 40_000);
    metrics
}

fn near(name: &str, got: f64, expected: f64) {
    assert!(
        (got - expected).abs() <= 0.15 * expected,
        "{name} = {got}, expected ≈ {expected}"
    );
}

#[test]
fn case_1_line_balances_and_tracks() {
    let m = run(Reference::paper_line());
    assert!(!m.fell);
    near("max |θ|", m.max_abs_theta, 0.11);
    near("x_e RMS", m.x_e_rms_last10, 0.10);
    assert!(m.y_e_rms_last10 < 1e-3, "y_e RMS {}", m.y_e_rms_last10);
    assert!(
        m.delta_e_rms_last10 < 1e-3,
        "δ_e RMS {}",
        m.delta_e_rms_last10
    );
}

#[test]
fn case_2_circle_balances_and_tracks() {
    let m = run(Reference::paper_circle());
    assert!(!m.fell);
    near("max |θ|", m.max_abs_theta, 0.12);
    near("x_e RMS", m.x_e_rms_last10, 0.10);
    near("y_e RMS", m.y_e_rms_last10, 0.024);
    near("δ_e RMS", m.delta_e_rms_last10, 0.013);
    // The observer's steady error on d2 (L1 = 5, L2 = 5, d2 = −0.5 cos 0.8t) is
    // 0.5·0.8²/|5 − 0.8² + 5·0.8j| ≈ 0.054; on d1 and d3 it is ≈ 0.007 and 0.005.
    near("max |d̃2|", m.d_err_max_last10[1], 0.054);
}

#[test]
fn a_robot_that_falls_ends_the_run_without_nans() {
    let mut cfg = paper_defaults();
    cfg.gains.lambda3 = 0.1;
    let (rows, m) = simulate(
        &cfg,
        Reference::paper_circle(),
        Disturbance::Paper { scale: 1.0 },
        40.0,
    );
    assert!(m.fell && m.fell_at_s.is_some_and(|t| t < 40.0));
    assert!(rows.len() < 40_000);
    assert!(rows
        .iter()
        .all(|r| r.theta.is_finite() && r.c_theta.is_finite()));
    assert!(
        m.max_abs_theta <= 1.6,
        "last recorded |θ| {}",
        m.max_abs_theta
    );
}
