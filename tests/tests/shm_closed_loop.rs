//! The paper's two cases in real time: `balanced-sim` and `balanced` as separate processes on
//! the shm bus, recorded over iceoryx2 by this process.
//!
//! Bounds, from the offline reproduction (docs/control.md) and what real time adds: the loop
//! sees f32 sensor frames one plant period old and its torques act one period later, and the
//! machine stalls now and then. The offline figures are max |θ| 0.112 / 0.122 rad, x_e RMS
//! 0.105 m, y_e RMS 0.0003 / 0.024 m, δ_e RMS 0.0005 / 0.013 rad, max |d2 − d̂2| 0.054. The
//! real-time run must balance for the whole 40 s and stay within 1.5× of each (with a floor of
//! 5 mm / 5 mrad where the offline figure is below a millimetre): wide enough for the delays,
//! tight enough that a broken observer, a sign error or a lost torque stream fails.

use std::time::Duration;

use e2e::*;
use ipc_types::Mode;

struct Case {
    name: &'static str,
    /// The simulator's scenario.
    scenario: &'static str,
    /// `controller.surface` of the daemon's configuration.
    surface: &'static str,
    reference: &'static str,
    max_theta: f64,
    x_e: f64,
    y_e: f64,
    delta_e: f64,
}

const LINE: Case = Case {
    name: "line",
    scenario: "line",
    surface: "paper",
    reference: "kind = \"line\"\nv = 0.2\nomega = 0.0\nstart = [0.28, 0.52, 0.0]",
    max_theta: 0.112,
    x_e: 0.105,
    y_e: 0.005,
    delta_e: 0.005,
};

const CIRCLE: Case = Case {
    name: "circle",
    scenario: "circle",
    surface: "paper",
    reference: "kind = \"circle\"\nv = 0.2\nomega = 0.1\nstart = [0.5, -0.2, 1.0471975511965976]",
    max_theta: 0.122,
    x_e: 0.105,
    y_e: 0.024,
    delta_e: 0.013,
};

/// The line with the compensated surface (docs/compensated-surface.md), run by the daemon:
/// offline max |θ| 0.099 rad, x_e RMS 1.5 mm, y_e 0.2 mm, δ_e 0.2 mrad. The RMS figures are
/// under the 5 mm / 5 mrad floor; the test below holds x_e to the surface's 5 mm goal.
const LINE_COMPENSATED: Case = Case {
    name: "line-compensated",
    scenario: "line",
    surface: "compensated",
    max_theta: 0.099,
    x_e: 0.005,
    y_e: 0.005,
    delta_e: 0.005,
    ..LINE
};

/// The circle with the compensated surface: offline max |θ| 0.101 rad, x_e RMS 1.5 mm, y_e
/// 0.3 mm, δ_e 0.1 mrad.
const CIRCLE_COMPENSATED: Case = Case {
    name: "circle-compensated",
    scenario: "circle",
    surface: "compensated",
    max_theta: 0.101,
    x_e: 0.005,
    y_e: 0.005,
    delta_e: 0.005,
    ..CIRCLE
};

const CIRCLE_REFERENCE: &str =
    "kind = \"circle\"\nv = 0.2\nomega = 0.1\nstart = [0.5, -0.2, 1.0471975511965976]";

/// The two tests take turns: three real-time daemon/simulator pairs at once on a 2-core machine
/// miss enough deadlines to move the figures past their bounds.
static ONE_TEST_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run_case(case: &Case) -> Tracking {
    let System {
        name,
        mut sim,
        mut daemon,
        ..
    } = System::start(
        case.name,
        None,
        case.scenario,
        &[
            (CIRCLE_REFERENCE, case.reference.to_string()),
            (
                "surface = \"paper\"",
                format!("surface = \"{}\"", case.surface),
            ),
            // This test is about tracking: a stall of the shared host (90 ms seen, all processes
            // at once) must not end it as a stale sensor. The staleness limit at its bound.
            (
                "sensor_stale_min_ms = 50.0",
                "sensor_stale_min_ms = 100.0".into(),
            ),
        ],
        &[],
    );
    let collector = Collector::start(&name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        daemon.log()
    );
    std::thread::sleep(Duration::from_secs(40));
    let rec = collector.snapshot();
    assert!(
        rec.states
            .iter()
            .rev()
            .take(100)
            .all(|s| s.mode == Mode::Running.code()),
        "{}: left Running\n{}",
        case.name,
        daemon.log()
    );
    daemon.signal(libc::SIGTERM);
    let status = daemon
        .wait(Duration::from_secs(10))
        .expect("the daemon exits on SIGTERM");
    assert!(status.success(), "{}", daemon.log());
    let rec = collector.finish();
    sim.signal(libc::SIGTERM);
    assert!(
        sim.wait(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "{}",
        sim.log()
    );
    let t = rec.tracking();
    println!("{}: {t:?}", case.name);
    t
}

fn check(case: &Case, t: &Tracking) {
    let within = |what: &str, got: f64, offline: f64| {
        assert!(
            got <= 1.5 * offline,
            "{}: {what} = {got:.4}, offline {offline:.4} (bound 1.5×)",
            case.name
        );
    };
    assert!(
        t.running_s > 39.0,
        "{}: ran {:.1} s",
        case.name,
        t.running_s
    );
    within("max |θ|", t.max_abs_theta, case.max_theta);
    within("x_e RMS", t.x_e_rms_last10, case.x_e);
    within("y_e RMS", t.y_e_rms_last10, case.y_e);
    within("δ_e RMS", t.delta_e_rms_last10, case.delta_e);
    // The observer against the simulator's true disturbance. In real time d̂ also absorbs what
    // the model does not know: the torque acts one period after the observer assumes it; the
    // sign() term flips Cθ by ±0.026 N·m each period, which through g21 ≈ −57 looks like a
    // pitch disturbance; and the observer integrates over the nominal period while the machine's
    // wake-ups jitter, so a late period reads as extra acceleration (a stall of ~10 ms spikes
    // d̃). So the RMS over the last 10 s is checked and the max printed. Offline the errors are
    // sinusoids of amplitude 0.007, 0.054, 0.005 (RMS 0.005, 0.038, 0.004); in real time their
    // RMS came out at 0.009–0.022, 0.06–0.12 and 0.015–0.037 from run to run with the machine's
    // load. The bounds are 25 %, 40 % and 25 % of each disturbance's amplitude (0.2, 0.5, 0.3):
    // an observer that does not work (d̂ = 0) has an RMS error of 71 % of the amplitude.
    let bounds = [0.05, 0.2, 0.075];
    for (i, (err, bound)) in t.d_err_rms_last10.iter().zip(bounds).enumerate() {
        assert!(
            *err < bound,
            "{}: RMS of d{n} − d̂{n} = {err:.4} (bound {bound})",
            case.name,
            n = i + 1
        );
    }
}

#[test]
fn both_paper_cases_balance_and_track_in_real_time() {
    let _turn = ONE_TEST_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // Both cases at once: two daemon/simulator pairs on their own buses and prefixes.
    let line = std::thread::spawn(|| run_case(&LINE));
    let circle = run_case(&CIRCLE);
    let line = line.join().expect("the line case");
    check(&LINE, &line);
    check(&CIRCLE, &circle);
}

#[test]
fn the_daemon_runs_the_compensated_surface_and_x_e_vanishes() {
    let _turn = ONE_TEST_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let line = std::thread::spawn(|| run_case(&LINE_COMPENSATED));
    let circle = run_case(&CIRCLE_COMPENSATED);
    let line = line.join().expect("the line case");
    for (case, paper, t) in [
        (&LINE_COMPENSATED, &LINE, &line),
        (&CIRCLE_COMPENSATED, &CIRCLE, &circle),
    ] {
        check(case, t);
        // The surface's goals (docs/compensated-surface.md §8), in real time: x_e RMS within
        // 5 mm (offline 1.5 mm; the paper's surface leaves 105 mm), and a pitch peak no higher
        // than the paper surface's offline one. Both cases at once on this machine, 16 December
        // 2026, beside a compilation: x_e 2.4 and 2.4 mm, max |θ| 0.102 and 0.103 rad.
        assert!(
            t.x_e_rms_last10 < 0.005,
            "{}: x_e RMS {:.4}",
            case.name,
            t.x_e_rms_last10
        );
        assert!(
            t.max_abs_theta < paper.max_theta,
            "{}: max |θ| {:.4}, the paper surface's offline {:.3}",
            case.name,
            t.max_abs_theta,
            paper.max_theta
        );
    }
}
