//! Cost of one control step (velocity law + observer + sliding-mode law + split): criterion for
//! the median, then a per-step percentile harness (batches of 32 steps, timed with `Instant`).

use std::hint::black_box;
use std::time::Instant;

use control::paper_defaults;
use control::{Controller, Measurement, Pose, Reference, Surface};
use criterion::Criterion;

/// A measurement that wanders, so branches and the switching function see varied inputs.
fn measurement(k: u64) -> Measurement {
    let t = k as f64 * 1e-3;
    Measurement {
        pose: Pose {
            x: 0.2 * t,
            y: 0.01 * (0.3 * t).sin(),
            delta: 0.05 * (0.2 * t).sin(),
        },
        v: 0.2 + 0.01 * (5.0 * t).sin(),
        theta: 0.05 * (1.3 * t).sin(),
        theta_dot: 0.2 * (7.0 * t).cos(),
        omega: 0.1 * (0.5 * t).cos(),
    }
}

fn criterion_step(c: &mut Criterion, surface: Surface, name: &str) {
    let mut cfg = paper_defaults();
    cfg.gains.surface = surface;
    let mut controller = Controller::from_config(&cfg);
    let mut reference = Reference::paper_circle();
    let inputs: Vec<Measurement> = (0..4096).map(measurement).collect();
    let mut k = 0usize;
    c.bench_function(name, |b| {
        b.iter(|| {
            k = (k + 1) % inputs.len();
            let r = reference.sample();
            let out = controller.step(black_box(&inputs[k]), black_box(&r));
            reference.advance(1e-3);
            black_box(out)
        })
    });
}

fn percentiles() {
    const BATCH: u64 = 32;
    let cfg = paper_defaults();
    let mut controller = Controller::from_config(&cfg);
    let mut reference = Reference::paper_circle();
    let inputs: Vec<Measurement> = (0..4096).map(measurement).collect();
    let mut per_step_ns = Vec::with_capacity(100_000);
    for batch in 0..100_000u64 {
        let start = Instant::now();
        for i in 0..BATCH {
            let m = &inputs[((batch * BATCH + i) % 4096) as usize];
            let r = reference.sample();
            black_box(controller.step(black_box(m), &r));
            reference.advance(1e-3);
        }
        per_step_ns.push(start.elapsed().as_nanos() as f64 / BATCH as f64);
    }
    per_step_ns.sort_by(f64::total_cmp);
    let q = |p: f64| per_step_ns[((per_step_ns.len() - 1) as f64 * p) as usize];
    println!(
        "controller_step per-step over {} batches of {BATCH}: p50 {:.0} ns, p99 {:.0} ns, p99.9 {:.0} ns, max {:.0} ns",
        per_step_ns.len(),
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    criterion_step(&mut c, Surface::Paper, "controller_step");
    criterion_step(&mut c, Surface::Compensated, "controller_step_compensated");
    c.final_summary();
    // `cargo bench -- <filter>` and `cargo test --benches` pass arguments; run the percentile
    // harness only for a full `cargo bench`.
    if std::env::args().any(|a| a == "--bench") && !std::env::args().any(|a| a == "--test") {
        percentiles();
    }
}
