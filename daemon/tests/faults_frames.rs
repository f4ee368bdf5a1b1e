//! Bad input and bus faults against the daemon process on the shm bus, the scripted robot
//! running: malformed frames from another endpoint are counted and rejected without a fault, a
//! flood of unrelated traffic at ten times the robot's frame rate leaves the loop running, a
//! drive reporting an axis error and a bus-off error frame fault with their cause named.
//!
//! Latencies are reported, not asserted (these machines stall for up to ~10 ms); the tests run
//! one at a time so the flood does not disturb the others' figures.

mod support;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use drivers::shm::CAN_ERR_BUSOFF;
use drivers::{CanBus, CanFrame, CanId, ShmBus, ShmBusConfig};
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::services::{node, subscribe, Svc};
use ipc_types::{Cause, EventSample, LoopStatsSample, Mode, ServiceNames, StateSample};
use support::*;

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The robot, the daemon in Running, and subscribers to its state, events and statistics.
struct Rig {
    name: String,
    robot: FakeRobot,
    daemon: Daemon,
    states: Subscriber<Svc, StateSample, ()>,
    events: Subscriber<Svc, EventSample, ()>,
    stats: Subscriber<Svc, LoopStatsSample, ()>,
    seen_events: Vec<EventSample>,
    _node: iceoryx2::node::Node<Svc>,
}

impl Rig {
    fn start(test: &str) -> Self {
        let name = unique(test);
        let robot = FakeRobot::start(&name);
        let daemon = Daemon::start(test, &name, &name, &[]);
        let armed = |r: &[Received]| {
            [0, 1]
                .iter()
                .all(|n| r.iter().any(|x| is_closed_loop_command(&x.message, *n)))
        };
        assert!(
            robot.wait_for(Duration::from_secs(10), armed),
            "no arming handshake\n{}",
            daemon.log()
        );
        let names = ServiceNames::new(&name).unwrap();
        let monitor = node(&format!("{test}-monitor")).unwrap();
        let states = subscribe::<StateSample>(&monitor, &names).expect("state service");
        let events = subscribe::<EventSample>(&monitor, &names).expect("event service");
        let stats = subscribe::<LoopStatsSample>(&monitor, &names).expect("loop_stats service");
        let rig = Rig {
            name,
            robot,
            daemon,
            states,
            events,
            stats,
            seen_events: Vec::new(),
            _node: monitor,
        };
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut running = false;
        while !running && Instant::now() < deadline {
            while let Ok(Some(s)) = rig.states.receive() {
                running |= s.mode == Mode::Running.code();
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(running, "never Running\n{}", rig.daemon.log());
        rig
    }

    /// An endpoint of its own on the robot's bus.
    fn injector(&self) -> ShmBus {
        ShmBus::open(
            &self.name,
            &format!("injector-{}", std::process::id()),
            ShmBusConfig::default(),
        )
        .expect("the injector joins the shm bus")
    }

    /// A loop_stats sample published after this call.
    fn next_stats(&self) -> LoopStatsSample {
        while let Ok(Some(_)) = self.stats.receive() {}
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.stats.receive() {
                return *s;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!("no loop_stats within 5 s\n{}", self.daemon.log());
    }

    /// Mode and pitch of every state sample since the last call.
    fn drain_states(&self) -> Vec<(u8, f64)> {
        let mut out = Vec::new();
        while let Ok(Some(s)) = self.states.receive() {
            out.push((s.mode, s.theta));
        }
        out
    }

    fn drain_events(&mut self) -> &[EventSample] {
        while let Ok(Some(e)) = self.events.receive() {
            self.seen_events.push(*e);
        }
        &self.seen_events
    }

    fn faults(&mut self) -> Vec<EventSample> {
        let fault = Mode::Fault.code();
        self.drain_events()
            .iter()
            .filter(|e| e.to == fault)
            .copied()
            .collect()
    }

    fn alive(&mut self) -> bool {
        self.daemon.child.try_wait().unwrap().is_none()
    }

    /// Waits for a fault event and returns it.
    fn wait_fault(&mut self, timeout: Duration) -> EventSample {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(e) = self.faults().first() {
                return *e;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!("no fault event\n{}", self.daemon.log());
    }

    /// After `since`: both drives commanded idle, and only zero torque from that idle command on.
    fn assert_stopped_after(&self, since: Duration) {
        let idle = |r: &[Received]| {
            [0, 1].iter().all(|n| {
                r.iter()
                    .any(|x| x.at > since && is_idle_command(&x.message, *n))
            })
        };
        assert!(
            self.robot.wait_for(Duration::from_secs(5), idle),
            "no idle to both drives\n{}",
            self.daemon.log()
        );
        std::thread::sleep(Duration::from_millis(100));
        let r = self.robot.received();
        for n in [0u8, 1] {
            let idle_at = r
                .iter()
                .position(|x| x.at > since && is_idle_command(&x.message, n))
                .unwrap();
            let after: Vec<f32> = r[idle_at..]
                .iter()
                .filter_map(|x| torque(&x.message, n))
                .collect();
            assert!(!after.is_empty(), "node {n}: no zero torque after idle");
            assert!(
                after.iter().all(|t| *t == 0.0),
                "node {n}: torques after the idle command: {after:?}"
            );
        }
    }
}

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new_data(CanId::standard(id).unwrap(), data).unwrap()
}

fn f32_pair(a: f32, b: f32) -> [u8; 8] {
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&a.to_le_bytes());
    d[4..].copy_from_slice(&b.to_le_bytes());
    d
}

/// One of each bad frame the daemon must reject, with what it is.
fn bad_frames() -> Vec<(&'static str, CanFrame)> {
    let hb_state_200 = [0, 0, 0, 0, 200, 1, 0, 0];
    let hb_result_200 = [0, 0, 0, 0, 8, 200, 0, 0];
    vec![
        ("encoder node 0, DLC 4", frame(0x009, &[0; 4])),
        ("encoder node 1, DLC 7", frame(0x029, &[0; 7])),
        ("IMU pitch, DLC 4", frame(0x100, &[0; 4])),
        ("IMU yaw, DLC 7", frame(0x101, &[0; 7])),
        ("heartbeat node 0, DLC 3", frame(0x001, &[0; 3])),
        ("heartbeat node 1, DLC 6", frame(0x021, &[0; 6])),
        ("unknown node 2", frame(0x049, &[0; 8])),
        ("unknown id 0x300", frame(0x300, &[0; 8])),
        ("unknown id 0x7FF", frame(0x7FF, &[0; 8])),
        (
            "extended id",
            CanFrame::new_data(CanId::extended(0x0012_3456).unwrap(), &[0; 8]).unwrap(),
        ),
        ("IMU pitch NaN", frame(0x100, &f32_pair(f32::NAN, 0.0))),
        (
            "IMU pitch +inf",
            frame(0x100, &f32_pair(f32::INFINITY, 0.0)),
        ),
        (
            "IMU pitch rate -inf",
            frame(0x100, &f32_pair(0.0, f32::NEG_INFINITY)),
        ),
        ("IMU yaw rate NaN", frame(0x101, &f32_pair(0.0, f32::NAN))),
        ("encoder node 0 NaN", frame(0x009, &f32_pair(f32::NAN, 0.0))),
        (
            "heartbeat node 0 axis state 200",
            frame(0x001, &hb_state_200),
        ),
        (
            "heartbeat node 1 procedure result 200",
            frame(0x021, &hb_result_200),
        ),
    ]
}

fn torque_rate(robot: &FakeRobot, from: Duration, to: Duration, node: u8) -> f64 {
    let n = robot
        .received()
        .iter()
        .filter(|x| x.at >= from && x.at < to && torque(&x.message, node).is_some())
        .count();
    n as f64 / (to - from).as_secs_f64()
}

#[test]
fn bad_frames_are_counted_and_rejected_without_a_fault() {
    let _serial = serial();
    let mut rig = Rig::start("badframes");
    let mut injector = rig.injector();
    let before = rig.next_stats();
    rig.drain_states();

    let kinds = bad_frames();
    let rounds = 30;
    let mut sent = 0u64;
    for _ in 0..rounds {
        for (what, f) in &kinds {
            injector.send(f).unwrap_or_else(|e| panic!("{what}: {e}"));
            sent += 1;
        }
        // About one round per 2 ms: far below what the daemon drains.
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(Duration::from_millis(100));
    let after = rig.next_stats();

    let decode_errors = after.decode_errors - before.decode_errors;
    let drops = after.drops - before.drops;
    println!(
        "bad frames: {sent} sent ({} kinds x {rounds}), {decode_errors} decode errors counted, \
         {drops} frames dropped at the daemon's endpoint, frames_in +{}, bus errors +{}",
        kinds.len(),
        after.frames_in - before.frames_in,
        after.bus_errors - before.bus_errors,
    );
    assert!(
        decode_errors <= sent && decode_errors + drops >= sent,
        "{decode_errors} decode errors (+{drops} drops) for {sent} bad frames"
    );
    assert!(decode_errors > 0);
    assert_eq!(
        after.bus_errors, before.bus_errors,
        "bad data is not a bus error"
    );

    // Still running, nothing faulted, and no non-finite pitch reached the loop's state.
    let states = rig.drain_states();
    assert!(!states.is_empty());
    assert!(
        states.iter().all(|(m, _)| *m == Mode::Running.code()),
        "left Running\n{}",
        rig.daemon.log()
    );
    assert!(
        states
            .iter()
            .all(|(_, theta)| theta.is_finite() && theta.abs() < 1e-6),
        "a bad pitch reached the loop"
    );
    let faults = rig.faults();
    assert!(faults.is_empty(), "faulted: {faults:?}");
    assert!(rig.alive(), "the daemon exited\n{}", rig.daemon.log());
    // And it still commands the drives at its rate.
    let now = rig.robot.started.elapsed();
    std::thread::sleep(Duration::from_millis(500));
    for n in [0u8, 1] {
        let rate = torque_rate(&rig.robot, now, rig.robot.started.elapsed(), n);
        assert!(rate > 500.0, "node {n}: {rate:.0} Hz of torque frames");
    }
}

#[test]
fn a_flood_of_unrelated_traffic_leaves_the_loop_running() {
    let _serial = serial();
    let mut rig = Rig::start("flood");
    let mut injector = rig.injector();
    let secs = 3;

    // Without the flood.
    let quiet0 = rig.next_stats();
    std::thread::sleep(Duration::from_secs(secs));
    let quiet1 = rig.next_stats();

    // With it: 50 frames of IDs nobody consumes every millisecond, from another endpoint.
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let (stop2, sent2) = (Arc::clone(&stop), Arc::clone(&sent));
    let flood0 = rig.next_stats();
    let flood_from = rig.robot.started.elapsed();
    let flooder = std::thread::spawn(move || {
        let mut next = Instant::now();
        let mut k: u32 = 0;
        while !stop2.load(Ordering::Relaxed) {
            for _ in 0..50 {
                // 0x200..0x27F and ODrive node 5 (0x0A0..0x0BF): not ours.
                let id = if k.is_multiple_of(2) {
                    0x200 + (k % 0x80) as u16
                } else {
                    0x0A0 + (k % 0x20) as u16
                };
                if injector.send(&frame(id, &k.to_le_bytes())).is_ok() {
                    sent2.fetch_add(1, Ordering::Relaxed);
                }
                k = k.wrapping_add(1);
            }
            next += Duration::from_millis(1);
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            } else {
                next = Instant::now();
            }
        }
        injector
    });
    std::thread::sleep(Duration::from_secs(secs));
    let flood1 = rig.next_stats();
    let flood_to = rig.robot.started.elapsed();
    stop.store(true, Ordering::Relaxed);
    let _injector = flooder.join().unwrap();
    let flood_sent = sent.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(300));
    let end = rig.next_stats();

    let window = |a: &LoopStatsSample, b: &LoopStatsSample| {
        b.wakeup
            .since(&a.wakeup)
            .expect("snapshots of one daemon, in order")
    };
    let q = window(&quiet0, &quiet1);
    let f = window(&flood0, &flood1);
    let flood_ms = (flood_to - flood_from).as_secs_f64() * 1e3;
    println!(
        "flood: {flood_sent} frames in {flood_ms:.0} ms = {:.1} per ms (robot: ~5 per ms)",
        flood_sent as f64 / flood_ms
    );
    for (what, w, a, b) in [
        ("quiet", &q, &quiet0, &quiet1),
        ("flood", &f, &flood0, &flood1),
    ] {
        println!(
            "{what}: {} wake-ups, mean {:.1} us, p99 <= {:.1} us, max <= {:.1} us, overruns +{}, \
             frames_in +{}, decode errors +{}, drops +{}, stale faults +{}\n  buckets (from ns, count) {:?}",
            w.count,
            w.mean_ns as f64 * 1e-3,
            w.quantile_ns(0.99).unwrap_or(0) as f64 * 1e-3,
            w.max_ns as f64 * 1e-3,
            b.overruns - a.overruns,
            b.frames_in - a.frames_in,
            b.decode_errors - a.decode_errors,
            b.drops - a.drops,
            b.stale_events - a.stale_events,
            w.histogram
                .iter()
                .zip(ipc_types::HISTOGRAM_LOWER_NS)
                .filter(|(n, _)| **n > 0)
                .map(|(n, from)| (from, *n))
                .collect::<Vec<_>>(),
        );
    }
    let flood_decoded_errors = end.decode_errors - flood0.decode_errors;
    let flood_drops = end.drops - flood0.drops;
    println!(
        "flood total: {flood_sent} sent, {flood_decoded_errors} decode errors, {flood_drops} \
         dropped at the daemon's endpoint"
    );
    for n in [0u8, 1] {
        println!(
            "node {n}: torque frames at {:.0} Hz during the flood",
            torque_rate(&rig.robot, flood_from, flood_to, n)
        );
    }

    let faults = rig.faults();
    assert!(
        faults.is_empty(),
        "the flood faulted the daemon: {:?}\n{}",
        faults
            .iter()
            .map(|e| e.detail.as_str().to_owned())
            .collect::<Vec<_>>(),
        rig.daemon.log()
    );
    assert!(rig.alive(), "the daemon exited\n{}", rig.daemon.log());
    assert!(
        flood_sent as f64 / flood_ms > 25.0,
        "the flood was too thin"
    );
    // Every flood frame was taken off the bus and rejected, or lost in the endpoint's queue.
    assert!(
        flood_decoded_errors <= flood_sent && flood_decoded_errors + flood_drops >= flood_sent,
        "{flood_decoded_errors} decode errors (+{flood_drops} drops) for {flood_sent} frames"
    );
    // The loop held its rate (wide margin for the machine's stalls).
    for n in [0u8, 1] {
        let rate = torque_rate(&rig.robot, flood_from, flood_to, n);
        assert!(rate > 500.0, "node {n}: {rate:.0} Hz of torque frames");
    }
    let states = rig.drain_states();
    assert!(states.iter().all(|(m, _)| *m == Mode::Running.code()));
}

#[test]
fn a_drive_reporting_an_axis_error_faults_with_the_drive_named() {
    let _serial = serial();
    let mut rig = Rig::start("driveerror");
    std::thread::sleep(Duration::from_millis(300));
    assert!(rig.faults().is_empty());
    let since = rig.robot.started.elapsed();
    // ODrive.Error bit 0x800 (a motor fault) on the left drive (node 1).
    rig.robot.script.axis_error[1].store(0x800, Ordering::Relaxed);
    let e = rig.wait_fault(Duration::from_secs(5));
    assert_eq!(e.cause, Cause::DriveError.code(), "{}", e.detail);
    assert_eq!(e.from, Mode::Running.code());
    assert!(
        e.detail.as_str().contains("left drive") && e.detail.as_str().contains("0x00000800"),
        "{}",
        e.detail
    );
    rig.assert_stopped_after(since);
    let logged = (0..200).any(|_| {
        std::thread::sleep(Duration::from_millis(10));
        rig.daemon.log().contains("left drive reports axis error")
    });
    assert!(logged, "{}", rig.daemon.log());
    assert!(rig.alive());
}

#[test]
fn a_bus_off_error_frame_faults_with_bus_off() {
    let _serial = serial();
    let mut rig = Rig::start("busoff");
    let mut injector = rig.injector();
    std::thread::sleep(Duration::from_millis(300));
    assert!(rig.faults().is_empty());
    let since = rig.robot.started.elapsed();
    injector
        .send_error_frame(CAN_ERR_BUSOFF, [0; 8])
        .expect("error frame sent");
    let e = rig.wait_fault(Duration::from_secs(5));
    assert_eq!(e.cause, Cause::BusOff.code(), "{}", e.detail);
    assert_eq!(e.from, Mode::Running.code());
    assert!(e.detail.as_str().contains("bus-off"), "{}", e.detail);
    rig.assert_stopped_after(since);
    assert!(rig.alive());
}
