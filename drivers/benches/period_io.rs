//! A control period's bus I/O, the two ways a loop can do it, interleaved period by period on
//! the same pair of endpoints: frame by frame (`try_recv` until empty, one `send` per command)
//! and in one call each way (`recv_batch`, `send_batch`). Before each period a second endpoint
//! (the robot) puts the period's four sensor frames on the bus, untimed, written the same way
//! (one by one, or in one `send_batch`: on the shm bus one sample); the loop's side then
//! takes them and writes two torque commands, timed with CLOCK_MONOTONIC. Also the single
//! operations: one frame received, the empty receive that ends a drain, one frame sent.
//!
//! `cargo bench -p drivers --bench period_io` (shm bus; and vcan0 where it exists:
//! `deploy/vcan/run-tests.sh --bench` runs it in the VM). Information only, no pass/fail.

use drivers::socketcan_bus::RxFilter;
use drivers::{CanBus, CanFrame, CanId, ShmBus, ShmBusConfig, SocketCanBus};
use os::clock::monotonic_ns;

const PERIODS: usize = 20_000;
const SENSOR_FRAMES: usize = 4;

/// Percentiles of a set of durations, ns → µs, nearest rank.
fn summary(name: &str, mut ns: Vec<u64>) {
    ns.sort_unstable();
    if ns.is_empty() {
        println!("| {name} | 0 | | | | |");
        return;
    }
    let q = |p: f64| ns[((ns.len() as f64 - 1.0) * p).round() as usize] as f64 / 1000.0;
    println!(
        "| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
        ns.len(),
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    );
}

fn frames() -> ([CanFrame; SENSOR_FRAMES], [CanFrame; 2]) {
    let f = |id: u16| CanFrame::new_data(CanId::Standard(id), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    (
        [f(0x009), f(0x029), f(0x7E0), f(0x7E1)],
        [f(0x00E), f(0x02E)],
    )
}

/// Gives the robot's writes time to arrive (the trait has no way to look without taking).
fn settle() {
    std::thread::sleep(std::time::Duration::from_micros(200));
}

fn run<B: CanBus>(what: &str, robot: &mut B, lp: &mut B) {
    let (sensors, torques) = frames();
    let mut rx = [CanFrame::EMPTY; 64];
    let mut results = [Ok(()); 2];
    let (mut single, mut batched) = (Vec::new(), Vec::new());
    let (mut one_rx, mut empty_rx, mut one_tx) = (Vec::new(), Vec::new(), Vec::new());
    let mut lost = 0usize;
    // The first periods connect the endpoints; they are not counted.
    for k in 0..PERIODS + 200 {
        // The robot writes the way the loop does: frame by frame, or its period in one call.
        if k % 2 == 0 {
            for f in &sensors {
                let _ = robot.send(f);
            }
        } else {
            robot.send_batch(&sensors, &mut [Ok(()); SENSOR_FRAMES]);
        }
        settle();
        let t0 = monotonic_ns();
        let got = if k % 2 == 0 {
            let mut n = 0;
            while let Ok(Some(_)) = lp.try_recv() {
                n += 1;
            }
            for f in &torques {
                let _ = lp.send(f);
            }
            n
        } else {
            let n = lp.recv_batch(&mut rx).unwrap_or(0);
            lp.send_batch(&torques, &mut results);
            n
        };
        let dt = monotonic_ns() - t0;
        while robot.recv_batch(&mut rx).unwrap_or(0) > 0 {}
        if k < 200 {
            continue;
        }
        lost += SENSOR_FRAMES.saturating_sub(got);
        if k % 2 == 0 {
            &mut single
        } else {
            &mut batched
        }
        .push(dt);

        // The single operations, on the same endpoints.
        let _ = robot.send(&sensors[0]);
        settle();
        let t = monotonic_ns();
        let _ = lp.try_recv();
        let t1 = monotonic_ns();
        let _ = lp.try_recv();
        let t2 = monotonic_ns();
        let _ = lp.send(&torques[0]);
        let t3 = monotonic_ns();
        one_rx.push(t1 - t);
        empty_rx.push(t2 - t1);
        one_tx.push(t3 - t2);
        while robot.recv_batch(&mut rx).unwrap_or(0) > 0 {}
    }
    println!();
    println!("{what}: a period's I/O, {SENSOR_FRAMES} frames in and 2 out, interleaved");
    println!();
    println!("| µs | n | p50 | p99 | p99.9 | max |");
    println!("|---|---:|---:|---:|---:|---:|");
    summary("frame by frame (try_recv until empty, 2 × send)", single);
    summary("batched (recv_batch, send_batch)", batched);
    summary("one frame received (try_recv)", one_rx);
    summary("the empty receive ending a drain", empty_rx);
    summary("one frame sent (send)", one_tx);
    println!();
    println!("sensor frames not there when the period took them: {lost}");
}

fn main() {
    let bus = format!("bench-period-{}", std::process::id());
    match (
        ShmBus::open(&bus, "bench-period-robot", ShmBusConfig::default()),
        ShmBus::open(&bus, "bench-period-loop", ShmBusConfig::default()),
    ) {
        (Ok(mut robot), Ok(mut lp)) => run("shm bus", &mut robot, &mut lp),
        (Err(e), _) | (_, Err(e)) => eprintln!("period_io: shm bus not usable: {e}"),
    }
    match (
        SocketCanBus::open("vcan0", RxFilter::All),
        SocketCanBus::open("vcan0", RxFilter::All),
    ) {
        (Ok(mut robot), Ok(mut lp)) => run("SocketCAN vcan0", &mut robot, &mut lp),
        (Err(e), _) | (_, Err(e)) => println!("\nperiod_io: vcan0 not usable here ({e})"),
    }
}
