//! One controller per bus, against the daemon process and the scripted robot on the shm bus:
//! a daemon that was never armed sends the drives nothing; a daemon that hears another
//! controller from its start does not arm and says why; another controller's frame while it
//! runs faults it with the frame and the node named, and it idles both drives.

mod support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use drivers::{CanBus, ControlMode, InputMode, Message, NodeId, ShmBus, ShmBusConfig};
use ipc_types::services::{node, subscribe};
use ipc_types::{Cause, EventSample, Mode, ServiceNames, StateSample};
use support::*;

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The torque the other controller sends: no frame of the daemon's carries it.
const FOREIGN_NM: f32 = 0.375;

/// Another controller on the robot's bus, streaming torques to node 0 every millisecond.
struct OtherController {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl OtherController {
    fn start(bus: &str) -> Self {
        let mut endpoint = ShmBus::open(
            bus,
            &format!("other-controller-{}", std::process::id()),
            ShmBusConfig::default(),
        )
        .expect("the other controller joins the bus");
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            while !stop2.load(Ordering::Relaxed) {
                let _ = endpoint.send(
                    &Message::SetInputTorque {
                        node: NodeId::new(0).unwrap(),
                        torque_nm: FOREIGN_NM,
                    }
                    .encode(),
                );
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for OtherController {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What the daemon sent the drives: everything the robot received but the other controller's.
fn from_daemon(robot: &FakeRobot) -> Vec<Received> {
    robot
        .received()
        .into_iter()
        .filter(|r| torque(&r.message, 0) != Some(FOREIGN_NM))
        .collect()
}

fn events_until(prefix: &str, timeout: Duration, n: usize) -> Vec<EventSample> {
    let names = ServiceNames::new(prefix).unwrap();
    let ipc = node(&format!("{prefix}-events")).unwrap();
    let deadline = Instant::now() + timeout;
    let mut sub = None;
    let mut seen = Vec::new();
    while Instant::now() < deadline && seen.len() < n {
        if sub.is_none() {
            sub = subscribe::<EventSample>(&ipc, &names).ok();
        }
        if let Some(s) = &sub {
            while let Ok(Some(e)) = s.receive() {
                seen.push(*e);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

#[test]
fn a_daemon_that_was_never_armed_sends_the_drives_nothing() {
    let _serial = serial();
    let name = unique("silent");
    let robot = FakeRobot::start(&name);
    let mut daemon = Daemon::start(
        "silent",
        &name,
        &name,
        &[("arm_on_start = true", "arm_on_start = false")],
    );
    // Up and publishing: it is in Init, has had a second to send anything.
    let names = ServiceNames::new(&name).unwrap();
    let ipc = node("silent-monitor").unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let states = loop {
        if let Ok(s) = subscribe::<StateSample>(&ipc, &names) {
            break s;
        }
        assert!(Instant::now() < deadline, "no state\n{}", daemon.log());
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_secs(1));
    let mut modes = Vec::new();
    while let Ok(Some(s)) = states.receive() {
        modes.push(s.mode);
    }
    assert!(!modes.is_empty() && modes.iter().all(|m| *m == Mode::Init.code()));
    // And a SIGTERM stops it without a word to the drives either.
    daemon.signal(libc::SIGTERM);
    assert!(daemon
        .wait(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    std::thread::sleep(Duration::from_millis(50));
    let sent = robot.received();
    assert!(
        sent.is_empty(),
        "{} frames to the drives before any arm, first {:?}",
        sent.len(),
        sent.first()
    );
}

#[test]
fn a_daemon_that_hears_another_controller_from_its_start_does_not_arm() {
    let _serial = serial();
    let name = unique("nottwo");
    let robot = FakeRobot::start(&name);
    let _other = OtherController::start(&name);
    std::thread::sleep(Duration::from_millis(100));
    // The shipped configuration arms on start.
    let daemon = Daemon::start("nottwo", &name, &name, &[]);
    let events = events_until(&name, Duration::from_secs(10), 2);
    let texts: Vec<&str> = events.iter().map(|e| e.detail.as_str()).collect();
    assert_eq!(
        texts,
        [
            "another controller on the bus: Set_Input_Torque (0x00e) to node 0; drives left alone",
            texts.get(1).copied().unwrap_or("none"),
        ],
        "{}",
        daemon.log()
    );
    assert!(
        texts[1].starts_with(
            "arm refused: another controller on the bus: Set_Input_Torque (0x00e) to node 0 "
        ),
        "{texts:?}"
    );
    for e in &events {
        assert_eq!(
            (e.from, e.to, e.cause),
            (
                Mode::Init.code(),
                Mode::Init.code(),
                Cause::ForeignController.code()
            )
        );
    }
    std::thread::sleep(Duration::from_millis(500));
    let sent = from_daemon(&robot);
    assert!(sent.is_empty(), "the daemon touched the drives: {sent:?}");
    let log = daemon.log();
    assert!(log.contains("arm refused: another controller"), "{log}");
}

#[test]
fn another_controllers_frame_while_running_faults_and_idles_both_drives() {
    let _serial = serial();
    let name = unique("intrude");
    let robot = FakeRobot::start(&name);
    let daemon = Daemon::start("intrude", &name, &name, &[]);
    let armed = |r: &[Received]| {
        [0u8, 1]
            .iter()
            .all(|n| r.iter().any(|x| is_closed_loop_command(&x.message, *n)))
    };
    assert!(
        robot.wait_for(Duration::from_secs(10), armed),
        "never armed\n{}",
        daemon.log()
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut other = ShmBus::open(
        &name,
        &format!("mode-setter-{}", std::process::id()),
        ShmBusConfig::default(),
    )
    .unwrap();
    let since = robot.started.elapsed();
    // One frame is enough: a controller mode for the left drive.
    other
        .send(
            &Message::SetControllerMode {
                node: NodeId::new(1).unwrap(),
                control_mode: ControlMode::VelocityControl,
                input_mode: InputMode::Passthrough,
            }
            .encode(),
        )
        .unwrap();
    let events = events_until(&name, Duration::from_secs(5), 3);
    let fault = events
        .iter()
        .find(|e| e.to == Mode::Fault.code())
        .unwrap_or_else(|| panic!("no fault: {events:?}\n{}", daemon.log()));
    assert_eq!(
        (fault.from, fault.cause),
        (Mode::Running.code(), Cause::ForeignController.code())
    );
    assert_eq!(
        fault.detail.as_str(),
        "another controller on the bus: Set_Controller_Mode (0x02b) to node 1"
    );
    let idle = |r: &[Received]| {
        [0u8, 1].iter().all(|n| {
            r.iter()
                .any(|x| x.at > since && is_idle_command(&x.message, *n))
        })
    };
    assert!(
        robot.wait_for(Duration::from_secs(5), idle),
        "both drives not idled\n{}",
        daemon.log()
    );
    // No torque but zero from the fault on.
    let torques: Vec<f32> = robot
        .received()
        .iter()
        .filter(|x| x.at > since)
        .skip_while(|x| !is_idle_command(&x.message, 0))
        .filter_map(|x| torque(&x.message, 0))
        .collect();
    assert!(torques.iter().all(|t| *t == 0.0), "{torques:?}");
}
