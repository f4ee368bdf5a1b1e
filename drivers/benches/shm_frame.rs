//! One CAN frame through the shm bus, in one process: `send` on one endpoint and `try_recv` of
//! it on another (the iceoryx2 loan, copy, delivery and take, without a scheduler in between).
//! The cross-process latency is `shm_latency`'s.
//!
//! `cargo bench -p drivers --bench shm_frame`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use drivers::{CanBus, CanFrame, CanId, ShmBus, ShmBusConfig};

fn bench(c: &mut Criterion) {
    let bus = format!("bench-frame-{}", std::process::id());
    let mut sender =
        ShmBus::open(&bus, "bench-frame-sender", ShmBusConfig::default()).expect("sender");
    let mut receiver =
        ShmBus::open(&bus, "bench-frame-receiver", ShmBusConfig::default()).expect("receiver");
    let frame = CanFrame::new_data(CanId::Standard(0x009), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    // The endpoints discover each other on their first exchanges.
    for _ in 0..100 {
        sender.send(&frame).expect("send");
        while receiver.try_recv().expect("recv").is_some() {}
    }
    c.bench_function("shm_bus_frame_send_and_receive", |b| {
        b.iter(|| {
            sender.send(black_box(&frame)).expect("send");
            black_box(receiver.try_recv().expect("recv").expect("the frame"))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
