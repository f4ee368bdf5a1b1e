//! The safety state machine (docs/daemon.md, "Safety state machine"): `Init → Arming → Running → Fault`, `Disarmed` on
//! request and `Stopping` on SIGTERM/SIGINT. Pure logic on injected time: each call gets what
//! the loop observed this period and returns what the loop must do in this same period, so any
//! fault means zero torque and idle drives within the period it is seen.
//!
//! Two rules keep the daemon from fighting anything else on the bus. Arming judges only
//! heartbeats the drives sent after its own Clear_Errors ([`CLEAR_SETTLE_NS`]). And the drives
//! have one controller: a command frame for them that this daemon did not send is another
//! controller. While armed that is a fault; while not armed the daemon leaves the drives alone
//! (it sends nothing before its first arm, nothing while another controller is heard) and
//! refuses to arm until the bus has been quiet for [`Thresholds::foreign_quiet_ns`].

mod inputs;

use core::fmt::Write;

use ipc_types::{Cause, Mode, Text};

use crate::health::HealthGate;

pub use inputs::{
    arm_messages, foreign_refusal, CommandFrame, DriveStatus, ForeignFrame, ForeignHeard, Sensor,
};

/// Heartbeats received less than this after a Clear_Errors are not taken as the drive's answer
/// to it: the drive may have sent them before it handled the clear (on a real bus a frame waits
/// for arbitration and in transmit queues, and the loop stamps it with the period it is taken
/// in). 20 ms covers two periods at 100 Hz, a full transmit queue at 1 Mbit/s (~1.3 ms) and the
/// drive's own handling, and costs arming nothing a heartbeat interval does not already cost.
pub const CLEAR_SETTLE_NS: u64 = 20_000_000;

/// How long another controller must have been silent before this daemon arms, and how long a
/// started daemon listens before its first arm. A controller that keeps drives armed feeds
/// their watchdog (≈ 100 ms) far more often; this daemon itself repeats its stop commands
/// every 100 ms.
pub const FOREIGN_QUIET_NS: u64 = 500_000_000;

/// A request from outside the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    Arm,
    Disarm,
    EStop,
    /// SIGTERM or SIGINT.
    Stop,
}

/// Everything the machine looks at in one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub now_ns: u64,
    /// Last frame time of each sensor, in [`Sensor::ALL`] order.
    pub sensor_last_ns: [Option<u64>; 4],
    /// Right and left drive.
    pub drives: [DriveStatus; 2],
    /// θ as measured.
    pub theta: f64,
    /// Every measured value is finite.
    pub measurement_finite: bool,
    /// The CAN controller is bus-off.
    pub bus_off: bool,
    /// Send or receive errors since the last period.
    pub bus_errors: u32,
    pub request: Option<Request>,
    /// A command frame for our drives that this daemon did not send, taken this period.
    pub foreign: Option<ForeignFrame>,
    /// What the battery, the temperatures and the motors allow ([`crate::health`]).
    pub health: HealthGate,
}

/// Thresholds, from the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    pub sensor_stale_ns: u64,
    pub heartbeat_timeout_ns: u64,
    pub arming_timeout_ns: u64,
    pub tilt_rad: f64,
    /// How often idle (and, while arming, closed-loop) commands are repeated, ns.
    pub repeat_ns: u64,
    /// Another controller silent this long before arming; listening this long before the
    /// first arm ([`FOREIGN_QUIET_NS`]).
    pub foreign_quiet_ns: u64,
}

/// One-shot drive commands to send this period, to both drives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveCommands {
    /// Clear errors, torque control with passthrough input, then closed-loop control.
    pub arm: bool,
    /// Axis state IDLE.
    pub idle: bool,
    /// Estop.
    pub estop: bool,
}

/// What the loop must do this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub mode: Mode,
    /// Run the controller and send its torques.
    pub control: bool,
    /// Send zero-torque frames: while arming (to feed the drives' watchdog) and while stopped,
    /// unless the drives are left alone (never armed, or another controller heard).
    pub zero_torque: bool,
    pub drives: DriveCommands,
    /// Set when the mode changed this period, or, with `from == to`, when an arm was refused
    /// or another controller was first heard (for the event).
    pub transition: Option<Transition>,
    /// The loop should exit after this period (Stopping has sent its commands).
    pub exit: bool,
}

/// A change of mode with its cause.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    pub from: Mode,
    pub to: Mode,
    pub cause: Cause,
    pub detail: Text,
}

/// The machine.
#[derive(Debug, Clone)]
pub struct Safety {
    mode: Mode,
    cause: Cause,
    thresholds: Thresholds,
    entered_ns: u64,
    last_repeat_ns: u64,
    /// Periods spent in Stopping (the idle commands go out twice before exit).
    stopping_periods: u32,
    /// The first period's time: the daemon has listened to the bus since.
    listening_since_ns: Option<u64>,
    /// An arm that waits for the first listening window to end.
    pending_arm: bool,
    /// Something was sent to the drives (an arm or an e-stop) since the start.
    commanded: bool,
    /// Stopping sends its idle commands (it does not when the drives were left alone).
    stop_touches: bool,
    foreign: Option<ForeignHeard>,
}

/// Nanoseconds as milliseconds, for the events' sentences.
fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

impl Safety {
    pub fn new(thresholds: Thresholds) -> Self {
        Self {
            mode: Mode::Init,
            cause: Cause::None,
            thresholds,
            entered_ns: 0,
            last_repeat_ns: 0,
            stopping_periods: 0,
            listening_since_ns: None,
            pending_arm: false,
            commanded: false,
            stop_touches: false,
            foreign: None,
        }
    }

    /// The last command frame for our drives that this daemon did not send.
    pub fn foreign_heard(&self) -> Option<ForeignHeard> {
        self.foreign
    }

    fn foreign_recent(&self, now: u64) -> bool {
        self.foreign
            .is_some_and(|h| now.saturating_sub(h.at_ns) < self.thresholds.foreign_quiet_ns)
    }

    /// Not armed, the daemon keeps off drives it never commanded or that another controller
    /// commands: a stop command of ours would knock over the robot the other one balances.
    fn hands_off(&self, now: u64) -> bool {
        !self.commanded || self.foreign_recent(now)
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Cause of the last transition.
    pub fn cause(&self) -> Cause {
        self.cause
    }

    /// The first reason found, in order of severity, that the robot must stop now. Axis errors
    /// count only in heartbeats received at or after `errors_from_ns`.
    fn fault(&self, o: &Observation, running: bool, errors_from_ns: u64) -> Option<(Cause, Text)> {
        let t = &self.thresholds;
        let mut detail = Text::empty();
        if o.bus_off {
            let _ = write!(detail, "CAN controller is bus-off");
            return Some((Cause::BusOff, detail));
        }
        if let Some(f) = o.foreign {
            let _ = write!(detail, "another controller on the bus: ");
            f.describe(&mut detail);
            return Some((Cause::ForeignController, detail));
        }
        if o.bus_errors > 0 && running {
            let _ = write!(detail, "{} bus errors in one period", o.bus_errors);
            return Some((Cause::BusError, detail));
        }
        for (drive, name) in o.drives.iter().zip(["right", "left"]) {
            match drive.last_heartbeat_ns {
                Some(at) if drive.axis_error != 0 && at >= errors_from_ns => {
                    let _ = write!(
                        detail,
                        "{name} drive reports axis error {:#010x}",
                        drive.axis_error
                    );
                    return Some((Cause::DriveError, detail));
                }
                Some(at) if o.now_ns.saturating_sub(at) > t.heartbeat_timeout_ns => {
                    let _ = write!(
                        detail,
                        "{name} drive heartbeat silent for {:.1} ms (limit {:.1} ms)",
                        ms(o.now_ns - at),
                        ms(t.heartbeat_timeout_ns)
                    );
                    return Some((Cause::DriveSilent, detail));
                }
                None if running => {
                    let _ = write!(detail, "{name} drive has sent no heartbeat");
                    return Some((Cause::DriveSilent, detail));
                }
                Some(_) if running && !drive.closed_loop => {
                    let _ = write!(detail, "{name} drive left closed-loop control");
                    return Some((Cause::DriveNotClosedLoop, detail));
                }
                _ => {}
            }
        }
        if running {
            for (sensor, last) in Sensor::ALL.iter().zip(o.sensor_last_ns) {
                let age = last.map(|at| o.now_ns.saturating_sub(at));
                if age.is_none_or(|age| age > t.sensor_stale_ns) {
                    match age {
                        Some(age) => {
                            let _ = write!(
                                detail,
                                "{} stale for {:.1} ms (limit {:.1} ms)",
                                sensor.name(),
                                ms(age),
                                ms(t.sensor_stale_ns)
                            );
                        }
                        None => {
                            let _ = write!(detail, "{} never received", sensor.name());
                        }
                    }
                    return Some((Cause::SensorStale, detail));
                }
            }
            if !o.measurement_finite {
                let _ = write!(detail, "a measurement is not finite");
                return Some((Cause::NonFinite, detail));
            }
            if o.theta.abs() > t.tilt_rad {
                let _ = write!(
                    detail,
                    "|theta| = {:.3} rad beyond the tilt limit {:.3} rad",
                    o.theta.abs(),
                    t.tilt_rad
                );
                return Some((Cause::Tilt, detail));
            }
            if let Some(fault) = o.health.fault {
                return Some(fault);
            }
        }
        None
    }

    /// Whether arming may complete: both drives closed-loop without errors in a heartbeat sent
    /// after this arming's first Clear_Errors, every sensor and telemetry message fresh, the
    /// battery and temperatures within their limits.
    fn armed(&self, o: &Observation) -> bool {
        let t = &self.thresholds;
        let answered_from = self.entered_ns + CLEAR_SETTLE_NS;
        let drives_ready = o.drives.iter().all(|d| {
            d.closed_loop
                && d.axis_error == 0
                && d.last_heartbeat_ns.is_some_and(|at| {
                    at >= answered_from && o.now_ns.saturating_sub(at) <= t.heartbeat_timeout_ns
                })
        });
        let sensors_fresh = o
            .sensor_last_ns
            .iter()
            .all(|last| last.is_some_and(|at| o.now_ns.saturating_sub(at) <= t.sensor_stale_ns));
        drives_ready
            && sensors_fresh
            && o.health.ready
            && o.measurement_finite
            && o.theta.abs() <= t.tilt_rad
    }

    fn go(&mut self, now: u64, to: Mode, cause: Cause, detail: Text) -> Transition {
        let from = self.mode;
        self.mode = to;
        self.cause = cause;
        self.entered_ns = now;
        self.last_repeat_ns = now;
        Transition {
            from,
            to,
            cause,
            detail,
        }
    }

    /// An event without a change of mode.
    fn notice(&mut self, cause: Cause, detail: Text) -> Transition {
        self.cause = cause;
        Transition {
            from: self.mode,
            to: self.mode,
            cause,
            detail,
        }
    }

    fn text(s: &str) -> Text {
        Text::new(s)
    }

    /// One period.
    pub fn step(&mut self, o: &Observation) -> Decision {
        let now = o.now_ns;
        let listening_since = *self.listening_since_ns.get_or_insert(now);
        let heard_before = self.foreign_recent(now);
        if let Some(frame) = o.foreign {
            self.foreign = Some(ForeignHeard { frame, at_ns: now });
        }
        let armed_before = matches!(self.mode, Mode::Arming | Mode::Running);
        let mut transition = None;
        let mut drives = DriveCommands::default();

        let mut request = o.request;
        if request.is_some_and(|r| r != Request::Arm) {
            self.pending_arm = false;
        }
        let listened = now.saturating_sub(listening_since) >= self.thresholds.foreign_quiet_ns;
        if request.is_none() && self.pending_arm && listened {
            request = Some(Request::Arm);
        }

        // Requests first: a stop or e-stop wins over everything.
        match request {
            Some(Request::Stop) if self.mode != Mode::Stopping => {
                self.stop_touches = armed_before || !self.hands_off(now);
                transition = Some(self.go(
                    now,
                    Mode::Stopping,
                    Cause::Signal,
                    Self::text("stop signal received"),
                ));
                drives.idle = self.stop_touches;
            }
            Some(Request::EStop) if self.mode != Mode::Stopping => {
                // An operator's e-stop always goes out: stopping wins over leaving alone.
                transition = Some(self.go(
                    now,
                    Mode::Disarmed,
                    Cause::EStop,
                    Self::text("e-stop command"),
                ));
                self.commanded = true;
                drives.estop = true;
                drives.idle = true;
            }
            Some(Request::Disarm)
                if matches!(self.mode, Mode::Arming | Mode::Running | Mode::Fault) =>
            {
                drives.idle = armed_before || !self.hands_off(now);
                transition = Some(self.go(
                    now,
                    Mode::Disarmed,
                    Cause::Disarm,
                    Self::text("disarm command"),
                ));
            }
            Some(Request::Arm)
                if matches!(self.mode, Mode::Init | Mode::Fault | Mode::Disarmed) =>
            {
                if !listened {
                    // Another controller may be on the bus: hear it before touching its drives.
                    self.pending_arm = true;
                } else if let Some(why) =
                    foreign_refusal(self.foreign, now, self.thresholds.foreign_quiet_ns)
                {
                    self.pending_arm = false;
                    transition = Some(self.notice(Cause::ForeignController, why));
                } else if let Some(refusal) = o.health.arm_refusal {
                    self.pending_arm = false;
                    transition = Some(self.notice(refusal.cause(), refusal.describe()));
                } else {
                    self.pending_arm = false;
                    self.commanded = true;
                    transition =
                        Some(self.go(now, Mode::Arming, Cause::Arm, Self::text("arm command")));
                    drives.arm = true;
                }
            }
            _ => {}
        }

        if transition.is_none() {
            match self.mode {
                Mode::Arming => {
                    // Errors in heartbeats sent before the latest Clear_Errors took effect are
                    // what the clear is for.
                    let errors_from = self.last_repeat_ns + CLEAR_SETTLE_NS;
                    if let Some((cause, detail)) = self.fault(o, false, errors_from) {
                        transition = Some(self.go(now, Mode::Fault, cause, detail));
                        drives.idle = true;
                    } else if self.armed(o) {
                        transition = Some(self.go(
                            now,
                            Mode::Running,
                            Cause::Armed,
                            Self::text("drives in closed-loop control, sensors fresh"),
                        ));
                    } else if now.saturating_sub(self.entered_ns)
                        > self.thresholds.arming_timeout_ns
                    {
                        let mut detail = Text::empty();
                        let _ = write!(
                            detail,
                            "drives not in closed-loop control with fresh sensors after {:.0} ms",
                            ms(self.thresholds.arming_timeout_ns)
                        );
                        transition = Some(self.go(now, Mode::Fault, Cause::ArmingTimeout, detail));
                        drives.idle = true;
                    } else if now.saturating_sub(self.last_repeat_ns) >= self.thresholds.repeat_ns {
                        // A lost frame must not leave a drive unarmed.
                        self.last_repeat_ns = now;
                        drives.arm = true;
                    }
                }
                Mode::Running => {
                    if let Some((cause, detail)) = self.fault(o, true, 0) {
                        transition = Some(self.go(now, Mode::Fault, cause, detail));
                        drives.idle = true;
                    }
                }
                Mode::Init | Mode::Fault | Mode::Disarmed => {
                    if let (Some(frame), false) = (o.foreign, heard_before) {
                        let mut detail = Text::empty();
                        let _ = write!(detail, "another controller on the bus: ");
                        frame.describe(&mut detail);
                        let _ = write!(detail, "; drives left alone");
                        transition = Some(self.notice(Cause::ForeignController, detail));
                    } else if self.mode != Mode::Init
                        && !self.hands_off(now)
                        && now.saturating_sub(self.last_repeat_ns) >= self.thresholds.repeat_ns
                    {
                        // A drive that missed the idle command gets it again.
                        self.last_repeat_ns = now;
                        drives.idle = true;
                    }
                }
                Mode::Stopping => {
                    drives.idle = self.stop_touches;
                }
            }
        }

        let exit = if self.mode == Mode::Stopping {
            self.stopping_periods += 1;
            // The idle commands go out in two periods, in case the first is lost.
            self.stopping_periods >= 2
        } else {
            false
        };
        let control = self.mode == Mode::Running;
        let zero_torque = match self.mode {
            Mode::Running | Mode::Init => false,
            Mode::Arming => true,
            Mode::Stopping => self.stop_touches,
            // The period that stops an armed robot, then as long as the drives are ours.
            Mode::Fault | Mode::Disarmed => drives.idle || !self.hands_off(now),
        };
        Decision {
            mode: self.mode,
            control,
            zero_torque,
            drives,
            transition,
            exit,
        }
    }

    /// The controller's output this period was not finite: stop in this same period.
    pub fn non_finite_output(&mut self, now_ns: u64) -> Decision {
        let transition = self.go(
            now_ns,
            Mode::Fault,
            Cause::NonFinite,
            Self::text("controller output is not finite"),
        );
        Decision {
            mode: self.mode,
            control: false,
            zero_torque: true,
            drives: DriveCommands {
                idle: true,
                ..Default::default()
            },
            transition: Some(transition),
            exit: false,
        }
    }
}

#[cfg(test)]
mod tests;
