//! One period of the real-time loop (docs/daemon.md, "One period"): drain received frames (non-blocking) → check
//! freshness and faults → estimate → control → write torques → publish. Generic over the bus,
//! the clock and where the samples go, so tests drive it with a fake clock and a recorder.
//!
//! Nothing here allocates, logs or blocks: the bus is non-blocking, publishing is a copy into
//! shared memory, transitions and every frame received or sent are handed to the caller as
//! fixed-size samples.

use control::{Controller, Measurement, Pose, Reference};
use drivers::{
    AxisState, BusState, CanBus, CanFrame, ControlMode, ImuMounting, InputMode, Message, NodeMap,
    Wheel, WheelDrive,
};
use ipc_types::{
    Cause, EventSample, FrameDirection, HealthSample, Mode, ObserverSample, StateSample, Text,
};

use crate::health::{DriveTelemetry, Health, HealthLimits};
use crate::ipc::{measured_state, record_control};
use crate::loop_stats::LoopStats;
use crate::odometry::{Odometry, WheelReading};
use crate::rt::{Clock, Tick};
use crate::safety::{DriveStatus, ForeignFrame, ForeignHeard, Observation, Safety, Thresholds};

mod bus_io;
mod health_io;
mod input;
mod lease;

use bus_io::Outbox;
pub use bus_io::MAX_FRAMES_OUT;

pub use input::Input;
pub use lease::{Lease, Verdict};

/// At most this many frames are taken from the bus per period, so that a flood cannot stretch
/// a cycle; the rest wait for the next period.
pub const MAX_FRAMES_PER_CYCLE: usize = 64;

/// Where the loop's samples go: iceoryx2 publishers in the daemon, a recorder in tests.
pub trait Sink {
    fn state(&mut self, sample: &StateSample);
    fn observer(&mut self, sample: &ObserverSample);
    fn event(&mut self, sample: &EventSample);
    /// The robot's health, every `health.publish_interval_ms`.
    fn health(&mut self, sample: &HealthSample);
    /// Every frame the loop takes off the bus or writes to it, as it happens.
    fn frame(&mut self, sample: &ipc_types::FrameSample);
}

/// Everything the loop needs, built once from the configuration.
#[derive(Debug, Clone)]
pub struct LoopSetup {
    pub period_ns: u64,
    pub thresholds: Thresholds,
    pub nodes: NodeMap,
    /// Right and left wheel drive conversions, and the IMU's.
    pub wheels: [WheelDrive; 2],
    pub imu: ImuMounting,
    pub controller: Controller,
    /// The reference as it starts when the robot is armed (in the odometry frame, which
    /// restarts at the origin on arming).
    pub reference: Reference,
    pub wheel_radius: f64,
    pub wheel_distance: f64,
    /// Battery, temperature and motor limits (`[health]`).
    pub health: HealthLimits,
    /// How fast the reference comes to rest when tracking stops: m/s², rad/s².
    pub stop_decel: (f64, f64),
    /// How long a velocity command holds, ns, and how fast it is reached: m/s², rad/s².
    pub velocity_lease_ns: u64,
    pub command_accel: (f64, f64),
}

/// Latest sensor values and when they arrived.
#[derive(Debug, Clone, Copy, Default)]
struct Sensors {
    last_ns: [Option<u64>; 4],
    theta: f64,
    theta_dot: f64,
    yaw_rate: f64,
    wheels: [WheelReading; 2],
}

/// What one cycle did, for the caller's bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutcome {
    pub mode: Mode,
    /// The loop has finished stopping; the caller should end the thread.
    pub exit: bool,
    /// The last command frame for our drives that this loop did not send (the command thread
    /// refuses arming with it).
    pub foreign: Option<ForeignHeard>,
    /// What the robot's health forbids now: arming, and tracking (velocity commands).
    pub arm_blocked: Option<Cause>,
    pub tracking_blocked: Option<Cause>,
    /// The velocity lease ran out and the reference is still coming to rest: non-zero velocity
    /// commands are refused.
    pub lease_blocks: bool,
}

/// The loop's state across periods.
pub struct ControlLoop<B: CanBus> {
    bus: B,
    setup: LoopSetup,
    controller: Controller,
    reference: Reference,
    odometry: Odometry,
    safety: Safety,
    lease: Lease,
    sensors: Sensors,
    drives: [DriveStatus; 2],
    stats: LoopStats,
    seq: u64,
    event_seq: u64,
    /// Frames handed to the sink so far (the frame samples' `seq`).
    frame_seq: u64,
    h: f64,
    /// Bus error counters at the end of the previous period.
    errors_seen: u64,
    /// When the drives were last told their controller mode.
    mode_sent_ns: u64,
    health: Health,
    /// Right and left drive's telemetry as last received.
    telemetry: [DriveTelemetry; 2],
    /// When each drive's telemetry message was last asked for, and where the asking resumes.
    requested_ns: [[u64; 4]; 2],
    request_cursor: usize,
    version_asked: bool,
    health_published_ns: Option<u64>,
    health_seq: u64,
    /// The previous period's wake-up: the start of this period's step.
    prev_woke_ns: Option<u64>,
    /// The previous period tracked: the reference moves on over the time since, at this
    /// period's start (then the time it really took is known).
    reference_moving: bool,
    /// The period's received frames, as one batch.
    rx: [CanFrame; MAX_FRAMES_PER_CYCLE],
    outbox: Outbox,
}

/// While running, the drives are reminded of their controller mode this often: the heartbeat
/// reports the axis state but not the controller mode, so a lost Set_Controller_Mode would
/// otherwise leave an axis in closed loop that ignores the torque set-points.
pub const MODE_REFRESH_NS: u64 = 100_000_000;

/// Whether `m` is a sensor reading the loop uses (the IMU's pitch and yaw frames, a wheel
/// encoder of ours): its arrival starts the sensor-to-actuation time.
pub fn is_sensor_reading(m: &Message, nodes: &NodeMap) -> bool {
    match m {
        Message::ImuPitch { .. } | Message::ImuYaw { .. } => true,
        Message::EncoderEstimates { node, .. } => nodes.wheel(*node).is_some(),
        _ => false,
    }
}

/// Right 0, left 1: the order of every per-wheel array.
pub(crate) fn wheel_index(w: Wheel) -> usize {
    match w {
        Wheel::Right => 0,
        Wheel::Left => 1,
    }
}

impl<B: CanBus> ControlLoop<B> {
    pub fn new(bus: B, setup: LoopSetup) -> Self {
        let stats = LoopStats::new(setup.period_ns);
        Self {
            bus,
            controller: setup.controller.clone(),
            reference: setup.reference.clone(),
            odometry: Odometry::new(setup.wheel_radius, setup.wheel_distance),
            safety: Safety::new(setup.thresholds),
            lease: Lease::new(setup.velocity_lease_ns),
            sensors: Sensors::default(),
            drives: [DriveStatus::default(); 2],
            stats,
            seq: 0,
            event_seq: 0,
            frame_seq: 0,
            h: setup.period_ns as f64 * 1e-9,
            errors_seen: 0,
            mode_sent_ns: 0,
            health: Health::new(setup.health),
            telemetry: [DriveTelemetry::default(); 2],
            requested_ns: [[0; 4]; 2],
            request_cursor: 0,
            version_asked: false,
            health_published_ns: None,
            health_seq: 0,
            prev_woke_ns: None,
            reference_moving: false,
            rx: [CanFrame::EMPTY; MAX_FRAMES_PER_CYCLE],
            outbox: Outbox::new(),
            setup,
        }
    }

    pub fn mode(&self) -> Mode {
        self.safety.mode()
    }

    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    pub fn bus(&self) -> &B {
        &self.bus
    }

    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// Takes what arrived; returns when the last sensor frame was taken off the bus this period,
    /// and the last foreign command frame.
    fn drain(
        &mut self,
        now: u64,
        clock: &impl Clock,
        sink: &mut impl Sink,
    ) -> (Option<u64>, Option<ForeignFrame>) {
        let mut last_sensor = None;
        let mut foreign = None;
        // One call for the period's frames (one recvmmsg on SocketCAN); a failure is counted by
        // the back-end and the safety check sees the error count.
        let taken = self.bus.recv_batch(&mut self.rx).unwrap_or(0);
        for k in 0..taken {
            let frame = self.rx[k];
            self.stats.counters.frames_in += 1;
            // One clock read per frame: the log's receive time and a sensor's arrival time.
            let taken_ns = clock.now();
            self.hand_frame(FrameDirection::Rx, &frame, taken_ns, sink);
            let message = match Message::decode(&frame, &self.setup.nodes) {
                Ok(m) => m,
                Err(_) => {
                    self.stats.counters.decode_errors += 1;
                    continue;
                }
            };
            if let Some(f) = ForeignFrame::of(&message, frame.id().raw() as u16) {
                foreign = Some(f);
                continue;
            }
            if is_sensor_reading(&message, &self.setup.nodes) {
                last_sensor = Some(taken_ns);
            }
            if let Some(wheel) = message.node().and_then(|n| self.setup.nodes.wheel(n)) {
                if self.telemetry[wheel_index(wheel)].take(&message, now) {
                    continue;
                }
            }
            let s = &mut self.sensors;
            match message {
                Message::ImuPitch {
                    pitch_rad,
                    pitch_rate_rad_s,
                } => {
                    s.theta = self.setup.imu.pitch(pitch_rad);
                    s.theta_dot = self.setup.imu.pitch(pitch_rate_rad_s);
                    s.last_ns[0] = Some(now);
                }
                Message::ImuYaw { yaw_rate_rad_s, .. } => {
                    s.yaw_rate = self.setup.imu.yaw(yaw_rate_rad_s);
                    s.last_ns[1] = Some(now);
                }
                Message::EncoderEstimates {
                    node,
                    pos_turns,
                    vel_turns_s,
                } => {
                    if let Some(wheel) = self.setup.nodes.wheel(node) {
                        let i = wheel_index(wheel);
                        let drive = &self.setup.wheels[i];
                        s.wheels[i] = WheelReading {
                            angle_rad: drive.motor_turns_to_wheel_rad(pos_turns) as f64,
                            rate_rad_s: drive.motor_vel_to_wheel_rad_s(vel_turns_s) as f64,
                        };
                        s.last_ns[2 + i] = Some(now);
                    }
                }
                Message::Heartbeat {
                    node,
                    axis_error,
                    axis_state,
                    ..
                } => {
                    if let Some(wheel) = self.setup.nodes.wheel(node) {
                        self.drives[wheel_index(wheel)] = DriveStatus {
                            last_heartbeat_ns: Some(now),
                            closed_loop: axis_state == AxisState::ClosedLoopControl,
                            axis_error,
                        };
                    }
                }
                // Answers to requests carry nothing the loop uses.
                _ => {}
            }
        }
        (last_sensor, foreign)
    }

    /// One period. `tick` is the timer's wake-up; `clock` times the work.
    pub fn cycle(
        &mut self,
        tick: &Tick,
        input: Option<Input>,
        clock: &impl Clock,
        sink: &mut impl Sink,
    ) -> CycleOutcome {
        let start = clock.now();
        let now = tick.woke_ns;
        self.stats.record_tick(tick);
        // The step this period really had, judged as the controller will integrate it.
        let timing = control::period_timing(
            self.prev_woke_ns,
            now,
            self.setup.period_ns,
            self.controller.period(),
        );
        // The time that passed, unbounded, in the loop's own unit (period_ns · 1e-9), for
        // odometry and the reference: on the grid it is their nominal step bit for bit, as
        // recordings replay.
        let wall_dt =
            control::period_timing(self.prev_woke_ns, now, self.setup.period_ns, self.h).wall_dt;
        self.prev_woke_ns = Some(now);
        self.stats.record_timing(&timing);
        if std::mem::take(&mut self.reference_moving) {
            self.reference.advance(wall_dt);
        }
        let (last_sensor, foreign) = self.drain(now, clock, sink);
        let (input_kind, input_v, input_omega) = Input::recorded(input);

        let s = self.sensors;
        let kin = self.odometry.update(
            s.wheels[0],
            s.wheels[1],
            s.theta,
            s.theta_dot,
            s.yaw_rate,
            wall_dt,
        );
        let m = Measurement {
            pose: kin.pose,
            v: kin.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: kin.omega,
        };
        let finite = [
            m.pose.x,
            m.pose.y,
            m.pose.delta,
            m.v,
            m.theta,
            m.theta_dot,
            m.omega,
        ]
        .iter()
        .all(|x| x.is_finite());
        let running = self.safety.mode() == Mode::Running;
        // A controlled stop idles the drives once the reference has stopped and so has the robot.
        let still = m.v.abs() < 0.05 && m.omega.abs() < 0.2;
        let at_rest = self.reference.is_stopping() && self.reference.at_rest() && still;
        let health = self.health.step(now, &self.telemetry, running, at_rest);
        let mut refused_velocity = false;
        let request = match input {
            Some(Input::Request(r)) => Some(r),
            // Tracking stopped for the robot's health: no new motion until it recovers.
            Some(Input::SetVelocity { .. }) if health.stop_tracking => {
                refused_velocity = true;
                None
            }
            Some(Input::SetVelocity { v, omega }) => {
                let at_rest = self.reference.at_rest();
                if self.lease.command(now, v, omega, at_rest) == Verdict::Take {
                    let (accel, yaw_accel) = self.setup.command_accel;
                    self.reference.command_velocity(v, omega, accel, yaw_accel);
                }
                None
            }
            None => None,
        };
        let bus_off = self.bus.state() == BusState::BusOff;
        let bus_errors = self.bus_errors_since_last();
        let observation = Observation {
            now_ns: now,
            sensor_last_ns: s.last_ns,
            drives: self.drives,
            theta: s.theta,
            measurement_finite: finite,
            bus_off,
            bus_errors,
            request,
            foreign,
            health: health.gate,
        };
        let mut decision = self.safety.step(&observation);
        if decision.transition.is_some_and(|t| t.to == Mode::Running) {
            // Balancing starts here: odometry at the origin, the reference at its start, the
            // observer at D̂ = 0.
            self.odometry.reset(Pose::default());
            self.reference = self.setup.reference.clone();
            self.controller.reset();
            self.lease.reset();
        }
        if decision
            .transition
            .is_some_and(|t| t.cause == Cause::SensorStale)
        {
            self.stats.counters.stale_sensor_events += 1;
        }

        // What the period was handed besides the frames, so that a replay can hand it again.
        let mut sample = measured_state(self.seq, now, &m);
        sample.input = input_kind.code();
        sample.input_v = input_v;
        sample.input_omega = input_omega;
        sample.bus_off = u8::from(bus_off);
        sample.bus_errors = u16::try_from(bus_errors).unwrap_or(u16::MAX);
        let mut observer = ObserverSample {
            seq: self.seq,
            t_ns: now,
            ..Default::default()
        };

        let mut lease_expired = None;
        if decision.control {
            if self.lease.expires(now) {
                let r = self.reference.sample();
                lease_expired = Some(self.lease.expiry_text(r.v, r.omega));
            }
            if health.stop_tracking || lease_expired.is_some() {
                let (decel, yaw_decel) = self.setup.stop_decel;
                self.reference.ramp_to_rest(decel, yaw_decel);
            }
            self.controller.set_torque_scale(health.torque_scale);
            let r = self.reference.sample();
            let out = self.controller.step_timed(&m, &r, timing.dt);
            if out.is_finite() {
                self.send_torques(out.wheels.right, out.wheels.left);
                record_control(&mut sample, &mut observer, self.reference.time(), &r, &out);
                self.reference_moving = true;
            } else {
                decision = self.safety.non_finite_output(now);
            }
        }
        if decision.zero_torque {
            self.send_torques(0.0, 0.0);
        }
        if decision.drives.arm {
            self.mode_sent_ns = now;
        } else if decision.control && now.saturating_sub(self.mode_sent_ns) >= MODE_REFRESH_NS {
            self.mode_sent_ns = now;
            for wheel in [Wheel::Right, Wheel::Left] {
                self.send(Message::SetControllerMode {
                    node: self.setup.nodes.node(wheel),
                    control_mode: ControlMode::TorqueControl,
                    input_mode: InputMode::Passthrough,
                });
            }
        }
        self.send_drive_commands(&decision);
        self.request_telemetry(now, decision.mode);
        self.flush(clock, sink);
        let written = clock.now();
        let compute_ns = written.saturating_sub(start);
        self.stats.record_compute(compute_ns);
        // From taking the period's newest sensor frame off the bus to the torque write.
        let sense_to_act_ns = last_sensor.map(|at| written.saturating_sub(at));
        if let Some(ns) = sense_to_act_ns {
            self.stats.record_sensor_to_actuation(ns);
        }
        // The same durations per period, so that a subscriber can check the histograms.
        let narrow = |ns: u64| u32::try_from(ns).unwrap_or(u32::MAX);
        sample.wake_latency_ns = narrow(tick.latency_ns);
        sample.compute_ns = narrow(compute_ns);
        sample.sense_to_act_ns = sense_to_act_ns.map_or(ipc_types::NO_SENSOR_FRAME, |ns| {
            narrow(ns).min(ipc_types::NO_SENSOR_FRAME - 1)
        });
        sample.missed_periods = narrow(tick.missed);
        sample.lease = self.lease.state().code();
        sample.lease_age_us = self.lease.age_us(now);
        sample.lease_ms = narrow(self.lease.lease_ns() / 1_000_000);

        sample.mode = decision.mode.code();
        sample.cause = self.safety.cause().code();
        sink.state(&sample);
        sink.observer(&observer);
        if let Some(t) = decision.transition {
            self.event(now, t.from, t.to, t.cause, t.detail, sink);
        }
        if let Some(detail) = lease_expired {
            let mode = decision.mode;
            self.event(now, mode, mode, Cause::LeaseExpired, detail, sink);
        }
        self.health_events(now, &health, refused_velocity, sink);
        self.publish_health(now, sink);
        self.seq += 1;
        CycleOutcome {
            mode: decision.mode,
            exit: decision.exit,
            foreign: self.safety.foreign_heard(),
            arm_blocked: health.gate.arm_refusal.map(|r| r.cause()),
            tracking_blocked: health.tracking_blocked,
            lease_blocks: self.lease.blocks(self.reference.at_rest()),
        }
    }

    /// One event on the events service, numbered: a transition, or a note in the present mode
    /// (`from == to`).
    fn event(
        &mut self,
        now: u64,
        from: Mode,
        to: Mode,
        cause: Cause,
        detail: Text,
        sink: &mut impl Sink,
    ) {
        sink.event(&EventSample {
            seq: self.event_seq,
            t_ns: now,
            from: from.code(),
            to: to.code(),
            cause: cause.code(),
            reserved: [0; 5],
            detail,
        });
        self.event_seq += 1;
    }
}
