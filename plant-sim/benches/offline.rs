//! Offline run costs: 40 s of case 2 at 1 kHz simulated, and its figures rendered.

use std::hint::black_box;

use control::paper_defaults;
use criterion::Criterion;
use plant_sim::offline::{Case, OfflineRun};
use sim::Disturbance;

fn run() -> OfflineRun {
    OfflineRun {
        case: Case::Circle,
        config: paper_defaults(),
        duration_s: 40.0,
        disturbance: Disturbance::Paper { scale: 1.0 },
        profile: None,
        timing: None,
    }
}

fn main() {
    let mut c = Criterion::default().sample_size(20).configure_from_args();
    let offline = run();
    c.bench_function("offline_circle_40s_simulate", |b| {
        b.iter(|| black_box(offline.simulate()))
    });
    let outcome = offline.simulate();
    let dir = std::env::temp_dir().join(format!("balanced-bench-figures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    c.bench_function("offline_circle_40s_figures", |b| {
        b.iter(|| figures::write_figures(black_box(&outcome.rows), &dir, "bench").expect("figures"))
    });
    c.bench_function("offline_circle_40s_write_csv_json", |b| {
        b.iter(|| plant_sim::offline::write_outputs(black_box(&outcome), &dir).expect("outputs"))
    });
    c.final_summary();
    let _ = std::fs::remove_dir_all(&dir);
}
