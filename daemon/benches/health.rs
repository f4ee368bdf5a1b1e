//! What drive and battery health adds to a control period: copying a telemetry frame into the
//! loop's record when one arrives, and the health machine's judgement, run every period.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use daemon::config::DaemonConfig;
use daemon::health::{DriveTelemetry, Health, HealthLimits};
use drivers::{Message, NodeId};

fn bench(c: &mut Criterion) {
    let cfg = DaemonConfig::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config/balanced.toml"),
    )
    .unwrap();
    let node = NodeId::new(0).unwrap();
    let frames = [
        Message::BusVoltageCurrent {
            node,
            voltage_v: 24.1,
            current_a: 1.5,
        },
        Message::Temperature {
            node,
            fet_c: 41.0,
            motor_c: 55.0,
        },
        Message::Iq {
            node,
            setpoint_a: 6.0,
            measured_a: 5.8,
        },
        Message::Torques {
            node,
            target_nm: 0.5,
            estimate_nm: 0.48,
        },
    ];
    let mut telemetry = [DriveTelemetry::default(); 2];
    let mut k = 0u64;
    c.bench_function("telemetry_take", |b| {
        b.iter(|| {
            k += 1;
            black_box(telemetry[0].take(black_box(&frames[(k % 4) as usize]), k))
        })
    });

    // Every message fresh at each step, new readings every 25 periods as at 2 ms / 50 ms.
    let mut health = Health::new(HealthLimits::from_config(&cfg.sections.health));
    let mut now = 1_000_000_000u64;
    c.bench_function("health_step", |b| {
        b.iter(|| {
            now += 2_000_000;
            if now.is_multiple_of(50_000_000) {
                for d in telemetry.iter_mut() {
                    for m in &frames {
                        d.take(m, now);
                    }
                }
            }
            black_box(health.step(now, black_box(&telemetry), true, false))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
