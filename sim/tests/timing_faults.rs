//! The controller under timing faults (docs/compensated-surface.md §8): late and missed periods,
//! a stalled loop, repeated stamps. The controller integrates the time a period really had
//! (`control::period_timing`); told the nominal step instead, it takes the lost time for
//! disturbance.

use control::{
    paper_defaults, period_timing, ControlConfig, Controller, Model, PlantState, Reference,
    StepKind, Surface, Torques,
};
use sim::{run_to_end, Disturbance, Metrics, OfflineSim, StepRule, TimingPreset};

const PAPER: Disturbance = Disturbance::Paper { scale: 1.0 };

fn config(surface: Surface) -> ControlConfig {
    let mut cfg = paper_defaults();
    cfg.gains.surface = surface;
    cfg
}

fn run(surface: Surface, reference: Reference, preset: TimingPreset, rule: StepRule) -> Metrics {
    let cfg = config(surface);
    let h = cfg.period();
    let mut sim = OfflineSim::new(
        Model::new(cfg.robot),
        Controller::from_config(&cfg),
        reference,
        PAPER,
        cfg.limits.tilt_rad,
    );
    if let Some(model) = preset.model(h, 11) {
        sim = sim.with_timing(model, rule);
    }
    run_to_end(sim, 30.0).1
}

/// Under a loaded machine's and the emulated VM's timing (about 9 % and 15 % of periods late,
/// some by many periods) the controller that integrates the measured step tracks both cases
/// close to lock-step, and never worse than the paper's surface under the same timing; told the
/// nominal step it takes the lost time for disturbance, and tracks many times worse.
#[test]
fn missed_periods_are_integrated_as_time_not_taken_for_disturbance() {
    for (case, reference) in [
        ("line", Reference::paper_line()),
        ("circle", Reference::paper_circle()),
    ] {
        let run = |surface, preset, rule| run(surface, reference.clone(), preset, rule);
        let quiet = run(
            Surface::Compensated,
            TimingPreset::Quiet,
            StepRule::Measured,
        );
        for preset in [TimingPreset::Loaded, TimingPreset::Vm] {
            let measured = run(Surface::Compensated, preset, StepRule::Measured);
            let nominal = run(Surface::Compensated, preset, StepRule::Nominal);
            let paper = run(Surface::Paper, preset, StepRule::Measured);
            let rms = |m: &Metrics| [m.x_e_rms_last10, m.y_e_rms_last10, m.delta_e_rms_last10];
            println!(
                "{case} {}: x_e, y_e, δ_e RMS — lock-step {:.4?}, measured step {:.4?}, \
                 nominal step {:.4?}, paper surface {:.4?}",
                preset.name(),
                rms(&quiet),
                rms(&measured),
                rms(&nominal),
                rms(&paper)
            );
            let what = format!("{case}, {} timing", preset.name());
            assert!(!measured.fell && !nominal.fell && !paper.fell, "{what}");
            let [x, y, d] = rms(&measured);
            let [x0, y0, d0] = rms(&quiet);
            assert!(x < 2.0 * x0, "{what}: x_e {x} against lock-step {x0}");
            assert!(
                y < 1.5 * y0 && d < 1.5 * d0,
                "{what}: y_e {y}, δ_e {d} against lock-step {y0}, {d0}"
            );
            assert!(
                x < 0.5 * nominal.x_e_rms_last10,
                "{what}: x_e {x} against {} with the nominal step",
                nominal.x_e_rms_last10
            );
            assert!(
                measured.d_err_max_last10[0] < nominal.d_err_max_last10[0],
                "{what}: D̂ error {:?} against {:?} with the nominal step",
                measured.d_err_max_last10,
                nominal.d_err_max_last10
            );
            // The yaw channel is the same law on both surfaces: equal up to the coupling.
            let [xp, yp, dp] = rms(&paper);
            assert!(
                x <= xp && y <= yp && d <= 1.15 * dp,
                "{what}: compensated {:?} against the paper surface's {:?}",
                rms(&measured),
                rms(&paper)
            );
        }
    }
}

/// The faults of issue 30's "bad input", injected by hand into a closed loop on the circle: a
/// period of 0 (a repeated stamp) three times, a 100 ms stall, a burst of 50 late periods. The
/// plant integrates the real time; the controller gets what `period_timing` makes of it.
#[test]
fn a_stall_a_repeated_stamp_and_a_burst_of_late_periods_stay_bounded() {
    let cfg = config(Surface::Compensated);
    let model = Model::new(cfg.robot);
    let h = cfg.period();
    let period_ns = (h * 1e9).round() as u64;
    let mut controller = Controller::from_config(&cfg);
    let mut reference = Reference::paper_circle();
    let mut state = PlantState::default();
    let (mut now_ns, mut prev_ns) = (0u64, None);
    let mut applied = Torques::default();
    let mut kinds = [0usize; 5];
    let mut largest_d_hat = 0.0f64;
    for k in 0..20_000u64 {
        // The time to this period's wake-up: a normal period, or one of the faults.
        let gap_ns = match k {
            5_000..=5_002 => 0,
            8_000 => 100_000_000,
            12_000..=12_049 => 2 * period_ns,
            _ => period_ns,
        };
        let gap = gap_ns as f64 * 1e-9;
        let n = ((gap / sim::MAX_PLANT_STEP_S).ceil() as usize).max(1);
        for j in 0..n {
            let t = now_ns as f64 * 1e-9 + j as f64 * gap / n as f64;
            state = model.rk4_step(&state, t, gap / n as f64, applied, |t| PAPER.at(t));
        }
        now_ns += gap_ns;
        let timing = period_timing(prev_ns, now_ns, period_ns, h);
        kinds[timing.kind as usize] += 1;
        if prev_ns.is_some() {
            reference.advance(timing.dt);
        }
        prev_ns = Some(now_ns);
        let m = control::Measurement {
            pose: control::Pose {
                x: state.px,
                y: state.py,
                delta: state.delta,
            },
            v: state.v,
            theta: state.theta,
            theta_dot: state.theta_dot,
            omega: state.omega,
        };
        let out = controller.step_timed(&m, &reference.sample(), timing.dt);
        assert!(out.is_finite(), "period {k} ({timing:?}): {out:?}");
        assert!(
            state.theta.abs() < cfg.limits.tilt_rad,
            "period {k}: the robot fell (θ = {})",
            state.theta
        );
        largest_d_hat = out
            .estimate
            .d_hat
            .iter()
            .fold(largest_d_hat, |a, d| a.max(d.abs()));
        applied = out.applied;
    }
    assert_eq!(kinds[StepKind::Repeated as usize], 3);
    assert_eq!(kinds[StepKind::Clamped as usize], 1);
    assert_eq!(kinds[StepKind::Late as usize], 50);
    // The paper's disturbances are at most about 2 in any channel; a stall integrated as one
    // bounded step must not make the estimate run away.
    assert!(largest_d_hat < 20.0, "|D̂| reached {largest_d_hat}");
}
