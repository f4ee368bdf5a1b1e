//! The baselines' steps and the simulated sensors allocate nothing: a counting global allocator
//! watches this thread.

use control::{paper_defaults, Controller, Measurement, Model, Reference, TrackingLaw};
use sim::baselines::{Lqr, LqrWeights, Pid, PidGains};
use sim::{SensorNoise, Sensors};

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
fn baselines_and_noisy_delayed_sensors_allocate_nothing() {
    let cfg = paper_defaults();
    let lqr = Lqr::new(
        &Model::new(cfg.robot),
        cfg.gains,
        cfg.limits,
        cfg.period(),
        &LqrWeights::default(),
    )
    .unwrap();
    let pid = Pid::new(cfg.gains, PidGains::default(), cfg.limits, cfg.period());
    let mut laws: [Box<dyn TrackingLaw>; 3] = [
        Box::new(lqr),
        Box::new(pid),
        Box::new(Controller::from_config(&cfg).with_observer(false)),
    ];
    let mut sensors = Sensors::new(Some(SensorNoise::TYPICAL), 2).unwrap();
    let mut reference = Reference::paper_circle();
    let truth = Measurement {
        v: 0.1,
        theta: 0.02,
        ..Measurement::default()
    };
    let n = allocations_during(|| {
        for _ in 0..10_000 {
            let r = reference.sample();
            let m = sensors.sense(truth);
            for law in laws.iter_mut() {
                std::hint::black_box(law.step(&m, &r));
            }
            reference.advance(cfg.period());
        }
    });
    assert_eq!(n, 0, "the baselines or the sensors allocated {n} times");
}
