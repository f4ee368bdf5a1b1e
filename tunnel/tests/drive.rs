//! Both sides of the command path in one process, each against a stand-in for the other end:
//! the robot's side ([`Robot`]) behind the real access control, with a command service served
//! by this test in place of the daemon and a Zenoh peer of an allowed certificate sending raw
//! requests (what a modified viewer could send); the viewer's side ([`Viewer`]) with a client of
//! its command service and a Zenoh peer in the robot's place.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::{robot_config, viewer_config, ALICE, BOB};
use ipc_types::services::{create_command_service, open_command_service};
use ipc_types::{CommandKind, CommandRequest, CommandResponse, Mode, ServiceNames, Text};
use tunnel::drive::robot::Robot;
use tunnel::drive::viewer::Viewer;
use tunnel::drive::{command_key, estop_key, Answer, Log, Origin, Request, BUDGET, MAX_AGE};
use tunnel::policy::Access;
use zenoh::{Session, Wait};

fn port(offset: u16) -> u16 {
    40_000 + (std::process::id() % 20_000) as u16 + offset
}

fn names(test: &str) -> ServiceNames {
    ServiceNames::new(&format!("t{}-{test}", std::process::id())).unwrap()
}

fn quiet() -> Log {
    Arc::new(|line| eprintln!("tunnel: {line}"))
}

/// The robot's session (its access control for `access`) and an allowed viewer's.
fn sessions(port: u16, access: &Access) -> (Session, Session) {
    let robot = zenoh::open(robot_config(port, access)).wait().unwrap();
    (robot, viewer_of(port, ALICE))
}

fn viewer_of(port: u16, name: &str) -> Session {
    zenoh::open(viewer_config(port, name)).wait().unwrap()
}

/// A command service served the way the daemon does, recording what reaches it.
struct StandIn {
    seen: Arc<Mutex<Vec<CommandRequest>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl StandIn {
    fn serve(names: &ServiceNames) -> Self {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let (seen, stop, names) = (Arc::clone(&seen), Arc::clone(&stop), names.clone());
            std::thread::spawn(move || {
                let node = ipc_types::services::node("drive-test-daemon").unwrap();
                let service = create_command_service(&node, &names).unwrap();
                let server = service.server_builder().create().unwrap();
                ready_tx.send(()).unwrap();
                while !stop.load(Ordering::Relaxed) {
                    while let Ok(Some(request)) = server.receive() {
                        let r = *request.payload();
                        seen.lock().unwrap().push(r);
                        let kind = CommandKind::try_from(r.kind).unwrap();
                        let _ = request.send_copy(CommandResponse {
                            accepted: 1,
                            mode: Mode::Running.code(),
                            reason: Text::new(&format!("stand-in: {kind}")),
                            ..Default::default()
                        });
                    }
                    // As the daemon: its supervision thread serves every 10 ms.
                    std::thread::sleep(Duration::from_millis(10));
                }
            })
        };
        ready_rx.recv_timeout(Duration::from_secs(10)).unwrap();
        Self {
            seen,
            stop,
            thread: Some(thread),
        }
    }

    fn seen(&self) -> Vec<CommandKind> {
        let seen = self.seen.lock().unwrap();
        seen.iter()
            .map(|r| CommandKind::try_from(r.kind).unwrap())
            .collect()
    }
}

impl Drop for StandIn {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A request as a viewer sends it, stamped `sent_us` by its clock.
fn raw(kind: CommandKind, sent_us: u64) -> Vec<u8> {
    raw_from(77, kind, sent_us)
}

/// [`raw`] from the viewer `sender`, whose clock is its own.
fn raw_from(sender: u64, kind: CommandKind, sent_us: u64) -> Vec<u8> {
    Request {
        kind,
        v: 0.1,
        omega: 0.0,
        sender,
        sent_us,
        seq: 1,
    }
    .encode()
    .to_vec()
}

/// The robot's answer to `payload` on `key`, or why there is none.
fn ask(viewer: &Session, key: &str, payload: Vec<u8>) -> Result<Answer, String> {
    let replies = viewer
        .get(key)
        .payload(payload)
        .timeout(Duration::from_secs(3))
        .wait()
        .unwrap();
    let reply = replies.recv().map_err(|e| format!("no reply: {e}"))?;
    let sample = reply.result().map_err(|e| format!("{e:?}"))?;
    Answer::decode(&sample.payload().to_bytes()).map_err(|e| e.to_string())
}

/// Waits until `viewer` knows the robot's queryable on `key`.
fn connected(viewer: &Session, key: &str) {
    let querier = viewer.declare_querier(key).wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !querier.matching_status().wait().unwrap().matching() {
        assert!(Instant::now() < deadline, "{key}: the robot is not there");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_robot_relays_the_daemons_answer_and_takes_only_e_stops_on_the_e_stop_key() {
    let names = names("relay");
    let daemon = StandIn::serve(&names);
    let access = Access::drivers(std::slice::from_ref(&names), &[ALICE.into()]).unwrap();
    let (robot_session, viewer) = sessions(port(0), &access);
    let robot = Robot::start(&robot_session, std::slice::from_ref(&names), quiet()).unwrap();
    let (command, estop) = (command_key(&names), estop_key(&names));
    connected(&viewer, &command);
    connected(&viewer, &estop);

    let arm = ask(&viewer, &command, raw(CommandKind::Arm, 1_000)).unwrap();
    assert_eq!(arm.origin, Origin::Daemon);
    assert_eq!(arm.response.accepted, 1);
    assert_eq!(arm.response.reason.as_str(), "stand-in: Arm");
    assert_eq!(arm.response.mode, Mode::Running.code());

    for kind in [
        CommandKind::Arm,
        CommandKind::Disarm,
        CommandKind::SetVelocity,
    ] {
        let refused = ask(&viewer, &estop, raw(kind, 2_000)).unwrap();
        assert_eq!(refused.origin, Origin::Tunnel, "{kind}");
        assert_eq!(refused.response.accepted, 0);
        assert!(
            refused.response.reason.as_str().contains("only e-stops"),
            "{}",
            refused.response.reason
        );
        // The mode is the daemon's last known one.
        assert_eq!(refused.response.mode, Mode::Running.code());
    }
    let stop = ask(&viewer, &estop, raw(CommandKind::EStop, 3_000)).unwrap();
    assert_eq!((stop.origin, stop.response.accepted), (Origin::Daemon, 1));

    for bytes in [vec![], vec![1, 2, 3], vec![9; 48]] {
        let refused = ask(&viewer, &command, bytes.clone()).unwrap();
        assert_eq!(refused.origin, Origin::Tunnel);
        assert!(
            refused.response.reason.as_str().contains("request"),
            "{:?}",
            refused.response.reason
        );
    }
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(daemon.seen(), [CommandKind::Arm, CommandKind::EStop]);
    let counts = robot.stop();
    assert_eq!(counts.not_estop, 3, "{counts}");
    assert_eq!(counts.malformed, 3, "{counts}");
    assert_eq!((counts.forwarded, counts.accepted), (2, 2), "{counts}");
}

#[test]
fn a_late_request_is_refused_not_replayed() {
    let names = names("late");
    let daemon = StandIn::serve(&names);
    let access = Access::drivers(std::slice::from_ref(&names), &[ALICE.into()]).unwrap();
    let (robot_session, viewer) = sessions(port(1), &access);
    let robot = Robot::start(&robot_session, std::slice::from_ref(&names), quiet()).unwrap();
    let command = command_key(&names);
    connected(&viewer, &command);

    // The viewer's clock: requests 50 ms apart by it, and by the robot's.
    let start = Instant::now();
    let viewer_us = |extra: Duration| (start.elapsed() + extra).as_micros() as u64 + 10_000_000;
    for _ in 0..3 {
        let a = ask(
            &viewer,
            &command,
            raw(CommandKind::SetVelocity, viewer_us(Duration::ZERO)),
        );
        assert_eq!(a.unwrap().origin, Origin::Daemon);
        std::thread::sleep(Duration::from_millis(50));
    }
    // One that says it was sent a second before it arrived, as a stalled link delivers it.
    let sent = viewer_us(Duration::ZERO) - 1_000_000;
    let late = ask(&viewer, &command, raw(CommandKind::SetVelocity, sent)).unwrap();
    assert_eq!(late.origin, Origin::Tunnel);
    assert!(
        late.response.reason.as_str().contains("not replayed"),
        "{}",
        late.response.reason
    );
    // Just within the limit is taken.
    let sent = viewer_us(Duration::ZERO) - (MAX_AGE.as_micros() as u64 / 2);
    let recent = ask(&viewer, &command, raw(CommandKind::SetVelocity, sent)).unwrap();
    assert_eq!(recent.origin, Origin::Daemon, "{}", recent.response.reason);
    assert_eq!(daemon.seen().len(), 4);
    assert_eq!(robot.stop().stale, 1);
}

#[test]
fn a_flood_reaches_the_daemon_at_the_budgets_rate_and_an_e_stop_still_gets_through() {
    let names = names("flood");
    let daemon = StandIn::serve(&names);
    let access = Access::drivers(std::slice::from_ref(&names), &[ALICE.into()]).unwrap();
    let (robot_session, viewer) = sessions(port(2), &access);
    let robot = Robot::start(&robot_session, std::slice::from_ref(&names), quiet()).unwrap();
    let (command, estop) = (command_key(&names), estop_key(&names));
    connected(&viewer, &command);
    // Another viewer, not allowed to drive, stops the robot during the flood.
    let bob = viewer_of(port(2), BOB);
    connected(&bob, &estop);

    // 10 kHz for one second, each request with its own fresh stamp; half-way through, Bob's
    // e-stop.
    let start = Instant::now();
    let stopping = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(500));
        let asked = Instant::now();
        let answer = ask(&bob, &estop, raw_from(78, CommandKind::EStop, 5));
        (answer, asked.elapsed())
    });
    let mut pending = Vec::new();
    let mut sent = 0u64;
    while start.elapsed() < Duration::from_secs(1) {
        let due = (start.elapsed().as_micros() / 100) as u64;
        while sent < due {
            let stamp = start.elapsed().as_micros() as u64;
            pending.push(
                viewer
                    .get(&command)
                    .payload(raw(CommandKind::SetVelocity, stamp))
                    .timeout(Duration::from_secs(5))
                    .wait()
                    .unwrap(),
            );
            sent += 1;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    let flood_s = start.elapsed().as_secs_f64();
    let (stop, stop_took) = stopping.join().unwrap();
    let (mut daemon_answers, mut busy, mut other) = (0, 0, 0);
    for replies in pending {
        match replies.recv().ok().and_then(|r| r.into_result().ok()) {
            Some(sample) => {
                let answer = Answer::decode(&sample.payload().to_bytes()).unwrap();
                match answer.origin {
                    Origin::Daemon => daemon_answers += 1,
                    Origin::Tunnel if answer.response.reason.as_str().starts_with("busy") => {
                        busy += 1
                    }
                    Origin::Tunnel => other += 1,
                }
            }
            None => other += 1,
        }
    }
    let counts = robot.stop();
    let total_s = start.elapsed().as_secs_f64();
    let reached = daemon.seen();
    eprintln!(
        "flood: {sent} requests in {flood_s:.2} s; {daemon_answers} answered by the stand-in, {busy} busy, {other} other (no reply: dropped on the full link); another viewer's e-stop answered in {:.1} ms; robot {counts}",
        stop_took.as_secs_f64() * 1e3
    );
    // Every request answered; the daemon saw at most the budget of each period.
    assert_eq!(daemon_answers + busy + other, sent as usize);
    let periods = (total_s / 0.1).ceil() as usize + 1;
    let commands = reached
        .iter()
        .filter(|k| **k == CommandKind::SetVelocity)
        .count();
    assert!(
        commands <= periods * BUDGET as usize,
        "{commands} velocity requests reached the daemon in {periods} periods"
    );
    assert!(
        commands >= BUDGET as usize,
        "only {commands} reached the daemon"
    );
    // Most of the flood is refused by the tunnel itself: over the budget (busy), or, on a loaded
    // machine where requests wait in Zenoh's queue past the age limit, stale.
    assert!(
        counts.busy + counts.stale >= sent / 2,
        "only {} busy and {} stale of {sent}",
        counts.busy,
        counts.stale
    );
    // The e-stop has its own budget and its own client: the flood did not hold it up.
    let stop = stop.unwrap();
    assert_eq!(
        (stop.origin, stop.response.accepted),
        (Origin::Daemon, 1),
        "{}",
        stop.response.reason
    );
    assert!(reached.contains(&CommandKind::EStop));
}

#[test]
fn without_a_daemon_the_robot_says_so() {
    let names = names("nodaemon");
    let access = Access::drivers(std::slice::from_ref(&names), &[ALICE.into()]).unwrap();
    let (robot_session, viewer) = sessions(port(3), &access);
    let robot = Robot::start(&robot_session, std::slice::from_ref(&names), quiet()).unwrap();
    let estop = estop_key(&names);
    connected(&viewer, &estop);
    let answer = ask(&viewer, &estop, raw(CommandKind::EStop, 1)).unwrap();
    assert_eq!(answer.origin, Origin::Tunnel);
    assert!(
        answer.response.reason.as_str().contains("no daemon"),
        "{}",
        answer.response.reason
    );
    assert_eq!(robot.stop().unanswered, 1);
}

/// A client of this process's command service for `names`, as `balanced-monitor command`.
fn command(names: &ServiceNames, kind: CommandKind, wait: Duration) -> Option<CommandResponse> {
    let node = ipc_types::services::node("drive-test-client").unwrap();
    let service = open_command_service(&node, names).unwrap();
    let client = service.client_builder().create().unwrap();
    let pending = client
        .send_copy(CommandRequest {
            kind: kind.code(),
            ..Default::default()
        })
        .unwrap();
    let deadline = Instant::now() + wait;
    while Instant::now() < deadline {
        if let Ok(Some(response)) = pending.receive() {
            return Some(*response.payload());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

#[test]
fn the_viewer_answers_for_a_robot_that_does_not_and_never_retries() {
    let names = names("viewer");
    let access = Access::drivers(std::slice::from_ref(&names), &[ALICE.into()]).unwrap();
    let (robot_session, viewer_session) = sessions(port(4), &access);
    // In the robot's place: a queryable on the command key that keeps every query unanswered
    // for a while, and answers e-stops.
    let held = Arc::new(Mutex::new(Vec::new()));
    let asked = Arc::new(Mutex::new(0u32));
    let _command = {
        let (held, asked) = (Arc::clone(&held), Arc::clone(&asked));
        robot_session
            .declare_queryable(command_key(&names))
            .callback(move |q| {
                *asked.lock().unwrap() += 1;
                held.lock().unwrap().push(q);
            })
            .wait()
            .unwrap()
    };
    let _estop = robot_session
        .declare_queryable(estop_key(&names))
        .callback(|q| {
            let request = Request::decode(&q.payload().unwrap().to_bytes()).unwrap();
            assert_eq!(request.kind, CommandKind::EStop);
            let answer = Answer {
                response: CommandResponse {
                    accepted: 1,
                    mode: Mode::Disarmed.code(),
                    reason: Text::new("e-stop"),
                    ..Default::default()
                },
                origin: Origin::Daemon,
            };
            let _ = q.reply(q.key_expr().clone(), answer.encode()).wait();
        })
        .wait()
        .unwrap();
    connected(&viewer_session, &command_key(&names));
    let timeout = Duration::from_millis(300);
    let viewer = Viewer::start(
        &viewer_session,
        std::slice::from_ref(&names),
        timeout,
        Duration::from_micros(250),
        quiet(),
    )
    .unwrap();

    let start = Instant::now();
    let answer = command(&names, CommandKind::Arm, Duration::from_secs(2)).expect("an answer");
    let took = start.elapsed();
    assert_eq!(answer.accepted, 0);
    assert!(
        answer.reason.as_str().contains("no answer from the robot"),
        "{}",
        answer.reason
    );
    assert!(
        took >= timeout && took < timeout * 2,
        "answered after {took:?}"
    );
    let stop = command(&names, CommandKind::EStop, Duration::from_secs(2)).expect("an answer");
    assert_eq!(
        (stop.accepted, stop.mode),
        (1, Mode::Disarmed.code()),
        "{}",
        stop.reason
    );
    // The unanswered one was sent once and never again.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(*asked.lock().unwrap(), 1);
    held.lock().unwrap().clear();
    let counts = viewer.stop();
    assert_eq!((counts.unanswered, counts.accepted), (1, 1), "{counts}");
}
