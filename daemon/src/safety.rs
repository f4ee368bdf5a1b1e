//! The safety state machine of DESIGN §7: `Init → Arming → Running → Fault`, `Disarmed` on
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

use core::fmt::Write;

use ipc_types::{Cause, Mode, Text};

/// What one drive last told us.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveStatus {
    /// CLOCK_MONOTONIC of the last heartbeat, ns.
    pub last_heartbeat_ns: Option<u64>,
    /// The heartbeat's axis state is CLOSED_LOOP_CONTROL.
    pub closed_loop: bool,
    /// The heartbeat's axis error bits.
    pub axis_error: u32,
}

/// The sensors whose freshness is watched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensor {
    ImuPitch,
    ImuYaw,
    EncoderRight,
    EncoderLeft,
}

impl Sensor {
    pub const ALL: [Sensor; 4] = [
        Sensor::ImuPitch,
        Sensor::ImuYaw,
        Sensor::EncoderRight,
        Sensor::EncoderLeft,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Sensor::ImuPitch => "IMU pitch frame",
            Sensor::ImuYaw => "IMU yaw frame",
            Sensor::EncoderRight => "right encoder",
            Sensor::EncoderLeft => "left encoder",
        }
    }
}

/// A command frame for the drives: only a controller sends these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandFrame {
    Estop,
    SetAxisState,
    SetControllerMode,
    SetInputTorque,
    ClearErrors,
}

impl CommandFrame {
    /// The CANSimple name.
    pub fn name(self) -> &'static str {
        match self {
            CommandFrame::Estop => "Estop",
            CommandFrame::SetAxisState => "Set_Axis_State",
            CommandFrame::SetControllerMode => "Set_Controller_Mode",
            CommandFrame::SetInputTorque => "Set_Input_Torque",
            CommandFrame::ClearErrors => "Clear_Errors",
        }
    }

    const ALL: [CommandFrame; 5] = [
        CommandFrame::Estop,
        CommandFrame::SetAxisState,
        CommandFrame::SetControllerMode,
        CommandFrame::SetInputTorque,
        CommandFrame::ClearErrors,
    ];
}

/// A command frame for one of our drives that this daemon did not send (the bus never hands an
/// endpoint its own frames).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForeignFrame {
    pub kind: CommandFrame,
    /// The 11-bit CAN identifier.
    pub can_id: u16,
    /// The drive's node id.
    pub node: u8,
}

impl ForeignFrame {
    fn describe(&self, out: &mut Text) {
        let _ = write!(
            out,
            "{} ({:#05x}) to node {}",
            self.kind.name(),
            self.can_id,
            self.node
        );
    }

    /// Packed into 32 bits, for handing across threads in one atomic word.
    pub fn pack(&self) -> u32 {
        (self.kind as u32) << 24 | (self.node as u32) << 16 | self.can_id as u32
    }

    /// The inverse of [`ForeignFrame::pack`].
    pub fn unpack(word: u32) -> Option<Self> {
        let kind = *CommandFrame::ALL.get((word >> 24) as usize)?;
        Some(ForeignFrame {
            kind,
            node: (word >> 16) as u8,
            can_id: word as u16,
        })
    }
}

/// The last foreign frame heard, and when.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForeignHeard {
    pub frame: ForeignFrame,
    pub at_ns: u64,
}

/// Why an arm is refused at `now_ns`, if it is: another controller was heard within
/// `quiet_ns`. One sentence for the loop's event and the command's answer.
pub fn foreign_refusal(heard: Option<ForeignHeard>, now_ns: u64, quiet_ns: u64) -> Option<Text> {
    let heard = heard?;
    let age = now_ns.saturating_sub(heard.at_ns);
    if age >= quiet_ns {
        return None;
    }
    let mut text = Text::empty();
    let _ = write!(text, "arm refused: another controller on the bus: ");
    heard.frame.describe(&mut text);
    let _ = write!(text, " {:.0} ms ago", ms(age));
    Some(text)
}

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
        }
        None
    }

    /// Whether arming may complete: both drives closed-loop without errors in a heartbeat sent
    /// after this arming's first Clear_Errors, every sensor fresh.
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
        drives_ready && sensors_fresh && o.measurement_finite && o.theta.abs() <= t.tilt_rad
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
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn thresholds() -> Thresholds {
        Thresholds {
            sensor_stale_ns: 50 * MS,
            heartbeat_timeout_ns: 300 * MS,
            arming_timeout_ns: 3000 * MS,
            tilt_rad: 1.2,
            repeat_ns: 100 * MS,
            foreign_quiet_ns: 500 * MS,
        }
    }

    /// Everything fresh and healthy at `now`.
    fn healthy(now: u64) -> Observation {
        let drive = DriveStatus {
            last_heartbeat_ns: Some(now),
            closed_loop: true,
            axis_error: 0,
        };
        Observation {
            now_ns: now,
            sensor_last_ns: [Some(now); 4],
            drives: [drive; 2],
            theta: 0.01,
            measurement_finite: true,
            bus_off: false,
            bus_errors: 0,
            request: None,
            foreign: None,
        }
    }

    /// Past the first listening window: an arm here is taken at once.
    const T0: u64 = 1000 * MS;

    /// Started at 0, asked to arm at T0: Arming, the arm sequence sent.
    fn arming() -> Safety {
        let mut s = Safety::new(thresholds());
        assert_eq!(s.step(&healthy(0)).mode, Mode::Init);
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(T0)
        });
        assert_eq!(d.mode, Mode::Arming);
        assert!(d.drives.arm && d.zero_torque && !d.control);
        s
    }

    /// [`arming`], then Running from T0 + CLEAR_SETTLE_NS.
    fn running() -> Safety {
        let mut s = arming();
        let d = s.step(&healthy(T0 + CLEAR_SETTLE_NS));
        assert_eq!(d.mode, Mode::Running);
        assert_eq!(d.transition.map(|t| t.cause), Some(Cause::Armed));
        assert!(d.control && !d.zero_torque);
        s
    }

    /// The fault must stop the robot in the very period it is observed.
    fn assert_stops_now(d: &Decision, cause: Cause, words: &str) {
        assert_eq!(d.mode, Mode::Fault);
        assert!(!d.control && d.zero_torque && d.drives.idle, "{d:?}");
        let t = d.transition.expect("a transition");
        assert_eq!((t.from, t.to, t.cause), (Mode::Running, Mode::Fault, cause));
        assert!(t.detail.as_str().contains(words), "{:?}", t.detail);
    }

    #[test]
    fn each_fault_stops_the_robot_in_the_same_period() {
        let now = T0 + 30 * MS;
        let cases: Vec<(Observation, Cause, &str)> = vec![
            (
                Observation {
                    bus_off: true,
                    ..healthy(now)
                },
                Cause::BusOff,
                "bus-off",
            ),
            (
                Observation {
                    bus_errors: 3,
                    ..healthy(now)
                },
                Cause::BusError,
                "3 bus errors",
            ),
            (
                {
                    let mut o = healthy(now);
                    o.drives[1].axis_error = 0x400;
                    o
                },
                Cause::DriveError,
                "left drive reports axis error 0x00000400",
            ),
            (
                {
                    let mut o = healthy(T0 + 400 * MS);
                    o.drives[0].last_heartbeat_ns = Some(T0 + 50 * MS);
                    o
                },
                Cause::DriveSilent,
                "right drive heartbeat silent for 350.0 ms",
            ),
            (
                {
                    let mut o = healthy(now);
                    o.drives[0].closed_loop = false;
                    o
                },
                Cause::DriveNotClosedLoop,
                "right drive left closed-loop",
            ),
            (
                {
                    let mut o = healthy(T0 + 100 * MS);
                    o.sensor_last_ns[2] = Some(T0 + 40 * MS);
                    o
                },
                Cause::SensorStale,
                "right encoder stale for 60.0 ms (limit 50.0 ms)",
            ),
            (
                Observation {
                    measurement_finite: false,
                    ..healthy(now)
                },
                Cause::NonFinite,
                "not finite",
            ),
            (
                Observation {
                    theta: -1.3,
                    ..healthy(now)
                },
                Cause::Tilt,
                "1.300 rad beyond",
            ),
            (
                Observation {
                    foreign: Some(torque_frame()),
                    ..healthy(now)
                },
                Cause::ForeignController,
                "another controller on the bus: Set_Input_Torque (0x00e) to node 0",
            ),
        ];
        for (o, cause, words) in cases {
            let mut s = running();
            let d = s.step(&o);
            assert_stops_now(&d, cause, words);
            if cause == Cause::ForeignController {
                // Then hands off: a_foreign_frame_while_running_faults_then_the_drives_are_left_alone.
                continue;
            }
            // And it stays stopped, with the idle command repeated, until told otherwise.
            let d = s.step(&healthy(o.now_ns + 150 * MS));
            assert_eq!(d.mode, Mode::Fault);
            assert!(d.zero_torque && !d.control && d.drives.idle);
            let d = s.step(&healthy(o.now_ns + 160 * MS));
            assert!(
                d.transition.is_none() && !d.drives.idle,
                "idle is repeated every 100 ms, not every period"
            );
        }
    }

    #[test]
    fn staleness_within_the_limit_is_tolerated() {
        let mut s = running();
        let mut o = healthy(T0 + 100 * MS);
        o.sensor_last_ns = [Some(T0 + 51 * MS); 4];
        o.drives[0].last_heartbeat_ns = Some(T0);
        assert_eq!(s.step(&o).mode, Mode::Running);
    }

    #[test]
    fn a_non_finite_controller_output_stops_in_the_same_period() {
        let mut s = running();
        let d = s.non_finite_output(T0 + 25 * MS);
        assert_eq!(d.mode, Mode::Fault);
        assert!(d.zero_torque && d.drives.idle && !d.control);
        assert_eq!(d.transition.unwrap().cause, Cause::NonFinite);
    }

    #[test]
    fn faults_rearm_only_when_told_to() {
        let mut s = running();
        let t1 = T0 + 30 * MS;
        s.step(&Observation {
            theta: 1.5,
            ..healthy(t1)
        });
        for k in 1..50 {
            assert_eq!(s.step(&healthy(t1 + k * 10 * MS)).mode, Mode::Fault);
        }
        let t2 = t1 + 600 * MS;
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(t2)
        });
        assert_eq!(d.mode, Mode::Arming);
        assert!(d.drives.arm);
        assert_eq!(s.step(&healthy(t2 + CLEAR_SETTLE_NS)).mode, Mode::Running);
    }

    #[test]
    fn arming_waits_for_closed_loop_and_fresh_sensors_then_times_out() {
        let mut s = Safety::new(thresholds());
        let d = s.step(&healthy(0));
        assert_eq!(d.mode, Mode::Init, "no arming without a request");
        assert!(!d.zero_torque && d.drives == DriveCommands::default());
        s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(T0)
        });
        let mut o = healthy(T0 + CLEAR_SETTLE_NS);
        o.drives[1].closed_loop = false;
        let d = s.step(&o);
        assert_eq!(d.mode, Mode::Arming);
        assert!(d.zero_torque, "zero torque feeds the watchdog while arming");
        // The arm sequence is repeated every 100 ms while waiting.
        let at = |o: &mut Observation, t: u64| {
            o.now_ns = t;
            o.drives[0].last_heartbeat_ns = Some(t);
            o.drives[1].last_heartbeat_ns = Some(t);
            o.sensor_last_ns = [Some(t); 4];
        };
        at(&mut o, T0 + 150 * MS);
        assert!(s.step(&o).drives.arm);
        at(&mut o, T0 + 3001 * MS);
        let d = s.step(&o);
        assert_eq!(d.mode, Mode::Fault);
        assert_eq!(d.transition.unwrap().cause, Cause::ArmingTimeout);
        assert!(d.drives.idle);
    }

    #[test]
    fn arming_never_completes_with_a_drive_error_or_a_fallen_robot() {
        let mut s = arming();
        let d = s.step(&Observation {
            theta: 1.4,
            ..healthy(T0 + CLEAR_SETTLE_NS)
        });
        assert_eq!(
            d.mode,
            Mode::Arming,
            "lying on the floor: wait, do not balance"
        );
        let mut o = healthy(T0 + CLEAR_SETTLE_NS + MS);
        o.drives[0].axis_error = 1;
        let d = s.step(&o);
        assert_eq!(
            (d.mode, d.transition.unwrap().cause),
            (Mode::Fault, Cause::DriveError)
        );
    }

    #[test]
    fn estop_disarm_and_stop() {
        let mut s = running();
        let d = s.step(&Observation {
            request: Some(Request::EStop),
            ..healthy(T0 + 30 * MS)
        });
        assert_eq!(d.mode, Mode::Disarmed);
        assert!(d.drives.estop && d.drives.idle && d.zero_torque);

        let mut s = running();
        let d = s.step(&Observation {
            request: Some(Request::Disarm),
            ..healthy(T0 + 30 * MS)
        });
        assert_eq!(
            (d.mode, d.transition.unwrap().cause),
            (Mode::Disarmed, Cause::Disarm)
        );
        assert!(d.drives.idle && !d.drives.estop);

        let mut s = running();
        let d = s.step(&Observation {
            request: Some(Request::Stop),
            ..healthy(T0 + 30 * MS)
        });
        assert_eq!(d.mode, Mode::Stopping);
        assert!(d.drives.idle && d.zero_torque && !d.exit);
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(T0 + 31 * MS)
        });
        assert_eq!(d.mode, Mode::Stopping, "nothing re-arms a stopping daemon");
        assert!(d.drives.idle && d.exit);
    }

    #[test]
    fn disarm_is_refused_where_it_means_nothing_and_arm_while_running_is_ignored() {
        let mut s = Safety::new(thresholds());
        let d = s.step(&Observation {
            request: Some(Request::Disarm),
            ..healthy(0)
        });
        assert_eq!(d.mode, Mode::Init);
        let mut s = running();
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(T0 + 30 * MS)
        });
        assert_eq!(d.mode, Mode::Running);
        assert!(d.transition.is_none() && !d.drives.arm);
    }

    fn torque_frame() -> ForeignFrame {
        ForeignFrame {
            kind: CommandFrame::SetInputTorque,
            can_id: 0x00E,
            node: 0,
        }
    }

    /// Disarmed by an e-stop at T0: both drives report ESTOP_REQUESTED until cleared.
    fn estopped() -> (Safety, Observation) {
        let mut s = running();
        s.step(&Observation {
            request: Some(Request::EStop),
            ..healthy(T0 + 30 * MS)
        });
        let mut o = healthy(T0 + 40 * MS);
        for d in &mut o.drives {
            d.axis_error = 0x0200_0000;
            d.closed_loop = false;
        }
        assert_eq!(s.step(&o).mode, Mode::Disarmed);
        (s, o)
    }

    #[test]
    fn an_error_heartbeat_from_before_the_clear_does_not_fault_the_arming() {
        let (mut s, mut o) = estopped();
        let arm_at = T0 + 200 * MS;
        // The heartbeat cached when the arm comes in (sent before the clear).
        o.now_ns = arm_at;
        o.request = Some(Request::Arm);
        o.drives[0].last_heartbeat_ns = Some(arm_at - 5 * MS);
        o.drives[1].last_heartbeat_ns = Some(arm_at);
        assert!(s.step(&o).drives.arm);
        o.request = None;
        // The next period still holds it; one more arrives that was on its way.
        o.now_ns = arm_at + MS;
        assert_eq!(s.step(&o).mode, Mode::Arming, "cached heartbeat judged");
        o.now_ns = arm_at + 10 * MS;
        o.drives[0].last_heartbeat_ns = Some(arm_at + 10 * MS);
        let d = s.step(&o);
        assert_eq!(d.mode, Mode::Arming, "in-flight heartbeat judged");
        assert!(d.transition.is_none());
        // A clean closed-loop heartbeat in the same window is no answer either.
        let clean = DriveStatus {
            last_heartbeat_ns: Some(arm_at + 15 * MS),
            closed_loop: true,
            axis_error: 0,
        };
        let mut early = healthy(arm_at + 15 * MS);
        early.drives = [clean; 2];
        assert_eq!(s.step(&early).mode, Mode::Arming);
        // The drives' answer to the clear arms.
        let d = s.step(&healthy(arm_at + CLEAR_SETTLE_NS + MS));
        assert_eq!(d.mode, Mode::Running);
        assert_eq!(d.transition.unwrap().cause, Cause::Armed);
    }

    #[test]
    fn an_error_reported_after_the_clear_still_faults_the_arming() {
        let (mut s, mut o) = estopped();
        let arm_at = T0 + 200 * MS;
        o.now_ns = arm_at;
        o.request = Some(Request::Arm);
        s.step(&o);
        o.request = None;
        let later = arm_at + CLEAR_SETTLE_NS + 5 * MS;
        o.now_ns = later;
        o.drives[1].last_heartbeat_ns = Some(later);
        o.drives[1].axis_error = 0x800;
        let d = s.step(&o);
        assert_eq!(d.mode, Mode::Fault);
        let t = d.transition.unwrap();
        assert_eq!(t.cause, Cause::DriveError);
        assert!(t
            .detail
            .as_str()
            .contains("left drive reports axis error 0x00000800"));
        assert!(d.drives.idle && d.zero_torque);
    }

    #[test]
    fn errors_are_judged_against_the_latest_repeated_clear() {
        let mut s = arming();
        // The right drive has not reached closed loop: the sequence goes out again at 100 ms.
        let mut o = healthy(T0 + 100 * MS);
        o.drives[0].closed_loop = false;
        assert!(s.step(&o).drives.arm, "repeated");
        // Shortly after the repeat, an error still in flight from before it: not a fault.
        o.now_ns = T0 + 105 * MS;
        o.drives[0].last_heartbeat_ns = Some(T0 + 105 * MS);
        o.drives[0].axis_error = 0x0100_0000;
        assert_eq!(s.step(&o).mode, Mode::Arming);
        // Still there well after the repeated clear: the drive has a real error.
        o.now_ns = T0 + 130 * MS;
        o.drives[0].last_heartbeat_ns = Some(T0 + 130 * MS);
        let d = s.step(&o);
        assert_eq!(
            (d.mode, d.transition.unwrap().cause),
            (Mode::Fault, Cause::DriveError)
        );
    }

    #[test]
    fn a_foreign_frame_while_running_faults_then_the_drives_are_left_alone() {
        let mut s = running();
        let t = T0 + 30 * MS;
        let d = s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(t)
        });
        assert_stops_now(
            &d,
            Cause::ForeignController,
            "Set_Input_Torque (0x00e) to node 0",
        );
        // The other controller goes on: not one more frame from us, not even idle repeats.
        for k in 1..=40 {
            let d = s.step(&Observation {
                foreign: Some(torque_frame()),
                ..healthy(t + k * 10 * MS)
            });
            assert_eq!(d.mode, Mode::Fault);
            assert!(d.transition.is_none(), "one event, not one per frame");
            assert!(
                !d.zero_torque && d.drives == DriveCommands::default(),
                "touched the drives at {k}: {d:?}"
            );
        }
        // Quiet for the window: the drives are ours to keep idle again.
        let last = t + 400 * MS;
        let d = s.step(&healthy(last + 499 * MS));
        assert!(!d.zero_torque && !d.drives.idle);
        let d = s.step(&healthy(last + 500 * MS));
        assert!(d.zero_torque && d.drives.idle);
    }

    #[test]
    fn a_foreign_frame_while_arming_faults_too() {
        let mut s = arming();
        let d = s.step(&Observation {
            foreign: Some(ForeignFrame {
                kind: CommandFrame::SetAxisState,
                can_id: 0x027,
                node: 1,
            }),
            ..healthy(T0 + MS)
        });
        assert_eq!(d.mode, Mode::Fault);
        assert!(d.drives.idle && d.zero_torque);
        let t = d.transition.unwrap();
        assert_eq!((t.from, t.cause), (Mode::Arming, Cause::ForeignController));
        assert_eq!(
            t.detail.as_str(),
            "another controller on the bus: Set_Axis_State (0x027) to node 1"
        );
    }

    #[test]
    fn a_daemon_that_never_armed_sends_nothing_even_when_stopped() {
        let mut s = Safety::new(thresholds());
        for k in 0..300 {
            let d = s.step(&healthy(k * 10 * MS));
            assert_eq!(d.mode, Mode::Init);
            assert!(!d.zero_torque && d.drives == DriveCommands::default() && !d.control);
        }
        let d = s.step(&Observation {
            request: Some(Request::Stop),
            ..healthy(3000 * MS)
        });
        assert_eq!(d.mode, Mode::Stopping);
        assert!(!d.zero_torque && !d.drives.idle, "{d:?}");
        let d = s.step(&healthy(3001 * MS));
        assert!(d.exit && !d.zero_torque && !d.drives.idle);
    }

    #[test]
    fn arming_is_refused_while_another_controller_is_heard() {
        let mut s = Safety::new(thresholds());
        s.step(&healthy(0));
        // First heard: one event saying so, nothing sent.
        let d = s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(T0 - 100 * MS)
        });
        let t = d.transition.expect("an event");
        assert_eq!(
            (t.from, t.to, t.cause),
            (Mode::Init, Mode::Init, Cause::ForeignController)
        );
        assert_eq!(
            t.detail.as_str(),
            "another controller on the bus: Set_Input_Torque (0x00e) to node 0; drives left alone"
        );
        assert!(!d.zero_torque && d.drives == DriveCommands::default());
        let d = s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(T0 - 10 * MS)
        });
        assert!(d.transition.is_none());
        // The arm: refused, with the reason, and still nothing sent.
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(T0)
        });
        assert_eq!(d.mode, Mode::Init);
        assert!(!d.zero_torque && d.drives == DriveCommands::default());
        let t = d.transition.expect("the refusal as an event");
        assert_eq!(
            (t.from, t.to, t.cause),
            (Mode::Init, Mode::Init, Cause::ForeignController)
        );
        assert_eq!(
            t.detail.as_str(),
            "arm refused: another controller on the bus: Set_Input_Torque (0x00e) to node 0 10 ms ago"
        );
        assert_eq!(s.cause(), Cause::ForeignController);
        // Refused, not deferred: nothing arms by itself once the other controller is gone.
        let d = s.step(&healthy(T0 + 600 * MS));
        assert_eq!(d.mode, Mode::Init);
        // Asked again after the quiet window: arms.
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(T0 + 600 * MS)
        });
        assert_eq!(d.mode, Mode::Arming);
        assert!(d.drives.arm);
    }

    #[test]
    fn the_first_arm_waits_for_the_listening_window_and_honours_what_it_heard() {
        // Quiet bus: an arm on start goes out once the window has passed.
        let mut s = Safety::new(thresholds());
        let d = s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(0)
        });
        assert_eq!(d.mode, Mode::Init);
        assert!(!d.drives.arm && !d.zero_torque);
        for k in 1..50 {
            let d = s.step(&healthy(k * 10 * MS));
            assert_eq!(d.mode, Mode::Init, "at {k}0 ms");
            assert!(d.drives == DriveCommands::default() && !d.zero_torque);
        }
        let d = s.step(&healthy(500 * MS));
        assert_eq!(d.mode, Mode::Arming);
        assert!(d.drives.arm);

        // Another controller heard inside the window: the arm is refused when it ends.
        let mut s = Safety::new(thresholds());
        s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(0)
        });
        s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(300 * MS)
        });
        let d = s.step(&healthy(500 * MS));
        assert_eq!(d.mode, Mode::Init);
        assert!(d.drives == DriveCommands::default() && !d.zero_torque);
        let t = d.transition.expect("the refusal");
        assert!(t.detail.as_str().starts_with("arm refused"), "{t:?}");
        // An e-stop cancels a waiting arm.
        let mut s = Safety::new(thresholds());
        s.step(&Observation {
            request: Some(Request::Arm),
            ..healthy(0)
        });
        s.step(&Observation {
            request: Some(Request::EStop),
            ..healthy(100 * MS)
        });
        assert_eq!(s.step(&healthy(600 * MS)).mode, Mode::Disarmed);
    }

    #[test]
    fn stopped_drives_another_controller_commands_are_not_touched() {
        let mut s = running();
        let t = T0 + 30 * MS;
        s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(t)
        });
        // Disarm and SIGTERM while it is heard: no idle, no zero torque.
        let d = s.step(&Observation {
            request: Some(Request::Disarm),
            foreign: Some(torque_frame()),
            ..healthy(t + 10 * MS)
        });
        assert_eq!(d.mode, Mode::Disarmed);
        assert!(!d.drives.idle && !d.zero_torque);
        let d = s.step(&Observation {
            request: Some(Request::Stop),
            ..healthy(t + 20 * MS)
        });
        assert_eq!(d.mode, Mode::Stopping);
        assert!(!d.drives.idle && !d.zero_torque);
        // An operator's e-stop always goes out.
        let mut s = running();
        s.step(&Observation {
            foreign: Some(torque_frame()),
            ..healthy(t)
        });
        let d = s.step(&Observation {
            request: Some(Request::EStop),
            ..healthy(t + 10 * MS)
        });
        assert!(d.drives.estop && d.drives.idle);
    }

    #[test]
    fn foreign_frames_pack_into_one_word_and_refusals_expire() {
        for kind in CommandFrame::ALL {
            let f = ForeignFrame {
                kind,
                can_id: 0x7E7,
                node: 63,
            };
            assert_eq!(ForeignFrame::unpack(f.pack()), Some(f));
        }
        assert_eq!(ForeignFrame::unpack(0xFF00_0000), None);
        let heard = Some(ForeignHeard {
            frame: torque_frame(),
            at_ns: 100 * MS,
        });
        assert!(foreign_refusal(heard, 599 * MS, 500 * MS).is_some());
        assert!(foreign_refusal(heard, 600 * MS, 500 * MS).is_none());
        assert!(foreign_refusal(None, 0, 500 * MS).is_none());
    }
}
