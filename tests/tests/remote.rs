//! The remote view through the real engine: two iceoryx2 domains on this machine stand for the
//! robot and the laptop (two configurations with their own root and prefix), the daemon and the
//! simulator in the first, `balanced-tunnel robot` there and `balanced-tunnel viewer` in the
//! second, over Zenoh on loopback with the shipped configurations (TLS, mutual authentication,
//! user/password) and certificates made by the shipped script. The unchanged `balanced-log`
//! and `balanced-monitor` attach on the laptop's side.

mod remote_rig;

use std::process::Command;
use std::time::{Duration, Instant};

use e2e::*;
use ipc_types::{Mode, ServiceNames, StateSample, Topic};
use remote_rig::*;

#[test]
fn the_laptop_records_the_robots_telemetry_and_nothing_else_crosses() {
    let Rig {
        _serial,
        robot,
        system,
        secure,
        collector,
    } = Rig::start("remote-view", 0);
    let dir = &system.dir;
    let laptop = Domain::new(dir, "laptop");

    let _robot_tunnel = tunnel(
        &robot,
        "robot",
        &secure.robot,
        &system.name,
        dir.join("tunnel-robot.log"),
    );
    let viewer = tunnel(
        &laptop,
        "viewer",
        &secure.viewer,
        &system.name,
        dir.join("tunnel-viewer.log"),
    );
    let first = first_remote_state(&laptop, &system.name, Duration::from_secs(20));
    eprintln!("remote: first state on the laptop {first:?} after the viewer's start");
    assert!(first.is_some(), "nothing crossed in 20 s\n{}", viewer.log());

    let rec = record(&laptop, dir, &system.name, "laptop", 5.0);
    let seqs: Vec<u64> = rec.states.iter().map(|s| s.seq).collect();
    let (lost, expected) = missing(&seqs);
    eprintln!(
        "remote: {} states of {expected} ({lost} missing), {} observer, {} loop stats, {} health, {} events",
        seqs.len(),
        rec.observers.len(),
        rec.loop_stats.len(),
        rec.health.len(),
        rec.events.len()
    );
    // 5 s at 1 kHz; the documented loss on loopback is under 0.1 % (docs/remote.md).
    assert!(
        expected >= 4000,
        "only {expected} periods crossed in 5 s\n{}",
        viewer.log()
    );
    assert!(lost * 1000 <= expected, "{lost} of {expected} states lost");
    assert!(rec.states.iter().all(|s| s.mode == Mode::Running.code()));
    assert!(
        rec.observers.len() as u64 * 100 >= expected * 99,
        "{} observer samples",
        rec.observers.len()
    );
    assert!(!rec.loop_stats.is_empty() && !rec.health.is_empty());

    // The monitor attaches as it does on the robot.
    let out = Command::new(binary("balanced-monitor"))
        .args(["--prefix", &system.name, "--once"])
        .envs(laptop.env())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "balanced-monitor on the laptop:\n{text}"
    );
    assert!(text.contains("Running"), "{text}");

    // On the laptop: the telemetry, and nothing of what stays on the robot.
    let names = ServiceNames::new(&system.name).unwrap();
    let on_laptop = laptop.services();
    let on_robot = robot.services();
    assert!(
        on_laptop.contains(&StateSample::service_name(&names)),
        "{on_laptop:?}"
    );
    for stays in [
        names.command(),
        names.config(),
        names.frames(),
        names.truth(),
    ] {
        assert!(
            on_robot.contains(&stays),
            "{stays} is not on the robot: {on_robot:?}"
        );
        assert!(
            !on_laptop.contains(&stays),
            "{stays} crossed to the laptop: {on_laptop:?}"
        );
    }
    let bus = format!("/bus/{}", system.name);
    assert!(on_robot.iter().any(|n| n.ends_with(&bus)), "{on_robot:?}");
    assert!(
        !on_laptop.iter().any(|n| n.ends_with(&bus)),
        "the CAN bus crossed: {on_laptop:?}"
    );
    drop(collector);
}

#[test]
fn peers_without_credentials_get_nothing_and_nobody_writes_into_the_robot() {
    let Rig {
        _serial,
        robot,
        system,
        secure,
        collector,
    } = Rig::start("remote-creds", 1);
    let dir = &system.dir;
    let _robot_tunnel = tunnel(
        &robot,
        "robot",
        &secure.robot,
        &system.name,
        dir.join("tunnel-robot.log"),
    );

    let cases: [(&str, Vec<(&str, String)>); 2] = [
        // A certificate from another CA.
        (
            "rogue-cert",
            vec![
                ("viewer.pem", "rogue.pem".into()),
                ("viewer.key", "rogue.key".into()),
            ],
        ),
        // The right certificate, the wrong password.
        (
            "wrong-password",
            vec![("password: \"", "password: \"x".into())],
        ),
    ];
    for (name, subs) in &cases {
        let laptop = Domain::new(dir, name);
        let zenoh = secure.viewer_with(dir, &format!("{name}.json5"), subs);
        let mut viewer = tunnel(
            &laptop,
            "viewer",
            &zenoh,
            &system.name,
            dir.join(format!("tunnel-{name}.log")),
        );
        std::thread::sleep(Duration::from_secs(2));
        let rec = record(&laptop, dir, &system.name, name, 3.0);
        assert!(
            rec.states.is_empty(),
            "{name}: {} states reached a refused peer",
            rec.states.len()
        );
        viewer.signal(libc::SIGTERM);
        viewer.wait(Duration::from_secs(5));
    }

    // The good viewer gets the view, and what is published into its copy of the state service
    // goes out through its tunnel but never into the robot's.
    let laptop = Domain::new(dir, "laptop");
    let viewer = tunnel(
        &laptop,
        "viewer",
        &secure.viewer,
        &system.name,
        dir.join("tunnel-viewer.log"),
    );
    let first = first_remote_state(&laptop, &system.name, Duration::from_secs(20));
    assert!(
        first.is_some(),
        "the good viewer sees nothing\n{}",
        viewer.log()
    );
    let node = laptop.node();
    let names = ServiceNames::new(&system.name).unwrap();
    let service = ipc_types::services::open_topic::<StateSample>(&node, &names).unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let injecting = Instant::now();
    while injecting.elapsed() < Duration::from_secs(2) {
        let sample = publisher.loan_uninit().unwrap();
        let mut state: StateSample = unsafe { std::mem::zeroed() };
        state.seq = INJECTED_SEQ;
        sample.write_payload(state).send().unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(500));
    let on_robot = collector.finish();
    assert!(on_robot.states.len() > 3000);
    assert!(
        !on_robot.states.iter().any(|s| s.seq == INJECTED_SEQ),
        "a peer wrote into the robot's state service"
    );
    assert_running_throughout(&on_robot.states, &system);
}

#[test]
fn either_tunnel_restarts_and_the_view_resumes_without_touching_the_robot() {
    let Rig {
        _serial,
        robot,
        system,
        secure,
        collector,
    } = Rig::start("remote-restart", 2);
    let dir = &system.dir;
    let laptop = Domain::new(dir, "laptop");
    let robot_tunnel = |n: u32| {
        tunnel(
            &robot,
            "robot",
            &secure.robot,
            &system.name,
            dir.join(format!("tunnel-robot-{n}.log")),
        )
    };
    let viewer_tunnel = |n: u32| {
        tunnel(
            &laptop,
            "viewer",
            &secure.viewer,
            &system.name,
            dir.join(format!("tunnel-viewer-{n}.log")),
        )
    };
    let mut robot_side = robot_tunnel(0);
    let mut viewer_side = viewer_tunnel(0);
    let resumed = |what: &str| {
        let after = first_remote_state(&laptop, &system.name, Duration::from_secs(30));
        eprintln!("remote: {what}: first state on the laptop after {after:?}");
        assert!(after.is_some(), "{what}: nothing crossed in 30 s");
    };
    resumed("start");

    // Killed without warning, then started again: the laptop's view comes back.
    viewer_side.signal(libc::SIGKILL);
    viewer_side.wait(Duration::from_secs(5));
    viewer_side = viewer_tunnel(1);
    resumed("viewer tunnel restarted");
    let after_viewer = record(&laptop, dir, &system.name, "after-viewer", 2.0);
    assert!(
        after_viewer.states.len() > 1500,
        "{} states after the viewer's restart",
        after_viewer.states.len()
    );

    robot_side.signal(libc::SIGKILL);
    robot_side.wait(Duration::from_secs(5));
    robot_side = robot_tunnel(1);
    resumed("robot tunnel restarted");
    let after_robot = record(&laptop, dir, &system.name, "after-robot", 2.0);
    assert!(
        after_robot.states.len() > 1500,
        "{} states after the robot tunnel's restart",
        after_robot.states.len()
    );

    // A clean stop is a clean exit.
    for side in [&mut robot_side, &mut viewer_side] {
        side.signal(libc::SIGTERM);
        let status = side.wait(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "{status:?}\n{}",
            side.log()
        );
    }

    // On the robot, none of it showed: every period published, Running throughout.
    let on_robot = collector.finish();
    let seqs: Vec<u64> = on_robot.states.iter().map(|s| s.seq).collect();
    let (lost, expected) = missing(&seqs);
    eprintln!(
        "robot side: {} states of {expected} during the restarts",
        seqs.len()
    );
    assert!(expected > 4000, "{expected}");
    assert_eq!(
        lost, 0,
        "the robot's own subscriber lost {lost} of {expected}"
    );
    assert_running_throughout(&on_robot.states, &system);
}

#[test]
fn a_weakened_configuration_stops_the_tunnel_with_the_reason() {
    let robot = Domain::robot();
    let dir = scratch("remote-refused");
    let secure = Secure::new(&dir, port(3));
    let plain = Secure::write_as(
        &dir,
        "robot.json5",
        "plain.json5",
        &secure.certs,
        &[("quic/[::]:7447", "tcp/127.0.0.1:7447".to_string())],
    );
    let mut refused = tunnel(&robot, "robot", &plain, "balanced", dir.join("plain.log"));
    let status = refused.wait(Duration::from_secs(10));
    assert_eq!(status.and_then(|s| s.code()), Some(1), "{}", refused.log());
    let log = refused.log();
    assert!(
        log.contains("listen/endpoints") && log.contains("tcp/127.0.0.1:7447"),
        "{log}"
    );

    let out = Command::new(binary("balanced-tunnel"))
        .args([
            "check",
            "--role",
            "robot",
            "--zenoh",
            secure.robot.to_str().unwrap(),
            "--prefix",
            "r1",
        ])
        .envs(robot.env())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("r1/state") && !text.contains("r1/command"),
        "{text}"
    );
}

#[test]
fn a_daemon_started_after_both_tunnels_gets_its_own_services() {
    // Both tunnels first, the viewer offering its copies: the robot's tunnel must not mirror
    // them (with iceoryx2's default sizes) before the daemon creates its services.
    let _serial = one_at_a_time();
    let robot = Domain::robot();
    let test = "remote-order";
    let prefix = unique(test);
    let net = scratch("remote-order-net");
    let laptop = Domain::new(&net, "laptop");
    let secure = Secure::new(&net, port(4));
    let _robot_tunnel = tunnel(
        &robot,
        "robot",
        &secure.robot,
        &prefix,
        net.join("tunnel-robot.log"),
    );
    let viewer = tunnel(
        &laptop,
        "viewer",
        &secure.viewer,
        &prefix,
        net.join("tunnel-viewer.log"),
    );
    std::thread::sleep(Duration::from_secs(3));
    let names = ServiceNames::new(&prefix).unwrap();
    let state = StateSample::service_name(&names);
    assert!(
        !robot.services().contains(&state),
        "the robot's tunnel created {state} from the viewer's offer"
    );

    let system = System::start(test, None, "circle", &[], &[]);
    let collector = Collector::start(&system.name, Duration::from_secs(15));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "{}",
        system.logs()
    );
    let first = first_remote_state(&laptop, &prefix, Duration::from_secs(20));
    assert!(first.is_some(), "nothing crossed\n{}", viewer.log());
}
