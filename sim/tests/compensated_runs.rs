//! The compensated surface of docs/compensated-surface.md in closed loop: constant disturbances
//! leave no x_e residual where the paper's surface keeps the one (E12) predicts, and the gain
//! check's verdict still holds.

use control::compensated::equilibrium_pitch;
use control::gaincheck::{check, GainFault};
use control::{paper_defaults, ControlConfig, Controller, Model, Reference, Surface};
use sim::{run_to_end, simulate, Disturbance, Metrics, OfflineSim, SensorNoise, Sensors, TraceRow};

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

/// A run of 40 s under the paper's disturbance times `scale`, with the study's sensor noise when
/// `noisy`.
fn paper_case(surface: Surface, reference: Reference, scale: f64, noisy: bool) -> Metrics {
    let cfg = with_surface(surface);
    let sim = OfflineSim::new(
        Model::new(cfg.robot),
        Controller::from_config(&cfg),
        reference,
        Disturbance::Paper { scale },
        cfg.limits.tilt_rad,
    )
    .with_sensors(Sensors::new(noisy.then_some(SensorNoise::TYPICAL), 0).unwrap());
    run_to_end(sim, 40.0).1
}

#[test]
fn the_paper_cases_meet_the_goals_with_the_compensated_surface() {
    // docs/compensated-surface.md §8: x_e RMS within 5 mm, y_e and δ_e no worse than the paper
    // surface's, a pitch peak no higher than the paper surface's with the disturbance of either
    // sign, no more torque, and no more chattering with the study's sensor noise.
    for reference in [Reference::paper_line(), Reference::paper_circle()] {
        let m = paper_case(Surface::Compensated, reference.clone(), 1.0, false);
        let paper = paper_case(Surface::Paper, reference.clone(), 1.0, false);
        assert!(!m.fell);
        assert!(m.x_e_rms_last10 <= 0.005, "x_e RMS {}", m.x_e_rms_last10);
        assert!(
            m.y_e_rms_last10 <= paper.y_e_rms_last10,
            "y_e RMS {}",
            m.y_e_rms_last10
        );
        assert!(
            m.delta_e_rms_last10 <= paper.delta_e_rms_last10,
            "δ_e RMS {}",
            m.delta_e_rms_last10
        );
        assert!(
            m.tau_wheel_max <= paper.tau_wheel_max,
            "peak |τ| {} vs the paper's {}",
            m.tau_wheel_max,
            paper.tau_wheel_max
        );
        for scale in [1.0, -1.0] {
            let m = paper_case(Surface::Compensated, reference.clone(), scale, false);
            let paper = paper_case(Surface::Paper, reference.clone(), scale, false);
            assert!(
                m.max_abs_theta <= paper.max_abs_theta,
                "disturbance × {scale}: max |θ| {} vs the paper's {}",
                m.max_abs_theta,
                paper.max_abs_theta
            );
        }
        let m = paper_case(Surface::Compensated, reference.clone(), 1.0, true);
        let paper = paper_case(Surface::Paper, reference, 1.0, true);
        assert!(
            m.chattering_index <= paper.chattering_index,
            "with noise: chattering {} vs the paper's {}",
            m.chattering_index,
            paper.chattering_index
        );
    }
}

#[test]
fn the_gain_check_verdict_holds_for_the_compensated_surface() {
    // The check does not look at the surface: docs §7 shows the zero dynamics on σ = 0 are the
    // paper's, with λ3/w for λ3. The robot agrees on both sides of λ3_crit = 0.172: below it the
    // equilibrium is unstable, and the oscillation grows until the robot falls or its speed
    // error saturates the speed term (then it swings on, far off the track).
    let model = model();
    for (lambda3, stable) in [(0.1, false), (0.15, false), (0.2, true), (0.3, true)] {
        let mut cfg = with_surface(Surface::Compensated);
        cfg.gains.lambda3 = lambda3;
        let report = check(&model, &cfg.gains, cfg.period());
        assert_eq!(report.is_stable(), stable, "λ3 = {lambda3}: {report}");
        if !stable {
            // Below λ3_crit upright, and so below it at the surface's largest lean too.
            assert!(matches!(
                report.faults.as_slice(),
                [
                    GainFault::Lambda3BelowCritical { .. },
                    GainFault::Lambda3BelowCriticalAtLean { .. }
                ]
            ));
        }
        let (_, m) = simulate(
            &cfg,
            Reference::paper_line(),
            Disturbance::Paper { scale: 1.0 },
            60.0,
        );
        let tracks = !m.fell && m.x_e_rms_last10 < 0.005;
        assert_eq!(
            tracks, stable,
            "λ3 = {lambda3}: fell at {:?}, max |θ| {}, x_e RMS {}",
            m.fell_at_s, m.max_abs_theta, m.x_e_rms_last10
        );
        if !stable {
            assert!(m.fell || m.x_e_rms_last10 > 0.01, "λ3 = {lambda3}: {m:?}");
        }
    }
}

/// A controller that remembers the largest |σ| from `after_s` on.
struct Watched {
    inner: Controller,
    t: f64,
    after_s: f64,
    max_sigma: std::rc::Rc<std::cell::Cell<f64>>,
}

impl control::TrackingLaw for Watched {
    fn step(&mut self, m: &control::Measurement, r: &control::RefSample) -> control::ControlOutput {
        let out = self.inner.step(m, r);
        if self.t >= self.after_s {
            self.max_sigma
                .set(self.max_sigma.get().max(out.sigma.abs()));
        }
        self.t += self.inner.period();
        out
    }

    fn period(&self) -> f64 {
        self.inner.period()
    }

    fn reset(&mut self) {
        self.inner.reset()
    }
}

#[test]
fn after_a_disturbance_step_sigma_stays_on_zero_and_x_e_recovers() {
    // docs/compensated-surface.md §5, §8: D = (0.5, 0.5, 0) from 20 s on the line. The filter's
    // rates are its own, so σ̇ carries only the observer's error and σ stays where the paper
    // surface's does (without the filter, the estimated rates put 0.47 into σ).
    let step = Disturbance::Step {
        at_s: 20.0,
        d: [0.5, 0.5, 0.0],
    };
    let mut after = Vec::new();
    for surface in [Surface::Paper, Surface::Compensated] {
        let cfg = with_surface(surface);
        let max_sigma = std::rc::Rc::new(std::cell::Cell::new(0.0));
        let law = Watched {
            inner: Controller::from_config(&cfg),
            t: 0.0,
            after_s: 20.0,
            max_sigma: max_sigma.clone(),
        };
        let sim = OfflineSim::new(
            Model::new(cfg.robot),
            law,
            Reference::paper_line(),
            step,
            cfg.limits.tilt_rad,
        );
        let (rows, m) = run_to_end(sim, 40.0);
        assert!(!m.fell, "{surface:?} fell");
        let max_x_e = tail(&rows, 20.0).map(|r| r.x_e.abs()).fold(0.0, f64::max);
        after.push((max_sigma.get(), max_x_e));
    }
    let [(paper_sigma, paper_x_e), (sigma, x_e)] = after[..] else {
        unreachable!()
    };
    assert!(
        sigma < 0.01,
        "max |σ| after the step {sigma} (paper {paper_sigma})"
    );
    assert!(
        x_e < paper_x_e / 5.0,
        "max |x_e| after the step {x_e}, paper {paper_x_e}"
    );
}
