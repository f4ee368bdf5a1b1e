//! The bus side of commissioning against a scripted pair of drives: arming, the guard that
//! idles them, aborts, and what ends or skips a torque pulse.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::Write;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use drivers::{
    AxisState, BusState, BusStats, CanBus, CanFrame, ControlMode, Direction, ImuMounting,
    InputMode, Message, NodeId, NodeMap, ProcedureResult, RecvError, SendError, WheelDrive,
};

use super::judge::Pulse;
use super::session::{Abort, Session};
use super::tests::expected;
use super::wheel::{self, PulseSettings};
use super::{commission, Outcome, Plan};

/// Two drives behind a scripted bus: they follow Set_Axis_State (but a `stuck` one ignores
/// IDLE), send a heartbeat every 5 ms, an encoder estimate at rest every 2 ms while `encoder`
/// (an axis in `mute_on_torque` falls silent at its first non-zero torque), and answer
/// Get_Version with firmware 0.6.10 when `answer_version`; what the session sent is kept,
/// with when.
#[derive(Default)]
struct Drives {
    state: [Option<AxisState>; 2],
    sent: Vec<Message>,
    sent_at: Vec<Instant>,
    inject: VecDeque<CanFrame>,
    last_heartbeat: Option<Instant>,
    next: usize,
    encoder: [bool; 2],
    last_encoder: Option<Instant>,
    mute_on_torque: [bool; 2],
    stuck: [bool; 2],
    answer_version: bool,
}

#[derive(Clone, Default)]
struct ScriptBus(Rc<RefCell<Drives>>);

const NODES: [u8; 2] = [0, 1];

impl CanBus for ScriptBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let m = Message::decode(frame, &NodeMap::default()).expect("a frame the codec knows");
        let mut d = self.0.borrow_mut();
        match m {
            Message::SetAxisState { node, state } => {
                let n = node.get() as usize;
                if !(d.stuck[n] && state == AxisState::Idle) {
                    d.state[n] = Some(state);
                }
            }
            Message::SetInputTorque { node, torque_nm } if torque_nm != 0.0 => {
                let n = node.get() as usize;
                if d.mute_on_torque[n] {
                    d.encoder[n] = false;
                }
            }
            Message::GetVersion { node } if d.answer_version => {
                let answer = Message::Version {
                    node,
                    protocol: 2,
                    hw: [4, 4, 58],
                    fw: [0, 6, 10, 0],
                };
                d.inject.push_back(answer.encode());
            }
            _ => {}
        }
        d.sent.push(m);
        d.sent_at.push(Instant::now());
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, RecvError> {
        let mut d = self.0.borrow_mut();
        let encoder_due = d
            .last_encoder
            .is_none_or(|t| t.elapsed() >= Duration::from_millis(2));
        if encoder_due {
            d.last_encoder = Some(Instant::now());
            for (on, node) in d.encoder.into_iter().zip(NODES) {
                if on {
                    let estimate = Message::EncoderEstimates {
                        node: NodeId::new(node).unwrap(),
                        pos_turns: 0.0,
                        vel_turns_s: 0.0,
                    };
                    d.inject.push_back(estimate.encode());
                }
            }
        }
        if let Some(f) = d.inject.pop_front() {
            return Ok(Some(f));
        }
        let due = d
            .last_heartbeat
            .is_none_or(|t| t.elapsed() >= Duration::from_millis(5));
        if !due {
            return Ok(None);
        }
        d.last_heartbeat = (d.next == 1).then(Instant::now).or(d.last_heartbeat);
        let i = d.next;
        d.next = (d.next + 1) % 2;
        Ok(Some(
            Message::Heartbeat {
                node: NodeId::new(NODES[i]).unwrap(),
                axis_error: 0,
                axis_state: d.state[i].unwrap_or(AxisState::Idle),
                procedure_result: ProcedureResult::Success,
                trajectory_done: false,
            }
            .encode(),
        ))
    }
    fn recv_timeout(&mut self, _: Duration) -> Result<Option<CanFrame>, RecvError> {
        self.try_recv()
    }
    fn stats(&self) -> BusStats {
        BusStats::default()
    }
    fn state(&self) -> BusState {
        BusState::ErrorActive
    }
}

fn session(bus: &ScriptBus, stop: &Arc<AtomicBool>) -> Session<ScriptBus> {
    let w = |d| WheelDrive::new(d, 1.0).unwrap();
    Session::new(
        bus.clone(),
        NodeMap::default(),
        [w(Direction::Forward), w(Direction::Reversed)],
        ImuMounting::ALIGNED,
        Arc::clone(stop),
    )
}

fn idles(sent: &[Message]) -> [bool; 2] {
    let idle = |n: u8| {
        sent.iter().any(|m| {
            matches!(m, Message::SetAxisState { node, state: AxisState::Idle } if node.get() == n)
        })
    };
    [idle(0), idle(1)]
}

#[test]
fn an_axis_is_armed_alone_with_the_loops_sequence() {
    let bus = ScriptBus::default();
    let stop = Arc::new(AtomicBool::new(false));
    let mut s = session(&bus, &stop);
    let armed = s.arm(0, Duration::from_secs(1), Duration::from_millis(1));
    assert_eq!(armed, Ok(Ok(())));
    let sent = bus.0.borrow().sent.clone();
    let node = NodeId::new(0).unwrap();
    assert_eq!(
        sent[..4],
        [
            Message::ClearErrors {
                node,
                identify: false
            },
            Message::SetControllerMode {
                node,
                control_mode: ControlMode::TorqueControl,
                input_mode: InputMode::Passthrough
            },
            Message::SetInputTorque {
                node,
                torque_nm: 0.0
            },
            Message::SetAxisState {
                node,
                state: AxisState::ClosedLoopControl
            },
        ]
    );
    // The other axis is never commanded.
    assert!(sent.iter().all(|m| m.node().unwrap().get() == 0));
    assert_eq!(s.idle_and_confirm(Duration::from_secs(1)), [true, true]);
}

#[test]
fn a_panic_leaves_both_drives_idle() {
    let bus = ScriptBus::default();
    let stop = Arc::new(AtomicBool::new(false));
    let b = bus.clone();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
        let mut s = session(&b, &stop);
        s.arm(1, Duration::from_secs(1), Duration::from_millis(1))
            .unwrap()
            .unwrap();
        s.torque(1, 0.2);
        panic!("in the middle of a pulse");
    }));
    assert!(result.is_err());
    let d = bus.0.borrow();
    assert_eq!(idles(&d.sent), [true, true]);
    assert_eq!(d.state, [Some(AxisState::Idle), Some(AxisState::Idle)]);
    // The last torque each axis was sent is zero.
    let last = d.sent.iter().rev().find_map(|m| match m {
        Message::SetInputTorque { node, torque_nm } if node.get() == 1 => Some(*torque_nm),
        _ => None,
    });
    assert_eq!(last, Some(0.0));
}

#[test]
fn a_stop_request_or_another_controller_aborts_a_wait_and_the_drives_still_idle() {
    let bus = ScriptBus::default();
    let stop = Arc::new(AtomicBool::new(false));
    let mut s = session(&bus, &stop);
    let foreign = Message::SetInputTorque {
        node: NodeId::new(1).unwrap(),
        torque_nm: 0.3,
    };
    bus.0.borrow_mut().inject.push_back(foreign.encode());
    assert_eq!(
        s.wait(Duration::from_millis(50)),
        Err(Abort::Foreign("Set_Input_Torque (0x02e) to node 1".into()))
    );
    stop.store(true, Ordering::Relaxed);
    assert_eq!(s.wait(Duration::from_secs(5)), Err(Abort::Interrupted));
    // The end of a session idles whatever was asked.
    assert_eq!(s.idle_and_confirm(Duration::from_secs(1)), [true, true]);
    drop(s);
    assert_eq!(idles(&bus.0.borrow().sent), [true, true]);
}

fn settings() -> PulseSettings {
    PulseSettings {
        torque_nm: 0.1,
        duration: Duration::from_millis(300),
        speed_limit_rad_s: 5.0,
        arming_timeout: Duration::from_millis(500),
        period: Duration::from_millis(1),
    }
}

/// Short windows: the scripted operator never turns a wheel.
fn plan() -> Plan {
    Plan {
        expected: expected(),
        observe: Duration::from_millis(60),
        hand_timeout: Duration::from_millis(30),
        pulse: settings(),
    }
}

/// The non-zero torques sent to `node`, with when.
fn torques(d: &Drives, node: u8) -> Vec<Instant> {
    d.sent
        .iter()
        .zip(&d.sent_at)
        .filter(|(m, _)| {
            matches!(m, Message::SetInputTorque { node: n, torque_nm } if n.get() == node && *torque_nm != 0.0)
        })
        .map(|(_, at)| *at)
        .collect()
}

fn armed(d: &Drives, node: u8) -> bool {
    d.sent.iter().any(|m| {
        matches!(m, Message::SetAxisState { node: n, state: AxisState::ClosedLoopControl } if n.get() == node)
    })
}

#[test]
fn a_pulse_ends_at_once_when_the_encoder_falls_silent() {
    let bus = ScriptBus::default();
    {
        let mut d = bus.0.borrow_mut();
        d.encoder = [true, true];
        d.mute_on_torque[0] = true;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let mut s = session(&bus, &stop);
    let stale = Duration::from_millis(50);
    let result = wheel::pulse(&mut s, 0, &settings(), stale).unwrap();
    let Pulse::Failed(why) = result else {
        panic!("{result:?}")
    };
    assert!(why.contains("no encoder estimate for"), "{why}");
    let d = bus.0.borrow();
    let on = torques(&d, 0);
    let (first, last) = (on[0], *on.last().unwrap());
    // The torque stopped within the limit (and a little scheduling), not after 300 ms.
    assert!(
        last - first < stale + Duration::from_millis(30),
        "{:?}",
        last - first
    );
    assert_eq!(d.state[0], Some(AxisState::Idle));
}

#[test]
fn a_drive_with_no_encoder_estimate_is_not_pulsed() {
    let bus = ScriptBus::default();
    {
        let mut d = bus.0.borrow_mut();
        d.encoder = [true, false];
        d.answer_version = true;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let mut out = Vec::new();
    let outcome = commission(session(&bus, &stop), &plan(), &mut out).unwrap();
    let out = String::from_utf8(out).unwrap();
    assert_eq!(outcome, Outcome::Failed, "{out}");
    let d = bus.0.borrow();
    // The right wheel, its encoder streaming, had its pulse; the left one was never armed.
    assert!(armed(&d, 0) && !torques(&d, 0).is_empty(), "{out}");
    assert!(!armed(&d, 1), "{out}");
    assert!(torques(&d, 1).is_empty(), "{out}");
    let row = out
        .lines()
        .find(|l| l.starts_with("left wheel torque pulse: sign"))
        .unwrap();
    assert!(
        row.contains("NOT CHECKED") && row.contains("no encoder estimate"),
        "{row}"
    );
}

#[test]
fn an_axis_that_does_not_confirm_idle_ends_the_run() {
    let bus = ScriptBus::default();
    {
        let mut d = bus.0.borrow_mut();
        d.encoder = [true, true];
        d.answer_version = true;
        d.stuck[0] = true;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let mut out = Vec::new();
    let outcome = commission(session(&bus, &stop), &plan(), &mut out).unwrap();
    let out = String::from_utf8(out).unwrap();
    assert_eq!(outcome, Outcome::Failed, "{out}");
    let d = bus.0.borrow();
    assert!(armed(&d, 0), "{out}");
    // The left wheel is never armed after the right one stayed in closed loop.
    assert!(!armed(&d, 1), "{out}");
    assert!(torques(&d, 1).is_empty(), "{out}");
    assert!(
        out.contains("stopped: the right axis did not confirm Idle"),
        "{out}"
    );
    assert!(out.contains("right NOT confirmed Idle, left Idle"), "{out}");
}

/// Records, at each line written, whether both drives had been told to idle by then.
struct Witness {
    bus: ScriptBus,
    lines: Vec<(String, bool)>,
}

impl Write for Witness {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let idle = self.bus.0.borrow().state == [Some(AxisState::Idle); 2];
        self.lines
            .push((String::from_utf8_lossy(buf).into_owned(), idle));
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn the_drives_are_idled_before_the_stop_is_printed() {
    let bus = ScriptBus::default();
    let stop = Arc::new(AtomicBool::new(false));
    let mut s = session(&bus, &stop);
    s.arm(0, Duration::from_secs(1), Duration::from_millis(1))
        .unwrap()
        .unwrap();
    s.torque(0, 0.1);
    stop.store(true, Ordering::Relaxed);
    let mut out = Witness {
        bus: bus.clone(),
        lines: Vec::new(),
    };
    let outcome = commission(s, &plan(), &mut out).unwrap();
    assert_eq!(outcome, Outcome::Interrupted);
    let stopped = out
        .lines
        .iter()
        .find(|(l, _)| l.contains("stopped: interrupted"));
    assert_eq!(
        stopped.map(|(_, idle)| *idle),
        Some(true),
        "{:?}",
        out.lines
    );
}
