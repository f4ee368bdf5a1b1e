use super::*;
use ipc_types::Mode;

fn request(kind: CommandKind) -> Request {
    Request {
        kind,
        v: 0.3,
        omega: -0.25,
        sender: 0x0123_4567_89ab_cdef,
        sent_us: 1_234_567,
        seq: 42,
    }
}

#[test]
fn a_request_round_trips_and_keeps_the_daemons_fields() {
    for kind in CommandKind::ALL {
        let r = request(*kind);
        let bytes = r.encode();
        assert_eq!(Request::decode(&bytes), Ok(r));
        let command = r.command();
        assert_eq!(command.kind, kind.code());
        assert_eq!((command.v, command.omega), (0.3, -0.25));
    }
}

#[test]
fn bytes_that_are_no_request_are_named() {
    let good = request(CommandKind::SetVelocity).encode();
    assert!(matches!(
        Request::decode(&good[..47]),
        Err(WireError::Length { len: 47, .. })
    ));
    let mut v2 = good;
    v2[0] = 2;
    assert_eq!(
        Request::decode(&v2),
        Err(WireError::Version {
            what: "a request",
            found: 2
        })
    );
    let mut kind = good;
    kind[1] = 9;
    assert_eq!(Request::decode(&kind), Err(WireError::Kind(9)));
    let mut reserved = good;
    reserved[5] = 1;
    assert_eq!(Request::decode(&reserved), Err(WireError::Reserved));
    let unknown = CommandRequest {
        kind: 0,
        ..Default::default()
    };
    assert_eq!(Request::of(&unknown, 1, 2, 3), Err(WireError::Kind(0)));
}

#[test]
fn an_answer_round_trips_with_its_origin() {
    let daemon = Answer {
        response: CommandResponse {
            accepted: 1,
            mode: Mode::Running.code(),
            reason: Text::new("v = 0.3 m/s, omega = 0 rad/s"),
            ..Default::default()
        },
        origin: Origin::Daemon,
    };
    assert_eq!(Answer::decode(&daemon.encode()), Ok(daemon));
    let refusal = Answer::refusal(Mode::Disarmed.code(), "busy");
    let back = Answer::decode(&refusal.encode()).unwrap();
    assert_eq!(back.origin, Origin::Tunnel);
    assert_eq!(back.response.accepted, 0);
    assert_eq!(back.response.reason.as_str(), "busy");
    // The longest reason the daemon can give still fits.
    let long = Answer::refusal(0, &"x".repeat(500));
    assert_eq!(long.encode().len(), ANSWER_MAX_LEN);
    assert!(Answer::decode(&long.encode()).is_ok());
}

#[test]
fn bytes_that_are_no_answer_are_named() {
    assert!(matches!(
        Answer::decode(&[1, 0, 0]),
        Err(WireError::Length { .. })
    ));
    assert_eq!(Answer::decode(&[1, 2, 0, 0]), Err(WireError::Accepted(2)));
    assert_eq!(Answer::decode(&[1, 1, 0, 0, 0xff]), Err(WireError::Reason));
    assert!(matches!(
        Answer::decode(&[3, 1, 0, 0]),
        Err(WireError::Version { found: 3, .. })
    ));
}

#[test]
fn e_stops_have_their_own_key() {
    let names = ServiceNames::new("r1").unwrap();
    assert_eq!(
        Channel::of(CommandKind::EStop).key(&names),
        "balanced/r1/estop"
    );
    for kind in [
        CommandKind::Arm,
        CommandKind::Disarm,
        CommandKind::SetVelocity,
    ] {
        assert_eq!(Channel::of(kind).key(&names), "balanced/r1/command");
    }
}

#[test]
fn the_budget_refuses_past_its_count_until_the_next_period() {
    let t0 = Instant::now();
    let mut budget = Budget::new(Duration::from_millis(100), 3);
    let taken = (0..10).filter(|_| budget.take(t0)).count();
    assert_eq!(taken, 3);
    assert!(!budget.take(t0 + Duration::from_millis(99)));
    assert!(budget.take(t0 + Duration::from_millis(100)));
    assert_eq!(
        (0..10)
            .filter(|_| budget.take(t0 + Duration::from_millis(150)))
            .count(),
        2
    );
}

#[test]
fn lateness_is_measured_against_the_senders_fastest_crossing() {
    let mut fresh = Freshness::default();
    // The viewer's clock is 5 s behind the robot's; crossings take 1 ms.
    let offset = 5_000_000;
    assert_eq!(
        fresh.lateness(7, 1_000, 1_000 + offset + 1_000),
        Duration::ZERO
    );
    assert_eq!(
        fresh.lateness(7, 51_000, 51_000 + offset + 1_000),
        Duration::ZERO
    );
    // A stalled link delivers a request 2 s late.
    let late = fresh.lateness(7, 101_000, 101_000 + offset + 2_001_000);
    assert!(
        late > Duration::from_millis(1_990) && late <= Duration::from_secs(2),
        "{late:?}"
    );
    assert!(late > MAX_AGE);
    // Another viewer's clock is its own.
    assert_eq!(fresh.lateness(8, 3, 200_000_000), Duration::ZERO);
}

#[test]
fn a_slow_viewer_clock_is_followed_not_read_as_delay() {
    let mut fresh = Freshness::default();
    // The viewer's clock runs 100 ppm slow: after an hour of requests every 50 ms it reads
    // 360 ms less than the robot's has advanced.
    let mut worst = Duration::ZERO;
    for i in 0..72_000u64 {
        let robot_us = i * 50_000;
        let viewer_us = robot_us - robot_us / 10_000;
        worst = worst.max(fresh.lateness(1, viewer_us, robot_us + 1_000));
    }
    assert!(worst < Duration::from_millis(1), "{worst:?}");
}

#[test]
fn the_least_recently_heard_sender_is_forgotten_first() {
    let mut fresh = Freshness::default();
    for sender in 0..Freshness::SENDERS as u64 {
        fresh.lateness(sender, 0, 1_000 + sender);
    }
    // Sender 0 is heard again; the next new one pushes out sender 1.
    fresh.lateness(0, 10, 2_000);
    fresh.lateness(999, 0, 3_000);
    assert_eq!(fresh.senders.len(), Freshness::SENDERS);
    assert!(fresh.senders.iter().any(|e| e.0 == 0));
    assert!(!fresh.senders.iter().any(|e| e.0 == 1));
}

#[test]
fn the_report_is_written_once_a_second_and_only_for_what_was_not_done() {
    let t0 = Instant::now();
    let mut report = Report::default();
    let mut counts = Counts {
        received: 1,
        accepted: 1,
        ..Default::default()
    };
    assert_eq!(report.due(t0, counts), None, "nothing refused");
    counts.busy = 5;
    let line = report.due(t0, counts).unwrap();
    assert!(
        line.contains("busy=5") && line.contains("accepted=1"),
        "{line}"
    );
    counts.busy = 500;
    assert_eq!(report.due(t0 + Duration::from_millis(500), counts), None);
    assert!(report.due(t0 + Duration::from_secs(1), counts).is_some());
    assert_eq!(report.due(t0 + Duration::from_secs(5), counts), None);
}
