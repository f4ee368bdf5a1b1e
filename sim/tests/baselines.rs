//! The baselines the study compares the paper's scheme with: each balances and tracks both paper
//! cases on the shared velocity law (17), and each depends on what it is built from.

use control::{paper_defaults, Controller, Model, Reference, TrackingLaw};
use sim::baselines::{Lqr, LqrWeights, Pid, PidGains};
use sim::{run_to_end, Disturbance, Metrics, OfflineSim};

fn run<C: TrackingLaw>(law: C, reference: Reference, scale: f64) -> Metrics {
    let cfg = paper_defaults();
    let sim = OfflineSim::new(
        Model::new(cfg.robot),
        law,
        reference,
        Disturbance::Paper { scale },
        cfg.limits.tilt_rad,
    );
    run_to_end(sim, 40.0).1
}

fn lqr(model: &Model) -> Lqr {
    let cfg = paper_defaults();
    Lqr::new(
        model,
        cfg.gains,
        cfg.limits,
        cfg.period(),
        &LqrWeights::default(),
    )
    .unwrap()
}

fn pid() -> Pid {
    let cfg = paper_defaults();
    Pid::new(cfg.gains, PidGains::default(), cfg.limits, cfg.period())
}

fn assert_tracks(name: &str, m: &Metrics) {
    assert!(!m.fell, "{name} fell at {:?}", m.fell_at_s);
    assert!(
        m.max_abs_theta < 0.35,
        "{name}: max |θ| {}",
        m.max_abs_theta
    );
    // Bounds about twice the paper scheme's residuals (x_e 0.10 m, y_e 0.024 m, δ_e 0.013 rad in
    // case 2): a working tracker, not a tuned figure.
    assert!(
        m.x_e_rms_last10 < 0.2,
        "{name}: x_e RMS {}",
        m.x_e_rms_last10
    );
    assert!(
        m.y_e_rms_last10 < 0.05,
        "{name}: y_e RMS {}",
        m.y_e_rms_last10
    );
    assert!(
        m.delta_e_rms_last10 < 0.05,
        "{name}: δ_e RMS {}",
        m.delta_e_rms_last10
    );
}

#[test]
fn lqr_and_pid_balance_and_track_both_paper_cases() {
    let model = Model::new(paper_defaults().robot);
    for (case, reference) in [
        ("line", Reference::paper_line()),
        ("circle", Reference::paper_circle()),
    ] {
        assert_tracks(
            &format!("LQR {case}"),
            &run(lqr(&model), reference.clone(), 1.0),
        );
        assert_tracks(&format!("PID {case}"), &run(pid(), reference, 1.0));
    }
}

#[test]
fn without_their_feedback_the_baselines_fall() {
    // A zero pitch gain leaves the inverted pendulum open loop: the runs above balance because
    // of the designed loops, not because the plant is benign.
    let cfg = paper_defaults();
    let lazy = PidGains {
        kp_theta: 0.5,
        ..PidGains::default()
    };
    let m = run(
        Pid::new(cfg.gains, lazy, cfg.limits, cfg.period()),
        Reference::paper_line(),
        1.0,
    );
    assert!(m.fell, "kp_θ = 0.5 < a2/|g21| must fall");
}

#[test]
fn the_lqr_is_designed_on_the_model_it_is_given() {
    let cfg = paper_defaults();
    let nominal = lqr(&Model::new(cfg.robot));
    let mut heavier = cfg.robot;
    heavier.mp *= 1.2;
    let other = lqr(&Model::new(heavier));
    let (a, b) = (nominal.pitch_gain(), other.pitch_gain());
    // A heavier body falls harder: the LQR leans on θ more.
    assert!(b[1].abs() > 1.005 * a[1].abs(), "{a:?} vs {b:?}");
}

#[test]
fn the_sliding_mode_law_without_the_observer_estimates_nothing_and_tracks_worse() {
    let cfg = paper_defaults();
    let with = run(
        Controller::from_config(&cfg),
        Reference::paper_circle(),
        3.0,
    );
    let without = run(
        Controller::from_config(&cfg).with_observer(false),
        Reference::paper_circle(),
        3.0,
    );
    assert!(!with.fell && !without.fell);
    // D̂ = 0: the "estimate error" is the disturbance itself (d2 = −1.5 cos 0.8t at ×3).
    assert!(
        without.d_err_max_last10[1] > 1.4,
        "{:?}",
        without.d_err_max_last10
    );
    assert!(
        with.d_err_max_last10[1] < 0.3,
        "{:?}",
        with.d_err_max_last10
    );
    // At ×3, d1 + λ3·d2 peaks above k2 = 1: the switching gain alone no longer dominates it.
    assert!(
        without.y_e_rms_last10 > 1.05 * with.y_e_rms_last10,
        "y_e RMS {} without, {} with",
        without.y_e_rms_last10,
        with.y_e_rms_last10
    );
}
