//! The closed loop over SocketCAN: `balanced-sim` and `balanced` on vcan0, both paper cases on
//! the paper's surface and the circle on the compensated one (docs/compensated-surface.md).
//!
//! Needs vcan0, so it is ignored by a plain `cargo test`; `deploy/vcan/run-tests.sh` runs it
//! (natively where the kernel has vcan, otherwise in a throwaway VM whose CPU is emulated, about
//! ten times slower). Run for 20 s and compared with the offline run over the same window
//! (10–20 s): within 15× of each offline RMS plus 2 cm / 20 mrad, and max |θ| within 2× — wide,
//! because the emulated CPU misses many deadlines when the host is loaded (one such run tracked
//! the line with y_e RMS 0.10 m against 0.024 offline, still balancing at max |θ| 0.116; since
//! the loop timestamps every frame it writes, two runs of the circle ran only 14 343 of 20 000
//! periods and tracked at y_e 0.18–0.21 m, δ_e 0.17–0.20 rad, against 0.033 and 0.020 offline,
//! still balancing at max |θ| 0.131), but a loop that does not control (wrong sign, no torques, lost
//! frames) falls within a second, which the fault and running-time checks catch, or drifts by
//! metres.

use std::time::Duration;

use control::{paper_defaults, Reference, Surface};
use e2e::*;
use ipc_types::Mode;
use sim::{simulate, Disturbance, Metrics};

fn offline_first_20s(reference: Reference, surface: Surface) -> Metrics {
    let mut cfg = paper_defaults();
    cfg.gains.surface = surface;
    simulate(&cfg, reference, Disturbance::Paper { scale: 1.0 }, 20.0).1
}

const CIRCLE: &str =
    "kind = \"circle\"\nv = 0.2\nomega = 0.1\nstart = [0.5, -0.2, 1.0471975511965976]";
const LINE: &str = "kind = \"line\"\nv = 0.2\nomega = 0.0\nstart = [0.28, 0.52, 0.0]";

fn run_case(case: &str, surface: Surface, reference_lines: &str, reference: Reference) {
    let scenario = case.split('-').next().unwrap_or(case);
    // The emulated CPU stalls for longer than real machines: the staleness, heartbeat and
    // telemetry limits at their bounds (docs/daemon.md, Bounds).
    let System {
        name,
        mut sim,
        mut daemon,
        ..
    } = System::start(
        case,
        Some("can:vcan0"),
        scenario,
        &[
            vec![
                (CIRCLE, reference_lines.to_string()),
                (
                    "surface = \"paper\"",
                    format!("surface = \"{}\"", surface.name()),
                ),
            ],
            limits_at_bounds(),
        ]
        .concat(),
        &[(
            "watchdog_timeout_ms = 100.0",
            "watchdog_timeout_ms = 400.0".into(),
        )],
    );
    let collector = Collector::start(&name, Duration::from_secs(60));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(60)),
        "{case}: never Running\n{}\n{}",
        daemon.log(),
        sim.log()
    );
    std::thread::sleep(Duration::from_secs(20));
    daemon.signal(libc::SIGTERM);
    let status = daemon.wait(Duration::from_secs(30));
    let rec = collector.finish();
    sim.signal(libc::SIGTERM);
    let _ = sim.wait(Duration::from_secs(30));
    assert!(status.is_some_and(|s| s.success()), "{}", daemon.log());
    let running = rec
        .states
        .iter()
        .filter(|s| s.mode == Mode::Running.code())
        .count();
    let faults: Vec<_> = rec
        .events
        .iter()
        .filter(|e| e.to == Mode::Fault.code())
        .map(|e| e.detail.to_string())
        .collect();
    assert!(
        faults.is_empty(),
        "{case}: faulted over vcan: {faults:?}\n{}",
        daemon.log()
    );
    let t = rec.tracking();
    let offline = offline_first_20s(reference.clone(), surface);
    println!("vcan {case}: {t:?}");
    println!(
        "offline {case} 0-20 s: max|θ| {:.4}, RMS 10-20 s x_e {:.4} y_e {:.4} δ_e {:.4}",
        offline.max_abs_theta,
        offline.x_e_rms_last10,
        offline.y_e_rms_last10,
        offline.delta_e_rms_last10
    );
    println!("{case}: {running} Running samples over vcan");
    assert!(t.running_s > 19.0, "{case}: ran {:.1} s", t.running_s);
    // The bounds come from the paper surface's offline run for either surface. They catch a
    // loop that does not control, which drifts by metres. The emulated CPU misses a tenth or
    // more of the periods, and how many varies with the host's load from run to run; the
    // controller integrates the time each period had (docs/compensated-surface.md §9), but the
    // figures a run reaches are printed and compared in docs/e2e.md, not asserted. The shm test
    // holds the compensated surface to its offline figures.
    let offline = match surface {
        Surface::Paper => offline,
        Surface::Compensated => offline_first_20s(reference, Surface::Paper),
    };
    assert!(
        t.max_abs_theta < 2.0 * offline.max_abs_theta,
        "{case}: max |θ| {:.4}",
        t.max_abs_theta
    );
    assert!(
        t.x_e_rms_last10 < 15.0 * offline.x_e_rms_last10 + 0.02,
        "{case}: x_e RMS {:.4}",
        t.x_e_rms_last10
    );
    assert!(
        t.y_e_rms_last10 < 15.0 * offline.y_e_rms_last10 + 0.02,
        "{case}: y_e RMS {:.4}",
        t.y_e_rms_last10
    );
    assert!(
        t.delta_e_rms_last10 < 15.0 * offline.delta_e_rms_last10 + 0.02,
        "{case}: δ_e RMS {:.4}",
        t.delta_e_rms_last10
    );
}

#[test]
#[ignore = "needs vcan0: deploy/vcan/run-tests.sh runs it"]
fn vcan_the_paper_cases_and_the_compensated_circle_balance_and_track() {
    assert!(
        std::path::Path::new("/sys/class/net/vcan0").exists(),
        "vcan0 does not exist: run this through deploy/vcan/run-tests.sh"
    );
    // One after the other: both share vcan0 and the VM's two emulated CPUs.
    run_case("circle", Surface::Paper, CIRCLE, Reference::paper_circle());
    run_case("line", Surface::Paper, LINE, Reference::paper_line());
    run_case(
        "circle-compensated",
        Surface::Compensated,
        CIRCLE,
        Reference::paper_circle(),
    );
}
