//! The set-up of the ROS 2 tests: a private network namespace (loopback only, multicast on it,
//! so no DDS discovery leaves the test), `balanced-ros` in it, and the third-party peer
//! (ros/peers/dds_peer.py, Cyclone DDS) beside it.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use e2e::*;

/// A network namespace held open by a sleeping process; others join it with `nsenter`.
pub struct NetNs {
    holder: Child,
}

impl NetNs {
    pub fn new() -> Self {
        let mut holder = Command::new("unshare")
            .args(["-n", "--", "sh", "-c"])
            .arg(
                "ip link set lo up && ip link set lo multicast on && \
                 ip route add 224.0.0.0/4 dev lo && echo ready && exec sleep 100000",
            )
            .stdout(Stdio::piped())
            .spawn()
            .expect("unshare (util-linux) and ip (iproute2): deploy/test.sh installs them");
        let mut line = String::new();
        BufReader::new(holder.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(
            line.trim(),
            "ready",
            "the network namespace could not be set up (root needed)"
        );
        Self { holder }
    }

    /// `exe args` inside the namespace.
    pub fn command(&self, exe: &Path, args: &[&str]) -> (PathBuf, Vec<String>) {
        let mut all = vec![
            "-t".to_string(),
            self.holder.id().to_string(),
            "-n".into(),
            "--".into(),
            exe.display().to_string(),
        ];
        all.extend(args.iter().map(|s| s.to_string()));
        (PathBuf::from("nsenter"), all)
    }

    /// A process inside the namespace, its stderr in `log`.
    pub fn spawn(&self, name: &'static str, exe: &Path, args: &[&str], log: PathBuf) -> Proc {
        let (nsenter, all) = self.command(exe, args);
        let all: Vec<&str> = all.iter().map(String::as_str).collect();
        Proc::spawn(name, &nsenter, &all, log)
    }

    /// Runs the DDS peer with `args` (`--iface lo` added) and returns the JSON it printed on
    /// stdout, parsed (`Null` when it printed none).
    pub fn peer(&self, args: &[&str]) -> serde_json::Value {
        let script = repo().join("ros/peers/dds_peer.py");
        let mut all = vec![script.to_str().unwrap()];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--iface", "lo"]);
        let (nsenter, all) = self.command(Path::new("python3"), &all);
        let out = Command::new(nsenter).args(&all).output().expect(
            "python3 with cyclonedds and rosbags: deploy/ros/install-peers.sh installs them",
        );
        assert!(
            out.status.success(),
            "dds_peer.py {args:?}: {}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        // `listen --out FILE` prints a summary, not JSON: the report is the file.
        match text.lines().rev().find(|l| l.starts_with('{')) {
            Some(last) => serde_json::from_str(last)
                .unwrap_or_else(|e| panic!("dds_peer.py {args:?}: {e}: {last}")),
            None => serde_json::Value::Null,
        }
    }

    /// `listen` for `seconds` on `topics`: the peer's JSON report.
    pub fn listen(&self, dir: &Path, seconds: f64, topics: &str) -> serde_json::Value {
        let out = dir.join(format!(
            "listen-{}.json",
            topics.replace([',', '='], "_").replace('/', "")
        ));
        self.peer(&[
            "listen",
            "--seconds",
            &seconds.to_string(),
            "--topics",
            topics,
            "--out",
            out.to_str().unwrap(),
        ]);
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
    }
}

impl Drop for NetNs {
    fn drop(&mut self) {
        os::child::kill_and_reap(&mut self.holder);
    }
}

/// `deploy/config/ros.toml` for the daemon of `prefix`, with substitutions.
pub fn bridge_config(dir: &Path, prefix: &str, subs: &[(&str, String)]) -> PathBuf {
    let mut all = vec![("prefix = \"balanced\"", format!("prefix = \"{prefix}\""))];
    all.extend(subs.iter().cloned());
    config(dir, "ros.toml", &all)
}

/// `balanced-ros run` in `ns` on `config`; waits until it has attached to the daemon.
pub fn start_bridge(ns: &NetNs, dir: &Path, config: &Path) -> Proc {
    let bridge = ns.spawn(
        "balanced-ros",
        &binary("balanced-ros"),
        &["run", "--config", config.to_str().unwrap()],
        dir.join("ros.log"),
    );
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while !bridge.log().contains("attached to the daemon") {
        assert!(
            std::time::Instant::now() < deadline,
            "the bridge never attached:\n{}",
            bridge.log()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    bridge
}

/// The messages of `topic` in a `listen` report.
pub fn messages<'a>(report: &'a serde_json::Value, topic: &str) -> &'a Vec<serde_json::Value> {
    report["topics"][topic]["messages"]
        .as_array()
        .unwrap_or_else(|| panic!("no {topic} in the report: {}", report["counts"]))
}

/// A ROS stamp (`{sec, nanosec}`) in nanoseconds.
pub fn stamp_ns(stamp: &serde_json::Value) -> i128 {
    stamp["sec"].as_i64().unwrap() as i128 * 1_000_000_000
        + stamp["nanosec"].as_i64().unwrap() as i128
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC now, ns: maps a ROS stamp to the daemon's clock.
pub fn realtime_minus_monotonic() -> i128 {
    let real = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i128;
    real - os::clock::monotonic_ns() as i128
}

/// A JSON number (the peer writes non-finite floats as strings).
pub fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| match v.as_str() {
        Some("NaN") => f64::NAN,
        Some("Infinity") => f64::INFINITY,
        Some("-Infinity") => f64::NEG_INFINITY,
        _ => panic!("not a number: {v}"),
    })
}
