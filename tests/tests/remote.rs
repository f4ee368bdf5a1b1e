//! The remote view through the real engine: two iceoryx2 domains on this machine stand for the
//! robot and the laptop (two configurations with their own root and prefix), the daemon and the
//! simulator in the first, `balanced-tunnel robot` there and `balanced-tunnel viewer` in the
//! second, over Zenoh on loopback with the shipped configurations (TLS, mutual authentication,
//! user/password) and certificates made by the shipped script. The unchanged `balanced-log`
//! and `balanced-monitor` attach on the laptop's side.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use e2e::*;
use iceoryx2::prelude::*;
use ipc_types::root::{ConfigSource, IpcRoot, CONFIG_ENV};
use ipc_types::{Mode, ServiceNames, StateSample, Topic};

/// One iceoryx2 domain: the test process's own (the robot: the collector records the daemon
/// there, and the harness's daemon and simulator inherit it), or one of a configuration file
/// of its own root and prefix (a laptop), whose shared memory is removed when it is dropped.
struct Domain {
    config: Option<PathBuf>,
    shm_prefix: String,
}

impl Domain {
    fn robot() -> Self {
        let root = IpcRoot::get().unwrap();
        Self {
            config: None,
            shm_prefix: root.prefix().to_string(),
        }
    }

    fn new(dir: &Path, name: &str) -> Self {
        let root = dir.join(name).join("iox2");
        std::fs::create_dir_all(&root).unwrap();
        let config = dir.join(name).join("iceoryx2.toml");
        let shm_prefix = format!("e{}{}_", std::process::id(), name.replace('-', ""));
        let text = std::fs::read_to_string(repo().join("deploy/iceoryx2/iceoryx2.toml")).unwrap();
        let text = text
            .replace("/run/balanced/iceoryx2/", &format!("{}/", root.display()))
            .replace(
                "prefix = \"balanced_\"",
                &format!("prefix = \"{shm_prefix}\""),
            );
        std::fs::write(&config, text).unwrap();
        Self {
            config: Some(config),
            shm_prefix,
        }
    }

    /// The environment a process of this domain needs.
    fn env(&self) -> Vec<(&'static str, String)> {
        self.config
            .iter()
            .map(|c| (CONFIG_ENV, c.display().to_string()))
            .collect()
    }

    fn with_root<R>(&self, f: impl FnOnce(&IpcRoot) -> R) -> R {
        match &self.config {
            Some(c) => f(&IpcRoot::from_file(c, ConfigSource::Env(c.clone())).unwrap()),
            None => f(IpcRoot::get().unwrap()),
        }
    }

    /// Every service name in this domain.
    fn services(&self) -> Vec<String> {
        self.with_root(|root| {
            let mut names = Vec::new();
            ipc::Service::list(root.iceoryx2(), |s| {
                names.push(s.static_details.name().to_string());
                CallbackProgression::Continue
            })
            .unwrap();
            names
        })
    }

    /// A node in this domain, for the test itself.
    fn node(&self) -> iceoryx2::node::Node<ipc_types::Svc> {
        self.with_root(|root| {
            NodeBuilder::new()
                .config(root.iceoryx2())
                .create::<ipc_types::Svc>()
                .unwrap()
        })
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        // The laptop's processes are gone by now (declared after it, dropped before it); what a
        // killed tunnel left in shared memory goes with the domain.
        if self.config.is_none() {
            return;
        }
        for entry in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(&self.shm_prefix)
            {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// One system at a time: two daemons with four tunnels on a two-core machine measure the
/// machine, not the tunnel (the loss goal is for one robot on loopback).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Certificates and the Zenoh configurations of both sides, from the shipped files.
struct Secure {
    certs: PathBuf,
    robot: PathBuf,
    viewer: PathBuf,
}

impl Secure {
    fn new(dir: &Path, port: u16) -> Self {
        let certs = dir.join("certs");
        let out = Command::new("bash")
            .arg(repo().join("deploy/tunnel/make-certs.sh"))
            .arg(&certs)
            .arg("localhost")
            .output()
            .expect("running make-certs.sh");
        assert!(
            out.status.success(),
            "make-certs.sh: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let users = std::fs::read_to_string(certs.join("users.txt")).unwrap();
        let password = users.trim().strip_prefix("viewer:").unwrap().to_string();
        let robot = Self::write(
            dir,
            "robot.json5",
            &certs,
            &[("tls/0.0.0.0:7447", format!("tls/127.0.0.1:{port}"))],
        );
        let viewer = Self::write(
            dir,
            "viewer.json5",
            &certs,
            &[
                ("tls/robot.local:7447", format!("tls/localhost:{port}")),
                ("CHANGE-ME", password),
            ],
        );
        Self {
            certs,
            robot,
            viewer,
        }
    }

    /// `deploy/tunnel/<file>` with the certificates of `certs` and `subs` applied.
    fn write(dir: &Path, file: &str, certs: &Path, subs: &[(&str, String)]) -> PathBuf {
        Self::write_as(dir, file, file, certs, subs)
    }

    /// [`Secure::write`] into `dir/out`.
    fn write_as(
        dir: &Path,
        file: &str,
        out: &str,
        certs: &Path,
        subs: &[(&str, String)],
    ) -> PathBuf {
        let mut text = std::fs::read_to_string(repo().join("deploy/tunnel").join(file)).unwrap();
        text = text.replace("/etc/balanced/tunnel/", &format!("{}/", certs.display()));
        for (from, to) in subs {
            assert!(text.contains(from), "{from:?} not in {file}");
            text = text.replace(from, to);
        }
        let path = dir.join(out);
        std::fs::write(&path, text).unwrap();
        path
    }

    /// A viewer configuration with `subs` applied to the good one.
    fn viewer_with(&self, dir: &Path, name: &str, subs: &[(&str, String)]) -> PathBuf {
        let mut text = std::fs::read_to_string(&self.viewer).unwrap();
        for (from, to) in subs {
            assert!(
                text.contains(from),
                "{from:?} not in the viewer's configuration"
            );
            text = text.replace(from, to);
        }
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }
}

fn spawn_in(domain: &Domain, name: &'static str, exe: &str, args: &[&str], log: PathBuf) -> Proc {
    let env = domain.env();
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
    Proc::spawn_env(name, &binary(exe), args, log, &env)
}

fn tunnel(domain: &Domain, role: &str, zenoh: &Path, prefix: &str, log: PathBuf) -> Proc {
    spawn_in(
        domain,
        "balanced-tunnel",
        "balanced-tunnel",
        &[role, "--zenoh", zenoh.to_str().unwrap(), "--prefix", prefix],
        log,
    )
}

/// `balanced-log` in `domain` for `seconds`; its recording read back.
fn record(
    domain: &Domain,
    dir: &Path,
    prefix: &str,
    name: &str,
    seconds: f64,
) -> monitor::readback::Recording {
    let mcap = dir.join(format!("{name}.mcap"));
    let mut logger = spawn_in(
        domain,
        "balanced-log",
        "balanced-log",
        &[
            "--prefix",
            prefix,
            "--out",
            mcap.to_str().unwrap(),
            "--duration",
            &seconds.to_string(),
        ],
        dir.join(format!("{name}.log")),
    );
    let status = logger.wait(Duration::from_secs_f64(seconds + 20.0));
    assert!(
        status.is_some_and(|s| s.success()),
        "balanced-log in {name}: {status:?}\n{}",
        logger.log()
    );
    monitor::readback::read(&mcap).unwrap_or_else(|e| panic!("{}: {e}", mcap.display()))
}

/// Waits up to `timeout` for a state sample of the daemon (not an injected one) to arrive in
/// `domain`; how long that took.
fn first_remote_state(domain: &Domain, prefix: &str, timeout: Duration) -> Option<Duration> {
    let node = domain.node();
    let names = ServiceNames::new(prefix).unwrap();
    let start = Instant::now();
    let mut subscriber = None;
    while start.elapsed() < timeout {
        if subscriber.is_none() {
            subscriber = ipc_types::services::subscribe::<StateSample>(&node, &names).ok();
        }
        if let Some(s) = &subscriber {
            while let Ok(Some(sample)) = s.receive() {
                if sample.seq != INJECTED_SEQ {
                    return Some(start.elapsed());
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

/// Periods missing between the first and the last state recorded, and how many were expected.
fn missing(states: &[u64]) -> (u64, u64) {
    let (Some(first), Some(last)) = (states.first(), states.last()) else {
        return (0, 0);
    };
    let expected = last - first + 1;
    (expected - states.len() as u64, expected)
}

fn port(offset: u16) -> u16 {
    20_000 + (std::process::id() % 20_000) as u16 + offset
}

/// A robot: the daemon and the simulator in this process's domain, Running, with the
/// certificates and configurations of both sides and a collector of what the daemon publishes.
struct Rig {
    _serial: std::sync::MutexGuard<'static, ()>,
    robot: Domain,
    system: System,
    secure: Secure,
    collector: Collector,
}

impl Rig {
    fn start(test: &str, port_offset: u16) -> Self {
        let serial = one_at_a_time();
        let robot = Domain::robot();
        let system = System::start(test, None, "circle", &[], &[]);
        let secure = Secure::new(&system.dir, port(port_offset));
        let collector = Collector::start(&system.name, Duration::from_secs(15));
        assert!(
            collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
            "{}",
            system.logs()
        );
        Self {
            _serial: serial,
            robot,
            system,
            secure,
            collector,
        }
    }
}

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

/// A state sample no daemon would publish: how the samples a peer writes in are recognised.
const INJECTED_SEQ: u64 = u64::MAX - 7;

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

/// Every state from the first Running one on is Running: the daemon never faulted.
fn assert_running_throughout(states: &[StateSample], system: &System) {
    let running = Mode::Running.code();
    let first = states
        .iter()
        .position(|s| s.mode == running)
        .expect("never Running");
    let left = states[first..].iter().find(|s| s.mode != running);
    assert!(
        left.is_none(),
        "left Running at seq {:?}\n{}",
        left.map(|s| s.seq),
        system.logs()
    );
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
        &[("tls/0.0.0.0:7447", "tcp/127.0.0.1:7447".to_string())],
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
