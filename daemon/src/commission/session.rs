//! The bus side of commissioning, generic over [`CanBus`]: every frame taken off the bus and
//! decoded as the control loop decodes it (the configured wheels and IMU mounting applied),
//! waits that poll the stop flag and hear another controller, arming one axis with the control
//! loop's own message sequence, and the guard that leaves the drives idle: whatever ends a
//! [`Session`] (a return, an error, a panic), its `Drop` sends zero torque and Set_Axis_State
//! IDLE to both axes, and it waits for their heartbeats to say Idle unless that was confirmed.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use drivers::{AxisState, CanBus, ImuMounting, Message, NodeMap, RecvError, Wheel, WheelDrive};
use thiserror::Error;

use super::errors;
use super::judge::side;
use crate::control_loop::wheel_index;
use crate::safety::{arm_messages, ForeignFrame, CLEAR_SETTLE_NS};

/// Right, then left: the order of every per-wheel array.
pub const WHEELS: [Wheel; 2] = [Wheel::Right, Wheel::Left];

/// How often arming and idle commands are repeated until the heartbeat confirms them (the
/// control loop's `repeat_ns`).
pub const REPEAT: Duration = Duration::from_millis(100);
/// A heartbeat counts as the drive's answer to a command only this long after it
/// ([`CLEAR_SETTLE_NS`]).
pub const SETTLE: Duration = Duration::from_nanos(CLEAR_SETTLE_NS);
/// How long the end of a session waits for both heartbeats to report Idle.
pub const IDLE_CONFIRM: Duration = Duration::from_millis(1000);
/// The poll interval of every wait.
const POLL: Duration = Duration::from_millis(1);

/// Why a session stopped before its end.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Abort {
    /// SIGINT, SIGTERM, SIGHUP or SIGQUIT.
    #[error("interrupted")]
    Interrupted,
    /// Axis `.0` was told to go idle and its heartbeat did not confirm it: nothing else is
    /// armed or driven after this.
    #[error("the {} axis did not confirm Idle", side(*.0))]
    NotIdle(usize),
    /// A command frame for our drives that this process did not send.
    #[error("another controller on the bus: {0}")]
    Foreign(String),
    #[error("the bus failed: {0}")]
    Bus(#[from] RecvError),
}

/// A drive's last heartbeat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    pub at: Instant,
    pub state: AxisState,
    pub error: u32,
}

/// An encoder estimate in wheel units (rad, rad/s, forward positive as configured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    pub at: Instant,
    pub pos_rad: f64,
    pub vel_rad_s: f64,
}

/// What one drive said.
#[derive(Debug, Clone, Default)]
pub struct Drive {
    pub heartbeat: Option<Heartbeat>,
    pub encoder: Option<Encoder>,
    /// Get_Version's firmware bytes.
    pub firmware: Option<[u8; 4]>,
    /// While recording: every heartbeat's arrival, and the error bits of all of them.
    pub heartbeats: Vec<Instant>,
    pub errors: u32,
    /// While recording: every encoder estimate.
    pub encoders: Vec<Encoder>,
}

/// While recording: the IMU's frames, in the model's axes.
#[derive(Debug, Clone, Default)]
pub struct ImuLog {
    pub pitch_frames: usize,
    pub yaw_frames: usize,
    pub pitch: Vec<f64>,
    pub pitch_rate: Vec<f64>,
    pub yaw_rate: Vec<f64>,
}

/// The bus, what it said, and the guard that idles the drives.
pub struct Session<B: CanBus> {
    bus: B,
    nodes: NodeMap,
    wheels: [WheelDrive; 2],
    imu_mounting: ImuMounting,
    stop: Arc<AtomicBool>,
    pub drives: [Drive; 2],
    pub imu: ImuLog,
    recording: bool,
    /// Set once the end confirmed both drives idle.
    idle_confirmed: bool,
}

impl<B: CanBus> Session<B> {
    pub fn new(
        bus: B,
        nodes: NodeMap,
        wheels: [WheelDrive; 2],
        imu_mounting: ImuMounting,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            bus,
            nodes,
            wheels,
            imu_mounting,
            stop,
            drives: Default::default(),
            imu: ImuLog::default(),
            recording: false,
            idle_confirmed: false,
        }
    }

    /// Starts (clearing what was recorded) or stops recording heartbeats, encoders and IMU.
    pub fn record(&mut self, on: bool) {
        if on {
            for d in &mut self.drives {
                d.heartbeats.clear();
                d.encoders.clear();
                d.errors = 0;
            }
            self.imu = ImuLog::default();
        }
        self.recording = on;
    }

    fn index(&self, node: drivers::NodeId) -> Option<usize> {
        self.nodes.wheel(node).map(wheel_index)
    }

    /// Takes every frame off the bus. With `strict`, a stop request or another controller's
    /// frame aborts; the end of a session idles the drives without.
    fn take_frames(&mut self, strict: bool) -> Result<(), Abort> {
        if strict && self.stop.load(Ordering::Relaxed) {
            return Err(Abort::Interrupted);
        }
        loop {
            let frame = match self.bus.try_recv() {
                Ok(Some(f)) => f,
                Ok(None) => return Ok(()),
                Err(e) if strict => return Err(Abort::Bus(e)),
                Err(_) => return Ok(()),
            };
            let Ok(m) = Message::decode(&frame, &self.nodes) else {
                continue;
            };
            let now = Instant::now();
            if let Some(foreign) = ForeignFrame::of(&m, frame.id().raw() as u16) {
                if strict {
                    let mut text = String::new();
                    foreign.describe(&mut text);
                    return Err(Abort::Foreign(text));
                }
                continue;
            }
            self.take(m, now);
        }
    }

    fn take(&mut self, m: Message, now: Instant) {
        let recording = self.recording;
        match m {
            Message::Heartbeat {
                node,
                axis_error,
                axis_state,
                ..
            } => {
                let Some(i) = self.index(node) else { return };
                let d = &mut self.drives[i];
                d.heartbeat = Some(Heartbeat {
                    at: now,
                    state: axis_state,
                    error: axis_error,
                });
                if recording {
                    d.heartbeats.push(now);
                    d.errors |= axis_error;
                }
            }
            Message::EncoderEstimates {
                node,
                pos_turns,
                vel_turns_s,
            } => {
                let Some(i) = self.index(node) else { return };
                let w = &self.wheels[i];
                let e = Encoder {
                    at: now,
                    pos_rad: f64::from(w.motor_turns_to_wheel_rad(pos_turns)),
                    vel_rad_s: f64::from(w.motor_vel_to_wheel_rad_s(vel_turns_s)),
                };
                let d = &mut self.drives[i];
                d.encoder = Some(e);
                if recording {
                    d.encoders.push(e);
                }
            }
            Message::Version { node, fw, .. } => {
                if let Some(i) = self.index(node) {
                    self.drives[i].firmware = Some(fw);
                }
            }
            Message::ImuPitch {
                pitch_rad,
                pitch_rate_rad_s,
            } if recording => {
                self.imu.pitch_frames += 1;
                self.imu.pitch.push(self.imu_mounting.pitch(pitch_rad));
                self.imu
                    .pitch_rate
                    .push(self.imu_mounting.pitch(pitch_rate_rad_s));
            }
            Message::ImuYaw { yaw_rate_rad_s, .. } if recording => {
                self.imu.yaw_frames += 1;
                self.imu
                    .yaw_rate
                    .push(self.imu_mounting.yaw(yaw_rate_rad_s));
            }
            _ => {}
        }
    }

    /// Takes the frames waiting; aborts on a stop request, another controller, a bus failure.
    pub fn pump(&mut self) -> Result<(), Abort> {
        self.take_frames(true)
    }

    /// Waits until `done` holds (true) or `timeout` has passed (false), taking frames.
    pub fn wait_until(
        &mut self,
        timeout: Duration,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<bool, Abort> {
        let until = Instant::now() + timeout;
        loop {
            self.pump()?;
            if done(self) {
                return Ok(true);
            }
            if Instant::now() >= until {
                return Ok(false);
            }
            std::thread::sleep(POLL);
        }
    }

    /// Waits `duration`, taking frames.
    pub fn wait(&mut self, duration: Duration) -> Result<(), Abort> {
        self.wait_until(duration, |_| false).map(|_| ())
    }

    /// Sends one message. A full transmit queue loses it (the next repeat goes out); the
    /// drives' heartbeats are what confirms anything.
    pub fn send(&mut self, m: Message) {
        if let Err(e) = self.bus.send(&m.encode()) {
            tracing::debug!(error = %e, "send failed");
        }
    }

    /// The node of wheel `i`.
    pub fn node(&self, i: usize) -> drivers::NodeId {
        self.nodes.node(WHEELS[i])
    }

    /// Asks both drives for Get_Version (RTR).
    pub fn request_versions(&mut self) {
        for w in WHEELS {
            let node = self.nodes.node(w);
            self.send(Message::GetVersion { node });
        }
    }

    /// `wheel_nm` at the wheel (forward positive), converted as the control loop converts it.
    pub fn torque(&mut self, i: usize, wheel_nm: f64) {
        let torque_nm = self.wheels[i].wheel_nm_to_motor_nm(wheel_nm as f32);
        let node = self.node(i);
        self.send(Message::SetInputTorque { node, torque_nm });
    }

    /// The control loop's arming sequence for one axis ([`arm_messages`]).
    pub fn send_arm(&mut self, i: usize) {
        for m in arm_messages(self.node(i)) {
            self.send(m);
        }
    }

    /// Arms axis `i` alone: the arming sequence every [`REPEAT`] and zero torque every
    /// `period` (it feeds the drive's watchdog) until a heartbeat received [`SETTLE`] after the
    /// first Clear_Errors reports closed loop, for at most `timeout`. An axis error counts only
    /// [`SETTLE`] after the latest Clear_Errors. `Ok(Err(why))`: the axis did not arm.
    pub fn arm(
        &mut self,
        i: usize,
        timeout: Duration,
        period: Duration,
    ) -> Result<Result<(), String>, Abort> {
        let first = Instant::now();
        let mut cleared = first;
        self.send_arm(i);
        let mut next = first + period;
        loop {
            self.pump()?;
            let now = Instant::now();
            if let Some(hb) = self.drives[i].heartbeat {
                if hb.error != 0 && hb.at >= cleared + SETTLE {
                    return Ok(Err(format!(
                        "the axis reports {} while arming",
                        errors::names(hb.error)
                    )));
                }
                if hb.state == AxisState::ClosedLoopControl && hb.at >= first + SETTLE {
                    return Ok(Ok(()));
                }
            }
            if now >= first + timeout {
                return Ok(Err(format!(
                    "not in CLOSED_LOOP_CONTROL within drives.arming_timeout_ms ({} ms; last \
                     heartbeat: {})",
                    timeout.as_millis(),
                    self.drives[i]
                        .heartbeat
                        .map_or("none".into(), |h| format!("{:?}", h.state))
                )));
            }
            if now >= cleared + REPEAT {
                cleared = now;
                self.send_arm(i);
            } else {
                self.torque(i, 0.0);
            }
            sleep_until(&mut next, period);
        }
    }

    /// Zero torque and Set_Axis_State IDLE to axis `i`.
    pub fn send_idle_axis(&mut self, i: usize) {
        self.torque(i, 0.0);
        let node = self.node(i);
        self.send(Message::SetAxisState {
            node,
            state: AxisState::Idle,
        });
    }

    /// Zero torque and Set_Axis_State IDLE to both axes.
    pub fn send_idle(&mut self) {
        for i in 0..WHEELS.len() {
            self.send_idle_axis(i);
        }
    }

    /// Idles both axes (repeated every [`REPEAT`]) until each has sent a heartbeat reporting
    /// Idle [`SETTLE`] after an idle command, for at most `timeout`: which did. Neither a stop
    /// request nor another controller interrupts this.
    pub fn idle_and_confirm(&mut self, timeout: Duration) -> [bool; 2] {
        let start = Instant::now();
        let mut sent = start;
        self.send_idle();
        let idle = |s: &Self, i: usize| {
            s.drives[i]
                .heartbeat
                .is_some_and(|h| h.state == AxisState::Idle && h.at >= start + SETTLE)
        };
        loop {
            let _ = self.take_frames(false);
            let now = Instant::now();
            let confirmed = [idle(self, 0), idle(self, 1)];
            if confirmed == [true, true] || now >= start + timeout {
                self.idle_confirmed = confirmed == [true, true];
                return confirmed;
            }
            if now >= sent + REPEAT {
                sent = now;
                self.send_idle();
            }
            std::thread::sleep(POLL);
        }
    }
}

/// Sleeps until `next`, then moves it on by `period` (to now and on, when late).
pub fn sleep_until(next: &mut Instant, period: Duration) {
    let now = Instant::now();
    if *next > now {
        std::thread::sleep(*next - now);
        *next += period;
    } else {
        *next = now + period;
    }
}

impl<B: CanBus> Drop for Session<B> {
    /// Whatever ends the session: zero torque and idle to both axes, and, unless the end
    /// already confirmed it, a wait for their heartbeats to say Idle.
    fn drop(&mut self) {
        if self.idle_confirmed {
            self.send_idle();
            return;
        }
        let confirmed = self.idle_and_confirm(IDLE_CONFIRM);
        for (i, ok) in confirmed.iter().enumerate() {
            if !ok {
                eprintln!(
                    "balanced commission: the {} drive did not confirm Idle",
                    side(i)
                );
            }
        }
    }
}
