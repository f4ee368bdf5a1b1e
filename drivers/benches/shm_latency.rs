//! One-way shm bus latency between two processes: the `balanced-bus stamp` child publishes
//! frames carrying CLOCK_MONOTONIC, this process busy-polls `try_recv` and subtracts.
//! Prints p50/p99/max. A benchmark, not a test: nothing is asserted.
//!
//! `cargo bench -p drivers --bench shm_latency` (`SHM_LATENCY_FRAMES` to change the count).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use drivers::{CanBus, CanFrame, CanId, ShmBus, ShmBusConfig};
use os::clock::monotonic_ns;

fn main() {
    // `cargo bench` passes `--bench`; this binary has nothing to filter.
    let count: usize = std::env::var("SHM_LATENCY_FRAMES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000);
    let bus = format!("bench-latency-{}", std::process::id());
    let mut me = ShmBus::open(
        &bus,
        &format!("bench-{}", std::process::id()),
        ShmBusConfig::default(),
    )
    .expect("open shm bus");
    let mut child = Command::new(env!("CARGO_BIN_EXE_balanced-bus"))
        .args(["stamp", &format!("shm:{bus}"), &count.to_string()])
        .env("BALANCED_BUS_CPU", "0")
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn balanced-bus stamp");
    // Receiver on the last CPU, sender on CPU 0: on a 2-core machine two busy processes
    // time-sliced on one core would measure the scheduler, not the bus.
    let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
    if ncpu > 1 {
        // Best effort: the numbers are then only less clean.
        let _ = os::thread::pin_current_thread(ncpu - 1);
    }
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("ready");
    me.send(&CanFrame::new_data(CanId::Standard(0x7F1), &[]).expect("frame"))
        .expect("start frame");

    let mut lat = Vec::with_capacity(count);
    let deadline = Instant::now() + Duration::from_secs(120);
    while lat.len() < count && Instant::now() < deadline {
        if let Ok(Some(f)) = me.try_recv() {
            let now = monotonic_ns();
            if let Ok(b) = <[u8; 8]>::try_from(f.data()) {
                lat.push(now.saturating_sub(u64::from_le_bytes(b)));
            }
        } else {
            std::hint::spin_loop();
        }
    }
    let _ = child.wait();
    if lat.is_empty() {
        eprintln!("shm_latency: no frames received");
        std::process::exit(1);
    }
    lat.sort_unstable();
    let q = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize] as f64 / 1000.0;
    println!(
        "shm bus publish->receive, 2 processes, {} frames: p50 {:.2} us, p90 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us, drops {}",
        lat.len(),
        q(0.50),
        q(0.90),
        q(0.99),
        q(0.999),
        q(1.0),
        me.stats().drops
    );
}
