//! Cost of the per-cycle bookkeeping on the RT thread: reading the clock, recording a cycle's
//! statistics and publishing the snapshot, and what a reader pays for one.

use criterion::{criterion_group, criterion_main, Criterion};
use daemon::loop_stats::{stats_handoff, LoopStats};
use os::clock::{Clock, MonotonicClock};
use os::timer::Tick;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    c.bench_function("monotonic_now", |b| {
        b.iter(|| black_box(MonotonicClock.now()))
    });

    let mut stats = LoopStats::new(1_000_000);
    let (mut writer, reader) = stats_handoff(&stats);
    let mut k = 0u64;
    c.bench_function("record_cycle_and_publish", |b| {
        b.iter(|| {
            k += 1;
            let tick = Tick {
                seq: k,
                deadline_ns: k * 1_000_000,
                woke_ns: k * 1_000_000 + (k * 7919) % 100_000,
                latency_ns: (k * 7919) % 100_000,
                missed: 0,
            };
            stats.record_tick(black_box(&tick));
            stats.record_compute(black_box((k * 104_729) % 50_000));
            stats.record_sensor_to_actuation(black_box((k * 3571) % 500_000));
            stats.counters.frames_in += 4;
            writer.publish(&stats);
        })
    });
    c.bench_function("read_snapshot", |b| b.iter(|| black_box(reader.read())));
}

criterion_group!(benches, bench);
criterion_main!(benches);
