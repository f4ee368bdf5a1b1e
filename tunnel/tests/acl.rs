//! The robot's access control as Zenoh 1.x enforces it, with real sessions over TLS on
//! loopback: the robot's configuration through `tunnel::policy`, viewers with certificates of
//! the shipped script (one allowed to drive, one not, one of another CA). Every refusal is
//! paired with a reply the same peer does get, so that a refusal is the access control's and
//! not a peer that was not connected yet.

mod common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{edited, password, robot_config, viewer, viewer_config, ALICE, BOB};
use ipc_types::ServiceNames;
use tunnel::drive::{command_key, estop_key};
use tunnel::policy::{self, Access, Role};
use zenoh::sample::Locality;
use zenoh::{Session, Wait};

/// One robot's keys and the ones its carrier uses, a channel and an offer.
const CHANNEL: &str = "iox2/v1/channel/acl/test";
const OFFER: &str = "iox2/v1/offer/acl/test/robot";
/// The longest a query takes here; one the robot drops is answered "no replies" at once.
const QUERY: Duration = Duration::from_secs(2);

fn port(offset: u16) -> u16 {
    30_000 + (std::process::id() % 20_000) as u16 + offset
}

fn robot_session(port: u16, access: &Access) -> Session {
    zenoh::open(robot_config(port, access)).wait().unwrap()
}

fn viewer_session(port: u16, name: &str) -> Option<Session> {
    zenoh::open(viewer_config(port, name)).wait().ok()
}

fn rogue_session(port: u16) -> Option<Session> {
    let (path, mut text) = viewer();
    text = edited(
        &text,
        "quic/robot.local:7447",
        &format!("quic/localhost:{port}"),
    );
    text = edited(&text, "viewer.pem", "rogue.pem");
    text = edited(&text, "viewer.key", "rogue.key");
    text = edited(&text, "0123456789abcdef", &password("viewer"));
    let config = policy::parse(&path, &text, Role::Viewer, &Access::nobody()).unwrap();
    zenoh::open(config).wait().ok()
}

/// What the robot's queryables answer: the key they were asked on, so that a reply from a
/// queryable that should not have been reached is seen as such.
fn answer_everything(robot: &Session, key: &str) -> zenoh::query::Queryable<()> {
    robot
        .declare_queryable(key)
        .callback(|q| {
            let asked = q.key_expr().to_string();
            let _ = q.reply(q.key_expr().clone(), asked).wait();
        })
        .wait()
        .unwrap()
}

/// The replies to a query on `key` (the payloads), and how long it took.
fn ask(session: &Session, key: &str) -> (Vec<String>, Duration) {
    let start = Instant::now();
    let replies = session.get(key).timeout(QUERY).wait().unwrap();
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            out.push(sample.payload().try_to_string().unwrap().to_string());
        }
    }
    (out, start.elapsed())
}

/// Waits until `session` knows a queryable on `key` (the robot's, over the link).
fn wait_for_queryable(session: &Session, key: &str) {
    let querier = session.declare_querier(key).wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !querier.matching_status().wait().unwrap().matching() {
        assert!(Instant::now() < deadline, "{key}: no queryable known");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until `session` knows a subscriber on `key`.
fn wait_for_subscriber(publisher: &zenoh::pubsub::Publisher<'_>) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !publisher.matching_status().wait().unwrap().matching() {
        assert!(Instant::now() < deadline, "no subscriber known");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn robots() -> Vec<ServiceNames> {
    vec![ServiceNames::new("r1").unwrap()]
}

#[test]
fn commands_come_only_from_the_named_certificates_and_e_stops_from_every_peer() {
    let port = port(0);
    let names = robots();
    let access = Access::drivers(&names, &[ALICE.to_string()]).unwrap();
    let robot = robot_session(port, &access);
    let (command, estop) = (command_key(&names[0]), estop_key(&names[0]));
    let _q = [
        answer_everything(&robot, &command),
        answer_everything(&robot, &estop),
        answer_everything(&robot, OFFER),
    ];
    let alice = viewer_session(port, ALICE).expect("alice's session");
    let bob = viewer_session(port, BOB).expect("bob's session");
    for viewer in [&alice, &bob] {
        wait_for_queryable(viewer, &command);
        wait_for_queryable(viewer, &estop);
    }

    // Alice drives and stops; Bob only stops.
    assert_eq!(ask(&alice, &command).0, std::slice::from_ref(&command));
    assert_eq!(ask(&alice, &estop).0, std::slice::from_ref(&estop));
    assert_eq!(ask(&bob, &estop).0, std::slice::from_ref(&estop));
    let (bob_command, took) = ask(&bob, &command);
    assert!(bob_command.is_empty(), "bob reached {bob_command:?}");
    // Dropped at the robot's ingress, the query is finished at once rather than timed out.
    assert!(took < QUERY / 2, "bob's query took {took:?}");
    // The carrier's offers are queried by every peer, as the telemetry needs.
    assert_eq!(ask(&bob, OFFER).0, [OFFER.to_string()]);

    // A wider key expression than the rules name is allowed by none of them, not even for
    // Alice: the rule's key must include the query's whole key.
    for wide in [
        "**",
        "balanced/**",
        "balanced/r1/*",
        "balanced/*/command",
        "balanced/r1/command/**",
    ] {
        for (who, viewer) in [("alice", &alice), ("bob", &bob)] {
            let (replies, _) = ask(viewer, wide);
            assert!(
                replies.is_empty(),
                "{who}'s query on {wide} reached {replies:?}"
            );
        }
    }
}

#[test]
fn nothing_is_written_into_the_robot_by_any_peer_allowed_to_drive_or_not() {
    let port = port(1);
    let names = robots();
    let access = Access::drivers(&names, &[ALICE.to_string()]).unwrap();
    let robot = robot_session(port, &access);
    let received = Arc::new(Mutex::new(Vec::<String>::new()));
    let _subs: Vec<_> = [CHANNEL.to_string(), command_key(&names[0])]
        .into_iter()
        .map(|key| {
            let received = Arc::clone(&received);
            // The robot's own samples are delivered to it as well: only the peers' count.
            robot
                .declare_subscriber(key)
                .allowed_origin(Locality::Remote)
                .callback(move |s| received.lock().unwrap().push(s.key_expr().to_string()))
                .wait()
                .unwrap()
        })
        .collect();
    let alice = viewer_session(port, ALICE).unwrap();
    let bob = viewer_session(port, BOB).unwrap();

    // The robot's own samples reach both (its way out is open)...
    let seen = Arc::new(Mutex::new(Vec::<String>::new()));
    let _viewer_subs: Vec<_> = [&alice, &bob]
        .into_iter()
        .map(|v| {
            let seen = Arc::clone(&seen);
            v.declare_subscriber(CHANNEL)
                .callback(move |s| seen.lock().unwrap().push(s.key_expr().to_string()))
                .wait()
                .unwrap()
        })
        .collect();
    let out = robot.declare_publisher(CHANNEL).wait().unwrap();
    wait_for_subscriber(&out);
    let deadline = Instant::now() + Duration::from_secs(10);
    while seen.lock().unwrap().len() < 2 {
        assert!(
            Instant::now() < deadline,
            "the robot's samples reached {:?}",
            seen.lock().unwrap()
        );
        out.put("telemetry").wait().unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }

    // ...and nothing either writes comes in, though both know the robot's subscribers.
    for viewer in [&alice, &bob] {
        for key in [CHANNEL.to_string(), command_key(&names[0])] {
            let publisher = viewer.declare_publisher(key).wait().unwrap();
            wait_for_subscriber(&publisher);
            for _ in 0..20 {
                publisher.put("written in").wait().unwrap();
                publisher.delete().wait().unwrap();
            }
        }
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        received.lock().unwrap().is_empty(),
        "written into the robot: {:?}",
        received.lock().unwrap()
    );

    // No peer's offer is taken in either: its queryable and its liveliness token.
    let _offer = bob
        .declare_queryable("iox2/v1/offer/acl/test/bob")
        .callback(|q| {
            let _ = q.reply(q.key_expr().clone(), "bob's offer").wait();
        })
        .wait()
        .unwrap();
    let _token = bob
        .liveliness()
        .declare_token("iox2/v1/offer/acl/test/bob")
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let (replies, _) = ask(&robot, "iox2/v1/offer/acl/test/bob");
    assert!(
        replies.is_empty(),
        "the robot took bob's offer: {replies:?}"
    );
    let tokens = robot
        .liveliness()
        .get("iox2/v1/offer/**")
        .timeout(QUERY)
        .wait()
        .unwrap();
    let mut offered = Vec::new();
    while let Ok(reply) = tokens.recv() {
        if let Ok(sample) = reply.result() {
            offered.push(sample.key_expr().to_string());
        }
    }
    assert!(offered.is_empty(), "the robot sees offers {offered:?}");
}

#[test]
fn with_nobody_named_the_robot_takes_no_command_not_even_an_e_stop() {
    let port = port(2);
    let names = robots();
    let robot = robot_session(port, &Access::nobody());
    let (command, estop) = (command_key(&names[0]), estop_key(&names[0]));
    // Queryables on both keys, so that only the access control can keep queries out: it does
    // not even let their declarations out (its way out has only the carrier's keys then).
    let _q = [
        answer_everything(&robot, &command),
        answer_everything(&robot, &estop),
        answer_everything(&robot, OFFER),
    ];
    for name in ["viewer", ALICE] {
        let viewer = viewer_session(port, name).unwrap();
        wait_for_queryable(&viewer, OFFER);
        assert_eq!(ask(&viewer, OFFER).0, [OFFER.to_string()], "{name}");
        for key in [&command, &estop] {
            let (replies, _) = ask(&viewer, key);
            assert!(replies.is_empty(), "{name} reached {replies:?}");
        }
    }
}

#[test]
fn a_certificate_of_another_ca_gets_nothing() {
    let port = port(3);
    let names = robots();
    let access = Access::drivers(&names, &["rogue".to_string(), "viewer".to_string()]).unwrap();
    let robot = robot_session(port, &access);
    let (command, estop) = (command_key(&names[0]), estop_key(&names[0]));
    let _q = [
        answer_everything(&robot, &command),
        answer_everything(&robot, &estop),
        answer_everything(&robot, OFFER),
    ];
    // Named as a driver or not, the TLS handshake refuses it: no link, no reply (a session
    // that does not even open gets nothing either).
    if let Some(rogue) = rogue_session(port) {
        std::thread::sleep(Duration::from_secs(2));
        for key in [command.as_str(), estop.as_str(), OFFER, "**"] {
            let (replies, _) = ask(&rogue, key);
            assert!(replies.is_empty(), "the rogue reached {replies:?} on {key}");
        }
    }
    // The same configuration with the CA's own certificate does get its answers.
    let good = viewer_session(port, "viewer").unwrap();
    wait_for_queryable(&good, &command);
    assert_eq!(ask(&good, &command).0, std::slice::from_ref(&command));
}

#[test]
fn common_names_that_no_certificate_can_carry_are_refused() {
    let names = robots();
    for bad in ["", " ", " viewer", "viewer ", "a\nb", &"x".repeat(65)] {
        let e = Access::drivers(&names, &[bad.to_string()]).unwrap_err();
        assert!(e.to_string().contains("--drive-allow"), "{e}");
    }
    assert_eq!(
        Access::drivers(&names, &[]).unwrap(),
        Access::nobody(),
        "no name, no driving"
    );
    let twice = Access::drivers(&names, &[ALICE.into(), ALICE.into()]).unwrap();
    assert_eq!(twice.driver_names(), [ALICE]);
}
