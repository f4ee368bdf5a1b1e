//! The control step allocates nothing: a counting global allocator watches this thread.

use control::{paper_defaults, Controller, Measurement, Pose, Reference, Surface};

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    alloc_count::allocations_during(f).1
}

#[test]
fn the_counter_sees_an_allocation() {
    // The harness itself must be able to fail.
    let n = allocations_during(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(n, 1);
}

#[test]
fn controller_step_and_reference_advance_allocate_nothing() {
    for surface in [Surface::Paper, Surface::Compensated] {
        steps_allocate_nothing(surface);
    }
}

fn steps_allocate_nothing(surface: Surface) {
    let mut cfg = paper_defaults();
    cfg.gains.surface = surface;
    let mut controller = Controller::from_config(&cfg);
    let mut reference = Reference::paper_circle();
    let mut m = Measurement {
        pose: Pose::default(),
        v: 0.1,
        theta: 0.02,
        theta_dot: -0.1,
        omega: 0.05,
    };
    let mut theta_star_moved = false;
    let n = allocations_during(|| {
        for k in 0..10_000 {
            let r = reference.sample();
            let out = controller.step(&m, &r);
            m.theta = 0.02 * (k as f64 * 1e-3).sin();
            m.v += 1e-4 * out.applied.c_theta;
            reference.advance(cfg.period());
            theta_star_moved |= out.theta_star != 0.0;
            std::hint::black_box(out);
        }
    });
    assert_eq!(n, 0, "the {surface:?} control step allocated {n} times");
    // The compensated steps did compute θ* (the measurements read as a disturbance).
    assert_eq!(theta_star_moved, surface == Surface::Compensated);
}
