//! The control cycle allocates nothing and logs nothing through `tracing`: a counting global
//! allocator and a counting `tracing` subscriber watch it through the first listening window,
//! arming, running, a fault and another controller's frame heard while stopped,
//! with the real publishing path behind it (rings drained into iceoryx2 by the publisher side,
//! outside the watch, with a subscriber attached).
//!
//! The bus here is an in-memory one with fixed arrays: the shm bus publishes every frame
//! through iceoryx2, whose sample loans allocate (which is why the loop's own samples go
//! through rings), and SocketCAN needs a kernel with CAN.

mod support;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use daemon::config::DaemonConfig;
use daemon::control_loop::{ControlLoop, Input};
use daemon::ipc::publishing;
use daemon::rt::{Clock, FakeClock, Tick};
use daemon::run::loop_setup;
use daemon::safety::Request;
use drivers::{
    AxisState, BusState, BusStats, CanBus, CanFrame, Message, NodeId, ProcedureResult, RecvError,
    SendError,
};
use ipc_types::services::{node, subscribe};
use ipc_types::{
    Cause, FrameDirection, FrameSample, HealthSample, Mode, ServiceNames, StateSample,
};

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

/// Counts every `tracing` event anywhere in the process.
struct EventCounter;
static EVENTS: AtomicUsize = AtomicUsize::new(0);

impl tracing::Subscriber for EventCounter {
    fn enabled(&self, _: &tracing::Metadata<'_>) -> bool {
        true
    }
    fn new_span(&self, _: &tracing::span::Attributes<'_>) -> tracing::span::Id {
        tracing::span::Id::from_u64(1)
    }
    fn record(&self, _: &tracing::span::Id, _: &tracing::span::Record<'_>) {}
    fn record_follows_from(&self, _: &tracing::span::Id, _: &tracing::span::Id) {}
    fn event(&self, _: &tracing::Event<'_>) {
        EVENTS.fetch_add(1, Ordering::Relaxed);
    }
    fn enter(&self, _: &tracing::span::Id) {}
    fn exit(&self, _: &tracing::span::Id) {}
}

fn watched<T>(f: impl FnOnce() -> T) -> (T, usize) {
    alloc_count::allocations_during(f)
}

/// A bus of fixed arrays: the test pushes the robot's frames in and reads the loop's out.
struct MemoryBus {
    rx: [Option<CanFrame>; 64],
    rx_len: usize,
    rx_next: usize,
    tx: [Option<CanFrame>; 64],
    tx_len: usize,
    stats: BusStats,
    /// Calls of `recv_batch` and `send_batch`, and of the one-frame `send` and `try_recv`
    /// from outside them: the loop is meant to make one batch call each way per period.
    batch_calls: [u64; 2],
    single_calls: u64,
    in_batch: bool,
}

impl MemoryBus {
    fn new() -> Self {
        Self {
            rx: [None; 64],
            rx_len: 0,
            rx_next: 0,
            tx: [None; 64],
            tx_len: 0,
            stats: BusStats::default(),
            batch_calls: [0; 2],
            single_calls: 0,
            in_batch: false,
        }
    }
    fn push(&mut self, m: Message) {
        self.rx[self.rx_len] = Some(m.encode());
        self.rx_len += 1;
    }
    fn take_sent(&mut self) -> Vec<CanFrame> {
        let out = self.tx[..self.tx_len].iter().flatten().copied().collect();
        self.tx_len = 0;
        out
    }
}

impl CanBus for MemoryBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        self.single_calls += u64::from(!self.in_batch);
        if self.tx_len == self.tx.len() {
            return Err(SendError::NoBufferSpace);
        }
        self.tx[self.tx_len] = Some(*frame);
        self.tx_len += 1;
        self.stats.frames_out += 1;
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        self.single_calls += u64::from(!self.in_batch);
        if self.rx_next == self.rx_len {
            self.rx_next = 0;
            self.rx_len = 0;
            return Ok(None);
        }
        self.rx_next += 1;
        self.stats.frames_in += 1;
        Ok(self.rx[self.rx_next - 1])
    }
    fn recv_timeout(&mut self, _: Duration) -> Result<Option<CanFrame>, RecvError> {
        self.try_recv()
    }
    fn recv_batch(&mut self, out: &mut [CanFrame]) -> Result<usize, RecvError> {
        self.batch_calls[0] += 1;
        self.in_batch = true;
        let mut n = 0;
        while n < out.len() {
            match self.try_recv()? {
                Some(f) => out[n] = f,
                None => break,
            }
            n += 1;
        }
        self.in_batch = false;
        Ok(n)
    }
    fn send_batch(&mut self, frames: &[CanFrame], results: &mut [Result<(), SendError>]) {
        self.batch_calls[1] += 1;
        self.in_batch = true;
        for (f, r) in frames.iter().zip(results.iter_mut()) {
            *r = self.send(f);
        }
        self.in_batch = false;
    }
    fn stats(&self) -> BusStats {
        self.stats
    }
    fn state(&self) -> BusState {
        BusState::ErrorActive
    }
}

/// The robot's frames for one period: encoders, IMU (pitch unless silenced), heartbeats.
fn robot_period(bus: &mut MemoryBus, k: u64, axis: &mut [AxisState; 2], pitch: bool) {
    let map = drivers::NodeMap::default();
    for frame in bus.take_sent() {
        if let Ok(Message::SetAxisState { node, state }) = Message::decode(&frame, &map) {
            axis[node.get() as usize] = state;
        }
    }
    for (i, n) in [0u8, 1].iter().enumerate() {
        let node = NodeId::new(*n).unwrap();
        bus.push(Message::EncoderEstimates {
            node,
            pos_turns: 0.01 * k as f32,
            vel_turns_s: 0.5,
        });
        bus.push(Message::Heartbeat {
            node,
            axis_error: 0,
            axis_state: axis[i],
            procedure_result: ProcedureResult::Success,
            trajectory_done: false,
        });
        // Telemetry as a drive set to send it every 25 ms does.
        if k.is_multiple_of(25) {
            for m in support::healthy_telemetry(node) {
                bus.push(m);
            }
        }
    }
    if pitch {
        bus.push(Message::ImuPitch {
            pitch_rad: 0.01,
            pitch_rate_rad_s: -0.02,
        });
    }
    bus.push(Message::ImuYaw {
        yaw_rad: 0.0,
        yaw_rate_rad_s: 0.01,
    });
}

#[test]
fn the_cycle_allocates_nothing_and_logs_nothing() {
    tracing::subscriber::set_global_default(EventCounter).unwrap();
    // The harness can fail: both counters see what they are meant to see.
    alloc_count::assert_counting();
    tracing::info!("counted");
    assert_eq!(EVENTS.load(Ordering::Relaxed), 1);

    let cfg = DaemonConfig::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config/paper.toml"),
    )
    .unwrap();
    let setup = loop_setup(&cfg);
    let name = format!("noalloc-{}", std::process::id());
    let names = ServiceNames::new(&name).unwrap();
    let ipc = node("noalloc-daemon").unwrap();
    let (mut sink, mut publishers) = publishing(&ipc, &names).unwrap();
    let monitor = node("noalloc-monitor").unwrap();
    let states = subscribe::<StateSample>(&monitor, &names).unwrap();
    let frames = subscribe::<FrameSample>(&monitor, &names).unwrap();
    let healths = subscribe::<HealthSample>(&monitor, &names).unwrap();
    let mut frame_seqs = Vec::with_capacity(40_000);
    let (mut rx, mut tx, mut torques) = (0u64, 0u64, 0u64);
    let mut causes = Vec::new();
    let mut published = 0;
    let mut wake_histogram = [0u64; ipc_types::HISTOGRAM_BUCKETS];
    let mut missed_total = 0u64;

    let clock = FakeClock::new(1_000_000_000);
    let period = setup.period_ns;
    let mut lp = ControlLoop::new(MemoryBus::new(), setup);
    let mut axis = [AxisState::Idle; 2];
    let mut allocations = 0;
    let events_before = EVENTS.load(Ordering::Relaxed);
    let mut modes = Vec::with_capacity(4000);
    for k in 0..3000u64 {
        // The IMU pitch goes silent at period 2000: the fault path is watched too.
        robot_period(lp.bus_mut(), k, &mut axis, k < 2000);
        let now = clock.now();
        // Wake-up latencies spread over many buckets, and a skipped deadline now and then,
        // for the per-period timing the state samples carry.
        let latency_ns = (k * 7919) % 200_000;
        let missed = u64::from(k.is_multiple_of(97));
        wake_histogram[ipc_types::histogram_bucket(latency_ns)] += 1;
        missed_total += missed;
        let tick = Tick {
            seq: k,
            deadline_ns: now - latency_ns,
            woke_ns: now,
            latency_ns,
            missed,
        };
        if k == 2500 {
            // Another controller's torque command: heard, named in an event, left alone.
            lp.bus_mut().push(Message::SetInputTorque {
                node: NodeId::new(0).unwrap(),
                torque_nm: 0.5,
            });
        }
        // Velocity commands renewed every 50 periods from 1000 to 1200, then left to expire:
        // the lease's event and its ramp to rest are in the counted periods.
        let input = match k {
            0 => Some(Input::Request(Request::Arm)),
            1000..=1200 if k % 50 == 0 => Some(Input::SetVelocity { v: 0.3, omega: 0.1 }),
            _ => None,
        };
        let (outcome, n) = watched(|| lp.cycle(&tick, input, &clock, &mut sink));
        // Connections are set up in the first periods (subscriber discovery); from then on
        // nothing may allocate.
        if k >= 100 {
            allocations += n;
        }
        modes.push(outcome.mode);
        clock.advance(period);
        // The publisher side, as its own thread would.
        publishers.pump(|e| causes.push(e.cause));
        while let Some(s) = states.receive().unwrap() {
            published += 1;
            let expected_latency = (s.seq * 7919) % 200_000;
            assert_eq!(
                u64::from(s.wake_latency_ns),
                expected_latency,
                "period {}",
                s.seq
            );
            assert_eq!(
                u64::from(s.missed_periods),
                u64::from(s.seq.is_multiple_of(97))
            );
            // The fake clock stands still within a cycle, so compute and sensor-to-actuation
            // read 0 here; bench/tests/agreement.rs checks them on the real clock.
        }
        // Every frame of the period, received and sent, stamped with the period and its time.
        while let Some(f) = frames.receive().unwrap() {
            assert_eq!(f.period, k, "frame {} handed in its own period", f.seq);
            assert_eq!(f.t_ns, now, "the fake clock's time");
            frame_seqs.push(f.seq);
            let frame = if f.rtr == 1 {
                CanFrame::new_remote(drivers::CanId::Standard(f.id as u16), f.dlc)
            } else {
                CanFrame::new_data(
                    drivers::CanId::Standard(f.id as u16),
                    &f.data[..f.dlc as usize],
                )
            }
            .unwrap();
            match FrameDirection::try_from(f.direction).unwrap() {
                FrameDirection::Rx => rx += 1,
                FrameDirection::Tx => {
                    tx += 1;
                    let map = drivers::NodeMap::default();
                    if let Ok(Message::SetInputTorque { .. }) = Message::decode(&frame, &map) {
                        torques += 1;
                    }
                }
            }
        }
    }
    // The arm on start waits for the 500 ms listening window, arming for the drives' answer.
    assert!(
        modes[..500].iter().all(|m| *m == Mode::Init),
        "listened first"
    );
    assert!(
        modes[600..2000].iter().all(|m| *m == Mode::Running),
        "the loop ran"
    );
    assert_eq!(
        *modes.last().unwrap(),
        Mode::Fault,
        "and faulted on the silent IMU"
    );
    assert_eq!(
        causes,
        [
            Cause::Arm.code(),
            Cause::Armed.code(),
            Cause::LeaseExpired.code(),
            Cause::SensorStale.code(),
            Cause::ForeignController.code()
        ],
        "Init→Arming→Running, the lease's expiry, →Fault and the foreign controller went out as events"
    );
    assert_eq!(lp.mode(), Mode::Fault);
    assert!(
        published >= 2900,
        "states reached the subscriber: {published}"
    );
    assert_eq!(allocations, 0, "the cycle allocated {allocations} times");
    assert_eq!(
        EVENTS.load(Ordering::Relaxed),
        events_before,
        "the cycle logged through tracing"
    );
    assert_eq!((sink.lost, publishers.lost), (0, 0));
    assert_eq!(sink.frame_drops.get(), 0);
    // Every frame reached the frames subscriber, numbered without a gap.
    let counters = lp.stats().counters;
    assert_eq!((rx, tx), (counters.frames_in, counters.frames_out));
    // Six frames a period, five once the pitch is silent, the foreign command, and every
    // 25th period the two drives' four telemetry messages.
    assert_eq!(rx, 2000 * 6 + 1000 * 5 + 1 + 120 * 8);
    // One receive and one write per period, whatever the period had to do.
    let bus = lp.bus();
    assert_eq!(bus.batch_calls, [3000, 3000], "batch calls (receive, send)");
    assert_eq!(bus.single_calls, 0, "one-frame bus calls outside a batch");
    // The health sample went out every 50 ms with what the drives reported.
    let mut health = Vec::new();
    while let Some(h) = healths.receive().unwrap() {
        health.push(*h);
    }
    assert!(
        (55..=61).contains(&health.len()),
        "{} health samples",
        health.len()
    );
    let last = health.last().unwrap();
    assert!((last.battery_v - 24.0).abs() < 1e-3, "{last:?}");
    assert_eq!(last.drives[1].motor_temp_c, 40.0);
    assert_eq!(last.level, ipc_types::HealthLevel::Ok.code());
    assert!(torques >= 2 * 1400, "torques {torques}");
    assert_eq!(frame_seqs, (0..rx + tx).collect::<Vec<_>>());
    // The loop's own statistics hold exactly the timing it was given.
    let stats = lp.stats();
    assert_eq!(stats.wake_latency.buckets, wake_histogram);
    assert_eq!(stats.overruns, missed_total);
    assert_eq!(stats.compute.count, 3000);
}
