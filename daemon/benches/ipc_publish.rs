//! One state sample and one bus frame on their way out of the daemon: the real-time side's push
//! into the ring ([`RingSink`]; for a frame, with its conversion from the CAN frame), and one
//! iceoryx2 publication (loan, write, send) as the publisher thread makes
//! it, with a subscriber attached.
//!
//! `cargo bench -p daemon --bench ipc_publish`

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use daemon::control_loop::Sink;
use daemon::ipc::{publisher, publishing, FRAME_RING_CAPACITY, RING_CAPACITY};
use drivers::frame_sample;
use drivers::{CanFrame, CanId};
use ipc_types::services::{node, subscribe};
use ipc_types::{FrameDirection, FrameSample, ServiceNames, StateSample};

fn bench(c: &mut Criterion) {
    let pid = std::process::id();
    let monitor = node("bench-publish-monitor").unwrap();

    // The ring push, the only publishing cost the control cycle pays. Only the pushes are
    // timed; the ring is emptied (into iceoryx2) between batches, untimed.
    let names = ServiceNames::new(&format!("bench-ring-{pid}")).unwrap();
    let daemon = node("bench-publish-daemon").unwrap();
    let (mut sink, mut publishers) = publishing(&daemon, &names).unwrap();
    let _states = subscribe::<StateSample>(&monitor, &names).unwrap();
    let mut sample = StateSample::default();
    c.bench_function("ring_push_state", |b| {
        b.iter_custom(|iters| {
            let mut timed = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let batch = left.min(RING_CAPACITY as u64 / 2);
                let start = Instant::now();
                for _ in 0..batch {
                    sample.seq += 1;
                    sink.state(black_box(&sample));
                }
                timed += start.elapsed();
                publishers.pump(|_| {});
                left -= batch;
            }
            timed
        })
    });
    assert_eq!(sink.lost, 0, "the ring overflowed: the figure is wrong");

    // A frame as the cycle hands it: converted from the CAN frame, pushed into its ring.
    let _frames = subscribe::<FrameSample>(&monitor, &names).unwrap();
    let torque = CanFrame::new_data(CanId::Standard(0x00E), &[0, 0, 0x80, 0x3F]).unwrap();
    let mut frame_seq = 0u64;
    c.bench_function("ring_push_frame", |b| {
        b.iter_custom(|iters| {
            let mut timed = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let batch = left.min(FRAME_RING_CAPACITY as u64 / 2);
                let start = Instant::now();
                for _ in 0..batch {
                    frame_seq += 1;
                    let f = frame_sample(
                        frame_seq,
                        frame_seq,
                        frame_seq / 6,
                        FrameDirection::Tx,
                        black_box(&torque),
                    );
                    sink.frame(black_box(&f));
                }
                timed += start.elapsed();
                publishers.pump(|_| {});
                left -= batch;
            }
            timed
        })
    });
    assert_eq!(sink.frame_drops.get(), 0, "the frame ring overflowed");

    // One publication on iceoryx2. The subscriber is drained now and then; its buffer
    // overflowing would only recycle its oldest samples.
    let names = ServiceNames::new(&format!("bench-publish-{pid}")).unwrap();
    let state_publisher = publisher::<StateSample>(&daemon, &names).unwrap();
    let states = subscribe::<StateSample>(&monitor, &names).unwrap();
    let mut k = 0u64;
    c.bench_function("iceoryx2_publish_state", |b| {
        b.iter(|| {
            k += 1;
            sample.seq = k;
            let loan = state_publisher.loan_uninit().expect("loan");
            loan.write_payload(black_box(sample)).send().expect("send");
            if k.is_multiple_of(32) {
                while states.receive().unwrap().is_some() {}
            }
        })
    });
    while states.receive().unwrap().is_some() {}
    c.bench_function("iceoryx2_publish_and_receive_state", |b| {
        b.iter(|| {
            k += 1;
            sample.seq = k;
            let loan = state_publisher.loan_uninit().expect("loan");
            loan.write_payload(sample).send().expect("send");
            black_box(states.receive().unwrap().map(|s| s.seq))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
