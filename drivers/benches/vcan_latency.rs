//! One-way latency between two SocketCAN endpoints on `vcan0` (information only; inside the
//! VM the CPU is emulated). Run by `deploy/vcan/run-tests.sh --bench`.

use std::time::Duration;

use drivers::socketcan_bus::RxFilter;
use drivers::{CanBus, CanFrame, CanId, SocketCanBus};
use os::clock::monotonic_ns;

fn main() {
    let id = CanId::Standard(0x7F0);
    let (mut tx, mut rx) = match (
        SocketCanBus::open("vcan0", RxFilter::Ids(&[])),
        SocketCanBus::open("vcan0", RxFilter::Ids(&[id])),
    ) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("vcan_latency: vcan0 not usable ({e}); nothing measured");
            return;
        }
    };
    let n = 5000;
    let mut lat = Vec::with_capacity(n);
    for _ in 0..n {
        let f = CanFrame::new_data(id, &monotonic_ns().to_le_bytes()).expect("frame");
        if tx.send(&f).is_err() {
            continue;
        }
        if let Ok(Some(g)) = rx.recv_timeout(Duration::from_secs(1)) {
            let now = monotonic_ns();
            if let Ok(b) = <[u8; 8]>::try_from(g.data()) {
                lat.push(now.saturating_sub(u64::from_le_bytes(b)));
            }
        }
    }
    lat.sort_unstable();
    if lat.is_empty() {
        eprintln!("vcan_latency: no frames");
        return;
    }
    let q = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize] as f64 / 1000.0;
    println!(
        "vcan0 send->receive (same process, two sockets), {} frames: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        lat.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}
