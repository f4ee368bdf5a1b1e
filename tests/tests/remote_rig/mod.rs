//! The set-up of the remote tests: iceoryx2 domains for the robot and the laptops, the
//! certificates and Zenoh configurations of both sides, the tunnels, and a robot to drive.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use e2e::*;
use iceoryx2::prelude::*;
use ipc_types::root::{ConfigSource, IpcRoot, CONFIG_ENV};
use ipc_types::{Mode, ServiceNames, StateSample};

/// One iceoryx2 domain: the test process's own (the robot: the collector records the daemon
/// there, and the harness's daemon and simulator inherit it), or one of a configuration file
/// of its own root and prefix (a laptop), whose shared memory is removed when it is dropped.
pub struct Domain {
    config: Option<PathBuf>,
    shm_prefix: String,
}

impl Domain {
    pub fn robot() -> Self {
        let root = IpcRoot::get().unwrap();
        Self {
            config: None,
            shm_prefix: root.prefix().to_string(),
        }
    }

    pub fn new(dir: &Path, name: &str) -> Self {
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
    pub fn env(&self) -> Vec<(&'static str, String)> {
        self.config
            .iter()
            .map(|c| (CONFIG_ENV, c.display().to_string()))
            .collect()
    }

    pub fn with_root<R>(&self, f: impl FnOnce(&IpcRoot) -> R) -> R {
        match &self.config {
            Some(c) => f(&IpcRoot::from_file(c, ConfigSource::Env(c.clone())).unwrap()),
            None => f(IpcRoot::get().unwrap()),
        }
    }

    /// Every service name in this domain.
    pub fn services(&self) -> Vec<String> {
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
    pub fn node(&self) -> iceoryx2::node::Node<ipc_types::Svc> {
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
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Certificates and the Zenoh configurations of both sides, from the shipped files.
pub struct Secure {
    pub certs: PathBuf,
    pub robot: PathBuf,
    pub viewer: PathBuf,
}

impl Secure {
    pub fn new(dir: &Path, port: u16) -> Self {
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
            &[("quic/[::]:7447", format!("quic/127.0.0.1:{port}"))],
        );
        let viewer = Self::write(
            dir,
            "viewer.json5",
            &certs,
            &[
                ("quic/robot.local:7447", format!("quic/localhost:{port}")),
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
    pub fn write(dir: &Path, file: &str, certs: &Path, subs: &[(&str, String)]) -> PathBuf {
        Self::write_as(dir, file, file, certs, subs)
    }

    /// [`Secure::write`] into `dir/out`.
    pub fn write_as(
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

    /// Another viewer of the same CA (`make-certs.sh --add-viewer`): its certificate has the
    /// common name `name`, and it logs in as user `name`; its Zenoh configuration.
    pub fn add_viewer(&self, dir: &Path, name: &str) -> PathBuf {
        let out = Command::new("bash")
            .arg(repo().join("deploy/tunnel/make-certs.sh"))
            .args(["--add-viewer", self.certs.to_str().unwrap(), name])
            .output()
            .expect("running make-certs.sh --add-viewer");
        assert!(
            out.status.success(),
            "make-certs.sh --add-viewer: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let users = std::fs::read_to_string(self.certs.join("users.txt")).unwrap();
        let password = users
            .lines()
            .find_map(|l| l.strip_prefix(&format!("{name}:")))
            .expect("the new user in users.txt")
            .to_string();
        let viewer_password = users
            .lines()
            .find_map(|l| l.strip_prefix("viewer:"))
            .unwrap()
            .to_string();
        self.viewer_with(
            dir,
            &format!("{name}.json5"),
            &[
                ("viewer.pem", format!("{name}.pem")),
                ("viewer.key", format!("{name}.key")),
                (
                    &format!("user: \"viewer\", password: \"{viewer_password}\""),
                    format!("user: \"{name}\", password: \"{password}\""),
                ),
            ],
        )
    }

    /// A viewer configuration with `subs` applied to the good one.
    pub fn viewer_with(&self, dir: &Path, name: &str, subs: &[(&str, String)]) -> PathBuf {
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

pub fn spawn_in(
    domain: &Domain,
    name: &'static str,
    exe: &str,
    args: &[&str],
    log: PathBuf,
) -> Proc {
    let env = domain.env();
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
    Proc::spawn_env(name, &binary(exe), args, log, &env)
}

pub fn tunnel(domain: &Domain, role: &str, zenoh: &Path, prefix: &str, log: PathBuf) -> Proc {
    tunnel_with(domain, role, zenoh, prefix, log, &[])
}

/// [`tunnel`] with `extra` arguments (`--drive-allow NAME`, `--drive`).
pub fn tunnel_with(
    domain: &Domain,
    role: &str,
    zenoh: &Path,
    prefix: &str,
    log: PathBuf,
    extra: &[&str],
) -> Proc {
    let mut args = vec![role, "--zenoh", zenoh.to_str().unwrap(), "--prefix", prefix];
    args.extend_from_slice(extra);
    spawn_in(domain, "balanced-tunnel", "balanced-tunnel", &args, log)
}

/// `balanced-log` in `domain` for `seconds`; its recording read back.
pub fn record(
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
pub fn first_remote_state(domain: &Domain, prefix: &str, timeout: Duration) -> Option<Duration> {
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
pub fn missing(states: &[u64]) -> (u64, u64) {
    let (Some(first), Some(last)) = (states.first(), states.last()) else {
        return (0, 0);
    };
    let expected = last - first + 1;
    (expected - states.len() as u64, expected)
}

pub fn port(offset: u16) -> u16 {
    20_000 + (std::process::id() % 20_000) as u16 + offset
}

/// A robot: the daemon and the simulator in this process's domain, Running (or as asked), with the
/// certificates and configurations of both sides and a collector of what the daemon publishes.
pub struct Rig {
    pub _serial: std::sync::MutexGuard<'static, ()>,
    pub robot: Domain,
    pub system: System,
    pub secure: Secure,
    pub collector: Collector,
}

impl Rig {
    pub fn start(test: &str, port_offset: u16) -> Self {
        Self::start_with(test, port_offset, &[], Mode::Running)
    }

    /// [`Rig::start`] with substitutions in the daemon's configuration, once the daemon
    /// publishes `mode`.
    pub fn start_with(
        test: &str,
        port_offset: u16,
        daemon_subs: &[(&str, String)],
        mode: Mode,
    ) -> Self {
        let serial = one_at_a_time();
        let robot = Domain::robot();
        let system = System::start(test, None, "circle", daemon_subs, &[]);
        let secure = Secure::new(&system.dir, port(port_offset));
        let collector = Collector::start(&system.name, Duration::from_secs(15));
        assert!(
            collector.wait_for_mode(mode, Duration::from_secs(20)),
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

/// A state sample no daemon would publish: how the samples a peer writes in are recognised.
pub const INJECTED_SEQ: u64 = u64::MAX - 7;

/// Every state from the first Running one on is Running: the daemon never faulted.
pub fn assert_running_throughout(states: &[StateSample], system: &System) {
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
