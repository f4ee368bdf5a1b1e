//! The daemon's iceoryx2 side: the loop's [`Sink`] over shared-memory publishers, loop
//! statistics as a payload, and the command service's validation.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use ipc_types::services::{create_topic, Svc};
use ipc_types::{
    Cause, CommandKind, CommandRequest, CommandResponse, EventSample, FixedText, FrameSample,
    HealthSample, IpcError, LatencySummary, LoopStatsSample, Mode, ObserverSample, ServiceNames,
    StateSample, Text, Topic,
};

use control::{ControlOutput, Measurement, RefSample};

use crate::config::ReferenceConfig;
use crate::control_loop::{CycleOutcome, Input, Sink};
use crate::loop_stats::{DurationStats, LoopStats};
use crate::safety::{foreign_refusal, ForeignFrame, ForeignHeard, Request};

/// What the command thread knows of the loop: its mode and the last command frame for our
/// drives that another controller sent. The loop writes it after every cycle (plain atomic
/// stores, nothing that allocates or blocks); a command reads it when it comes in. The two
/// words of the foreign frame may be read from different frames: they only make a sentence.
#[derive(Debug)]
pub struct LoopStatus {
    mode: AtomicU8,
    /// [`Cause`] codes of what health forbids now (0: nothing): arming, and tracking.
    arm_blocked: AtomicU8,
    tracking_blocked: AtomicU8,
    /// The velocity lease ran out and the reference is still coming to rest.
    lease_blocks: AtomicBool,
    /// CLOCK_MONOTONIC of the last foreign frame, ns; 0 for none.
    foreign_at_ns: AtomicU64,
    foreign_frame: AtomicU32,
    foreign_quiet_ns: u64,
}

impl LoopStatus {
    /// A loop in Init that has heard nobody; arming is refused within `foreign_quiet_ns` of a
    /// foreign frame.
    pub fn new(foreign_quiet_ns: u64) -> Self {
        Self {
            mode: AtomicU8::new(Mode::Init.code()),
            arm_blocked: AtomicU8::new(0),
            tracking_blocked: AtomicU8::new(0),
            lease_blocks: AtomicBool::new(false),
            foreign_at_ns: AtomicU64::new(0),
            foreign_frame: AtomicU32::new(0),
            foreign_quiet_ns,
        }
    }

    /// Called by the loop after each cycle.
    pub fn publish(&self, outcome: &CycleOutcome) {
        self.mode.store(outcome.mode.code(), Ordering::Relaxed);
        let code = |c: Option<Cause>| c.map_or(0, Cause::code);
        self.arm_blocked
            .store(code(outcome.arm_blocked), Ordering::Relaxed);
        self.tracking_blocked
            .store(code(outcome.tracking_blocked), Ordering::Relaxed);
        self.lease_blocks
            .store(outcome.lease_blocks, Ordering::Relaxed);
        if let Some(heard) = outcome.foreign {
            self.foreign_frame
                .store(heard.frame.pack(), Ordering::Relaxed);
            self.foreign_at_ns
                .store(heard.at_ns.max(1), Ordering::Release);
        }
    }

    pub fn mode(&self) -> Mode {
        Mode::try_from(self.mode.load(Ordering::Relaxed)).unwrap_or(Mode::Init)
    }

    /// Why an arm would be refused at `now_ns` (the loop's clock), if it would: another
    /// controller heard, or the battery or a temperature past its limit.
    pub fn arm_refusal(&self, now_ns: u64) -> Option<Text> {
        if let Some(cause) = blocked(&self.arm_blocked) {
            return Some(health_refusal("arm", cause));
        }
        let at_ns = self.foreign_at_ns.load(Ordering::Acquire);
        let frame = ForeignFrame::unpack(self.foreign_frame.load(Ordering::Relaxed))?;
        let heard = (at_ns != 0).then_some(ForeignHeard { frame, at_ns });
        foreign_refusal(heard, now_ns, self.foreign_quiet_ns)
    }

    /// Why the velocity command (v, ω) would be refused: tracking stopped for the robot's
    /// health, or motion that may start again only from rest after its lease ran out (a zero
    /// velocity asks for nothing more than what happens, and is let through).
    pub fn velocity_refusal(&self, v: f64, omega: f64) -> Option<Text> {
        if let Some(cause) = blocked(&self.tracking_blocked) {
            return Some(health_refusal("velocity command", cause));
        }
        let moving = v != 0.0 || omega != 0.0;
        (moving && self.lease_blocks.load(Ordering::Relaxed)).then(|| {
            Text::new("velocity lease expired: coming to rest; commands resume once at rest")
        })
    }
}

fn blocked(code: &AtomicU8) -> Option<Cause> {
    match code.load(Ordering::Relaxed) {
        0 => None,
        c => Cause::try_from(c).ok(),
    }
}

/// The reply's sentence; the loop's event on the health service has the figures.
fn health_refusal(what: &str, cause: Cause) -> Text {
    let why = match cause {
        Cause::LowBattery => "the battery is low",
        Cause::OverTemperature => "a drive is over its maximum temperature",
        Cause::TelemetryStale => "drive telemetry is missing",
        _ => "the robot's health does not allow it",
    };
    let mut t = Text::empty();
    let _ = std::fmt::Write::write_fmt(&mut t, format_args!("{what} refused: {why} ({cause})"));
    t
}

/// Creates the publisher of topic `T`.
pub fn publisher<T: Topic>(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    create_topic::<T>(node, names)?
        .publisher_builder()
        .create()
        .map_err(|e| IpcError::Port {
            service: T::service_name(names),
            detail: format!("{e:?}"),
        })
}

/// Copies `value` into a loaned shared-memory sample and sends it. A failure (no subscriber
/// slot, a subscriber gone) costs the sample, never the loop.
fn publish<T: Topic>(p: &Publisher<Svc, T, ()>, value: &T) -> bool {
    match p.loan_uninit() {
        Ok(sample) => sample.write_payload(*value).send().is_ok(),
        Err(_) => false,
    }
}

/// Samples the real-time thread can hold before the publisher thread takes them (1 s at 1 kHz).
pub const RING_CAPACITY: usize = 1024;
/// Frames the real-time thread can hold before the publisher thread takes them: about 1.3 s at
/// 1 kHz and 6 frames a period, like the state ring's second.
pub const FRAME_RING_CAPACITY: usize = 8192;

/// Frames dropped because the frame ring was full, shared by the loop's side (which counts)
/// and the publisher thread (which reports the count when it stops).
#[derive(Debug, Clone, Default)]
pub struct FrameDrops(Arc<AtomicU64>);

impl FrameDrops {
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// The real-time side of publishing: wait-free single-producer rings, no allocation, no
/// system call. iceoryx2 allocates a small shared-state object for every sample it loans, so
/// the loans happen on the publisher thread ([`Publishers::pump`]), never in the cycle.
pub struct RingSink {
    state: rtrb::Producer<StateSample>,
    observer: rtrb::Producer<ObserverSample>,
    events: rtrb::Producer<EventSample>,
    frames: rtrb::Producer<FrameSample>,
    health: rtrb::Producer<HealthSample>,
    /// Samples lost because a ring was full (the publisher thread fell behind); frames are
    /// counted apart, in [`RingSink::frame_drops`].
    pub lost: u64,
    pub frame_drops: FrameDrops,
}

impl Sink for RingSink {
    fn state(&mut self, sample: &StateSample) {
        self.lost += self.state.push(*sample).is_err() as u64;
    }

    fn observer(&mut self, sample: &ObserverSample) {
        self.lost += self.observer.push(*sample).is_err() as u64;
    }

    fn event(&mut self, sample: &EventSample) {
        self.lost += self.events.push(*sample).is_err() as u64;
    }

    fn health(&mut self, sample: &HealthSample) {
        self.lost += self.health.push(*sample).is_err() as u64;
    }

    fn frame(&mut self, sample: &FrameSample) {
        if self.frames.push(*sample).is_err() {
            self.frame_drops.0.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The non-real-time side: drains the rings into iceoryx2.
pub struct Publishers {
    state_rx: rtrb::Consumer<StateSample>,
    observer_rx: rtrb::Consumer<ObserverSample>,
    events_rx: rtrb::Consumer<EventSample>,
    frames_rx: rtrb::Consumer<FrameSample>,
    health_rx: rtrb::Consumer<HealthSample>,
    state: Publisher<Svc, StateSample, ()>,
    observer: Publisher<Svc, ObserverSample, ()>,
    events: Publisher<Svc, EventSample, ()>,
    frames: Publisher<Svc, FrameSample, ()>,
    health: Publisher<Svc, HealthSample, ()>,
    /// The frames service, asked whether anyone subscribes.
    frames_service: ipc_types::services::TopicFactory<FrameSample>,
    /// Samples iceoryx2 refused.
    pub lost: u64,
    /// Frames the loop's side dropped on a full frame ring.
    pub frame_drops: FrameDrops,
    pumps: u64,
}

/// The rings between the loop and the publishers, and the publishers themselves.
pub fn publishing(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<(RingSink, Publishers), IpcError> {
    let (state_tx, state_rx) = rtrb::RingBuffer::new(RING_CAPACITY);
    let (observer_tx, observer_rx) = rtrb::RingBuffer::new(RING_CAPACITY);
    let (events_tx, events_rx) = rtrb::RingBuffer::new(64);
    let (frames_tx, frames_rx) = rtrb::RingBuffer::new(FRAME_RING_CAPACITY);
    // A few tens a second: 64 is seconds of a stalled publisher.
    let (health_tx, health_rx) = rtrb::RingBuffer::new(64);
    let frame_drops = FrameDrops::default();
    Ok((
        RingSink {
            state: state_tx,
            observer: observer_tx,
            events: events_tx,
            frames: frames_tx,
            health: health_tx,
            lost: 0,
            frame_drops: frame_drops.clone(),
        },
        Publishers {
            state_rx,
            observer_rx,
            events_rx,
            frames_rx,
            health_rx,
            state: publisher(node, names)?,
            observer: publisher(node, names)?,
            events: publisher(node, names)?,
            frames: publisher(node, names)?,
            health: publisher(node, names)?,
            frames_service: create_topic::<FrameSample>(node, names)?,
            lost: 0,
            frame_drops,
            pumps: 0,
        },
    ))
}

impl Publishers {
    /// Publishes everything the loop has produced; each event is also handed to `on_event`
    /// (the log). Returns how many samples were moved.
    pub fn pump(&mut self, mut on_event: impl FnMut(&EventSample)) -> usize {
        let mut moved = 0;
        while let Ok(s) = self.state_rx.pop() {
            self.lost += !publish(&self.state, &s) as u64;
            moved += 1;
        }
        while let Ok(s) = self.observer_rx.pop() {
            self.lost += !publish(&self.observer, &s) as u64;
            moved += 1;
        }
        while let Ok(h) = self.health_rx.pop() {
            self.lost += !publish(&self.health, &h) as u64;
            moved += 1;
        }
        while let Ok(e) = self.events_rx.pop() {
            self.lost += !publish(&self.events, &e) as u64;
            on_event(&e);
            moved += 1;
        }
        // Some six frames a period: published only while someone subscribes (a logger), so
        // that a daemon nobody records spends nothing on them off its real-time thread either.
        let recorded = {
            use iceoryx2::service::port_factory::PortFactory;
            self.frames_service.dynamic_config().number_of_subscribers() > 0
        };
        while let Ok(f) = self.frames_rx.pop() {
            if recorded {
                self.lost += !publish(&self.frames, &f) as u64;
            }
            moved += 1;
        }
        // iceoryx2 delivers a service's history to a new subscriber when the publisher updates
        // its connections, which sending does; events are rare, so a monitor attached after
        // the last transition would otherwise not see it.
        self.pumps += 1;
        if self.pumps.is_multiple_of(50) {
            let _ = self.events.update_connections();
        }
        moved
    }
}

fn summary(d: &DurationStats) -> LatencySummary {
    LatencySummary {
        count: d.count,
        min_ns: d.min().unwrap_or(0),
        mean_ns: d.mean_ns().map_or(0, |m| m.round() as u64),
        max_ns: d.max().unwrap_or(0),
        histogram: d.buckets,
    }
}

/// The loop statistics as published.
pub fn stats_sample(seq: u64, t_ns: u64, s: &LoopStats) -> LoopStatsSample {
    LoopStatsSample {
        seq,
        t_ns,
        period_ns: s.period_ns,
        cycles: s.cycles,
        overruns: s.overruns,
        wakeup: summary(&s.wake_latency),
        compute: summary(&s.compute),
        sense_to_act: summary(&s.sensor_to_actuation),
        frames_in: s.counters.frames_in,
        frames_out: s.counters.frames_out,
        bus_errors: s.counters.bus_errors,
        drops: s.counters.drops,
        enobufs: s.counters.enobufs,
        decode_errors: s.counters.decode_errors,
        stale_events: s.counters.stale_sensor_events,
    }
}

fn reply(accepted: bool, mode: Mode, reason: &str) -> CommandResponse {
    CommandResponse {
        accepted: accepted as u8,
        mode: mode.code(),
        reserved: [0; 6],
        reason: FixedText::new(reason),
    }
}

fn rejected(mode: Mode, reason: std::fmt::Arguments<'_>) -> (CommandResponse, Option<Input>) {
    let mut text = Text::empty();
    let _ = std::fmt::Write::write_fmt(&mut text, reason);
    (reply(false, mode, text.as_str()), None)
}

/// Decides on a command in `mode`: the answer, and what to hand to the loop if accepted.
/// Out-of-bounds and out-of-place requests are rejected with the reason; the loop never sees
/// them. `arm_refusal` is why the loop would refuse an arm now (another controller heard).
pub fn decide(
    req: &CommandRequest,
    mode: Mode,
    arm_refusal: Option<Text>,
    velocity_refusal: Option<Text>,
    bounds: &ReferenceConfig,
) -> (CommandResponse, Option<Input>) {
    let kind = match CommandKind::try_from(req.kind) {
        Ok(kind) => kind,
        Err(e) => return rejected(mode, format_args!("{e}")),
    };
    if mode == Mode::Stopping {
        return rejected(mode, format_args!("the daemon is stopping"));
    }
    match kind {
        CommandKind::Arm => match (mode, arm_refusal) {
            (Mode::Init | Mode::Fault | Mode::Disarmed, Some(why)) => {
                (reply(false, mode, why.as_str()), None)
            }
            (Mode::Init | Mode::Fault | Mode::Disarmed, None) => (
                reply(true, mode, "arming"),
                Some(Input::Request(Request::Arm)),
            ),
            _ => rejected(mode, format_args!("cannot arm while {mode}")),
        },
        CommandKind::Disarm => match mode {
            Mode::Arming | Mode::Running | Mode::Fault => (
                reply(true, mode, "disarming"),
                Some(Input::Request(Request::Disarm)),
            ),
            _ => rejected(mode, format_args!("nothing to disarm while {mode}")),
        },
        CommandKind::EStop => (
            reply(true, mode, "e-stop"),
            Some(Input::Request(Request::EStop)),
        ),
        CommandKind::SetVelocity => {
            let (v, omega) = (req.v, req.omega);
            if !v.is_finite() || !omega.is_finite() {
                return rejected(mode, format_args!("v = {v}, omega = {omega}: not finite"));
            }
            if v.abs() > bounds.max_speed_m_s {
                return rejected(
                    mode,
                    format_args!(
                        "v = {v} m/s exceeds reference.max_speed_m_s = {}",
                        bounds.max_speed_m_s
                    ),
                );
            }
            if omega.abs() > bounds.max_yaw_rate_rad_s {
                return rejected(
                    mode,
                    format_args!(
                        "omega = {omega} rad/s exceeds reference.max_yaw_rate_rad_s = {}",
                        bounds.max_yaw_rate_rad_s
                    ),
                );
            }
            if mode != Mode::Running {
                return rejected(mode, format_args!("not running ({mode}): arm first"));
            }
            if let Some(why) = velocity_refusal {
                return (reply(false, mode, why.as_str()), None);
            }
            (
                reply(true, mode, "reference velocity set"),
                Some(Input::SetVelocity { v, omega }),
            )
        }
    }
}

/// The state sample of a period from what was measured: the one place where the loop's
/// [`Measurement`] becomes [`StateSample`] fields. Reference, controller and timing fields stay
/// zero until [`record_control`] and the loop's timing fill them.
pub fn measured_state(seq: u64, t_ns: u64, m: &Measurement) -> StateSample {
    StateSample {
        seq,
        t_ns,
        x_world: m.pose.x,
        y_world: m.pose.y,
        delta: m.pose.delta,
        v: m.v,
        theta: m.theta,
        theta_dot: m.theta_dot,
        omega: m.omega,
        ..Default::default()
    }
}

/// Writes a period's reference (`r`, `t_ref` s after it started) and the controller's output
/// into the state and observer samples: the one place where [`ControlOutput`] becomes payload
/// fields. Plain stores, nothing allocated: it runs in the control cycle.
pub fn record_control(
    sample: &mut StateSample,
    observer: &mut ObserverSample,
    t_ref: f64,
    r: &RefSample,
    out: &ControlOutput,
) {
    sample.t_ref = t_ref;
    sample.x_ref = r.pose.x;
    sample.y_ref = r.pose.y;
    sample.delta_ref = r.pose.delta;
    sample.v_ref = r.v;
    sample.omega_ref = r.omega;
    sample.x_e = out.error.x_e;
    sample.y_e = out.error.y_e;
    sample.delta_e = out.error.delta_e;
    sample.v_c = out.command.v_c;
    sample.omega_c = out.command.omega_c;
    sample.vc_dot = out.vc_dot;
    sample.omega_c_dot = out.command.omega_c_dot;
    sample.sigma = out.sigma;
    sample.s = out.s;
    sample.c_theta = out.applied.c_theta;
    sample.c_delta = out.applied.c_delta;
    sample.tau_right = out.wheels.right;
    sample.tau_left = out.wheels.left;
    sample.saturated = out.wheels.saturated as u8;
    observer.d_hat = out.estimate.d_hat;
    observer.d_dot_hat = out.estimate.d_dot_hat;
}

#[cfg(test)]
mod tests;
