//! The set-up of the ROS 2 tests: a private network namespace (loopback only, multicast on it,
//! so no discovery leaves the test), `balanced-ros` in it, and the third-party peers beside it
//! (ros/peers/: Cyclone DDS, and Zenoh as router and rmw_zenoh peer).
// Each test binary that includes this module uses a part of it.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use e2e::*;
use ipc_types::{LoopInput, Mode, StateSample};
use serde_json::Value;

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
        self.run_peer("dds_peer.py", args, &["--iface", "lo"])
    }

    /// The rmw_zenoh peer with `args`: a client of the router at `router` (as rmw_zenoh advises
    /// for tools; a router forwards between peers only with gossip), no scouting.
    pub fn zenoh_peer(&self, router: &str, args: &[&str]) -> serde_json::Value {
        self.run_peer(
            "zenoh_peer.py",
            args,
            &["--connect", router, "--no-scouting", "--mode", "client"],
        )
    }

    /// A stand-in for `rmw_zenohd` (zenoh_peer.py's router) listening at `endpoint`.
    pub fn zenoh_router(&self, dir: &Path, endpoint: &str) -> Proc {
        let script = repo().join("ros/peers/zenoh_peer.py");
        let line = format!(
            "exec python3 {} router --listen {endpoint} --no-scouting --seconds 600 1>&2",
            script.display()
        );
        let router = self.spawn(
            "zenoh-router",
            Path::new("sh"),
            &["-c", &line],
            dir.join("router.log"),
        );
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while !router.log().contains("\"ready\"") {
            assert!(
                std::time::Instant::now() < deadline,
                "the router never got ready:\n{}",
                router.log()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        router
    }

    fn run_peer(&self, script: &str, args: &[&str], extra: &[&str]) -> serde_json::Value {
        let script = repo().join("ros/peers").join(script);
        let mut all = vec![script.to_str().unwrap()];
        all.extend_from_slice(args);
        all.extend_from_slice(extra);
        let (nsenter, all) = self.command(Path::new("python3"), &all);
        let out = Command::new(nsenter)
            .args(&all)
            .output()
            .expect("python3 with cyclonedds, rosbags and eclipse-zenoh: deploy/ros/install-peers.sh installs them");
        assert!(
            out.status.success(),
            "{} {args:?}: {}\n{}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        // `listen --out FILE` prints a summary, not JSON: the report is the file.
        match text.lines().rev().find(|l| l.starts_with('{')) {
            Some(last) => serde_json::from_str(last)
                .unwrap_or_else(|e| panic!("{} {args:?}: {e}: {last}", script.display())),
            None => serde_json::Value::Null,
        }
    }

    /// A JSON report the peer writes to `--out FILE` (`args` without it).
    pub fn report(&self, dir: &Path, name: &str, run: impl FnOnce(&[&str])) -> serde_json::Value {
        let out = dir.join(format!("{name}.json"));
        run(&["--out", out.to_str().unwrap()]);
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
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

/// commands.accel_limit_m_s2 of deploy/config/paper.toml: a zero is reached at this rate.
pub const ACCEL: f64 = 0.5;
/// cmd_vel.timeout_ms of deploy/config/ros.toml.
pub const TIMEOUT_S: f64 = 0.25;
/// robot.toml's wheel radius and track.
pub const R: f64 = 0.065;
pub const TRACK: f64 = 0.36;

/// The rmw_zenoh router's endpoint inside a test's namespace.
pub const ROUTER: &str = "tcp/127.0.0.1:7447";

/// A balancing robot, a collector on it, the namespace, and the bridge in it.
pub struct Rig {
    pub system: System,
    pub collector: Collector,
    pub ns: NetNs,
    /// The stand-in rmw_zenohd, for `middleware = "zenoh"`.
    pub router: Option<Proc>,
    pub bridge: Proc,
}

/// [`Rig`]: daemon and simulator on `reference` (substitutions of deploy/config/paper.toml),
/// the bridge with `subs` applied to deploy/config/ros.toml; with `zenoh`, on rmw_zenoh through
/// a router at [`ROUTER`].
pub fn rig(test: &str, reference: &[(&str, String)], subs: &[(&str, String)], zenoh: bool) -> Rig {
    let system = System::start(test, None, "calm", reference, &[]);
    // deploy/config/paper.toml arms on start (control.arm_on_start).
    let collector = Collector::start(&system.name, Duration::from_secs(20));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(20)),
        "never Running\n{}",
        system.logs()
    );
    let ns = NetNs::new();
    let mut subs = subs.to_vec();
    let router = zenoh.then(|| {
        let text = std::fs::read_to_string(repo().join("deploy/ros/zenoh.json5"))
            .unwrap()
            .replace("tcp/localhost:7447", ROUTER);
        let path = system.dir.join("ros-zenoh.json5");
        std::fs::write(&path, text).unwrap();
        subs.push(("middleware = \"dds\"", "middleware = \"zenoh\"".into()));
        subs.push((
            "# zenoh_config = \"/etc/balanced/ros-zenoh.json5\"",
            format!("zenoh_config = \"{}\"", path.display()),
        ));
        ns.zenoh_router(&system.dir, ROUTER)
    });
    let config = bridge_config(&system.dir, &system.name, &subs);
    let bridge = start_bridge(&ns, &system.dir, &config);
    Rig {
        system,
        collector,
        ns,
        router,
        bridge,
    }
}

pub fn cmd_vel_on(stamped: bool) -> Vec<(&'static str, String)> {
    vec![
        ("enabled = false", "enabled = true".into()),
        ("stamped = false", format!("stamped = {stamped}")),
    ]
}

pub fn velocity_inputs(states: &[StateSample]) -> Vec<&StateSample> {
    states
        .iter()
        .filter(|s| s.input == LoopInput::SetVelocity.code())
        .collect()
}

/// The state sample nearest to a ROS stamp, and how far from it (ns).
pub fn state_at<'a>(
    states: &'a [StateSample],
    stamp: &Value,
    offset: i128,
) -> (&'a StateSample, i128) {
    let mono = stamp_ns(stamp) - offset;
    let s = states
        .iter()
        .min_by_key(|s| (s.t_ns as i128 - mono).abs())
        .expect("state samples");
    (s, (s.t_ns as i128 - mono).abs())
}

pub fn yaw(q: &Value) -> f64 {
    let (z, w) = (num(&q["z"]), num(&q["w"]));
    assert_eq!(
        (num(&q["x"]), num(&q["y"])),
        (0.0, 0.0),
        "a planar rotation: {q}"
    );
    2.0 * z.atan2(w)
}

pub fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

pub fn assert_close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: {a} vs {b}"
    );
}

pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Every topic of a `listen` report decodes from plain CDR and agrees with the daemon's
/// recording: each `/odom` is the state sample of its stamp, and so on (docs/ros2.md, "Tests").
pub fn assert_topics_agree(
    report: &Value,
    rec: &Recording,
    offset: i128,
    seconds: f64,
    bridge_log: &str,
) {
    for topic in [
        "odom",
        "tf",
        "imu",
        "battery_state",
        "joint_states",
        "diagnostics",
    ] {
        let m = messages(report, topic);
        assert!(!m.is_empty(), "no {topic}\n{}", bridge_log);
        assert!(
            m.iter().all(|m| m["encapsulation"] == "0001"),
            "{topic}: not plain CDR_LE"
        );
        eprintln!(
            "{topic}: {} messages in {seconds} s ({:.1} Hz)",
            m.len(),
            m.len() as f64 / seconds
        );
    }
    // 50 Hz from a 500 Hz loop: decimated, not every sample.
    let odom = messages(report, "odom");
    let hz = odom.len() as f64 / seconds;
    assert!(
        (25.0..=60.0).contains(&hz),
        "/odom at {hz:.1} Hz, configured 50"
    );

    for m in odom {
        let d = &m["data"];
        assert_eq!(
            (
                d["header"]["frame_id"].as_str(),
                d["child_frame_id"].as_str()
            ),
            (Some("odom"), Some("base_link"))
        );
        let (st, dt) = state_at(&rec.states, &d["header"]["stamp"], offset);
        assert!(
            dt < 1_000_000,
            "no state within 1 ms of the stamp ({dt} ns)"
        );
        let p = &d["pose"]["pose"];
        assert_close(num(&p["position"]["x"]), st.x_world, "x");
        assert_close(num(&p["position"]["y"]), st.y_world, "y");
        assert!(wrap(yaw(&p["orientation"]) - st.delta).abs() < 1e-9, "yaw");
        assert_close(num(&d["twist"]["twist"]["linear"]["x"]), st.v, "v");
        assert_close(num(&d["twist"]["twist"]["angular"]["z"]), st.omega, "omega");
        for cov in [&d["pose"]["covariance"], &d["twist"]["covariance"]] {
            let c: Vec<f64> = cov.as_array().unwrap().iter().map(num).collect();
            assert_eq!(c.len(), 36);
            for (i, v) in c.iter().enumerate() {
                if i % 7 == 0 {
                    assert!(*v > 0.0, "a zero variance on the diagonal: {c:?}");
                } else {
                    assert_eq!(*v, 0.0);
                }
            }
        }
    }
    for m in messages(report, "tf") {
        let t = &m["data"]["transforms"][0];
        let (st, _) = state_at(&rec.states, &t["header"]["stamp"], offset);
        assert_eq!(t["child_frame_id"], "base_link");
        assert_close(num(&t["transform"]["translation"]["x"]), st.x_world, "tf x");
    }
    for m in messages(report, "imu") {
        let d = &m["data"];
        assert_eq!(
            num(&d["orientation_covariance"][0]),
            -1.0,
            "no orientation estimate"
        );
        let (st, _) = state_at(&rec.states, &d["header"]["stamp"], offset);
        assert_close(num(&d["angular_velocity"]["y"]), st.theta_dot, "pitch rate");
        assert_close(num(&d["angular_velocity"]["z"]), st.omega, "yaw rate");
    }
    for m in messages(report, "joint_states") {
        let d = &m["data"];
        assert_eq!(
            d["name"],
            serde_json::json!(["left_wheel_joint", "right_wheel_joint"])
        );
        let (st, _) = state_at(&rec.states, &d["header"]["stamp"], offset);
        let v: Vec<f64> = d["velocity"].as_array().unwrap().iter().map(num).collect();
        assert!(
            (v[0] - (st.v - st.omega * TRACK / 2.0) / R).abs() < 1e-9,
            "left wheel rate"
        );
        assert!(
            (v[1] - (st.v + st.omega * TRACK / 2.0) / R).abs() < 1e-9,
            "right wheel rate"
        );
    }
    let volts: Vec<f32> = rec.health.iter().map(|h| h.battery_v).collect();
    for m in messages(report, "battery_state") {
        let d = &m["data"];
        let v = num(&d["voltage"]) as f32;
        assert!(volts.contains(&v), "voltage {v} is no health sample's");
        let pct = num(&d["percentage"]);
        assert!((0.0..=1.0).contains(&pct), "percentage {pct}");
        assert!(
            num(&d["charge"]).is_nan() && num(&d["temperature"]).is_nan(),
            "unmeasured as NaN"
        );
    }
    let diag = &messages(report, "diagnostics").last().unwrap()["data"]["status"];
    let controller = diag
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "balanced: controller")
        .expect("the controller's status");
    assert_eq!(controller["message"], "Running");
}

/// The `publish` arguments of a driving stream: 20 Hz for 3 s, each message's linear.x its own
/// (0.2 + k·1e-4), so that each is found in the loop's inputs.
pub const DRIVE_STREAM: [&str; 14] = [
    "publish",
    "--unstamped",
    "--v",
    "0.2",
    "--w",
    "0.1",
    "--v-step",
    "0.0001",
    "--rate",
    "20",
    "--seconds",
    "3",
    "--wait-match",
    "5",
];

/// A [`DRIVE_STREAM`] (the peer's report `sent`) drove the robot and its end brought the
/// reference to rest: at least half of the messages reached the loop as its velocity input (the
/// latencies printed), the reference reached the stream's speed, and it was at rest within the
/// bridge's timeout + v/a + 0.25 s of the last message, after the bridge's zero.
pub fn assert_stream_drove_then_rested(
    label: &str,
    sent: &Value,
    rec: &Recording,
    offset: i128,
    bridge_log: &str,
) {
    let inputs = velocity_inputs(&rec.states);
    let sends = sent["sends"]
        .as_array()
        .expect("the peer lists its sends (--v-step)");
    let mut latencies_ms: Vec<f64> = sends
        .iter()
        .filter_map(|s| {
            let (real, v) = (s[0].as_i64().unwrap() as i128, num(&s[1]));
            inputs
                .iter()
                .find(|st| st.input_v == v)
                .map(|st| (st.t_ns as i128 + offset - real) as f64 * 1e-6)
        })
        .collect();
    latencies_ms.sort_by(f64::total_cmp);
    assert!(
        latencies_ms.len() * 2 >= sends.len(),
        "{label}: only {} of {} messages reached the loop\n{bridge_log}",
        latencies_ms.len(),
        sends.len()
    );
    eprintln!(
        "{label} /cmd_vel -> loop input: {} of {} messages, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        latencies_ms.len(),
        sends.len(),
        percentile(&latencies_ms, 0.5),
        percentile(&latencies_ms, 0.99),
        latencies_ms.last().unwrap()
    );
    let v_ref_max = rec.states.iter().map(|s| s.v_ref).fold(0.0, f64::max);
    assert!(
        v_ref_max > 0.19,
        "{label}: the reference reached only {v_ref_max} m/s"
    );
    // The stream stops: one zero after the bridge's timeout, then the acceleration ramp.
    let last = sends.last().unwrap();
    let (last_send, last_v) = (last[0].as_i64().unwrap() as i128, num(&last[1]));
    let at_rest = rec
        .states
        .iter()
        .find(|s| s.t_ns as i128 + offset > last_send && s.v_ref == 0.0 && s.omega_ref == 0.0)
        .expect("the reference never came to rest");
    let rest_s = (at_rest.t_ns as i128 + offset - last_send) as f64 * 1e-9;
    let bound = TIMEOUT_S + last_v / ACCEL + 0.25;
    eprintln!("{label} stream stopped -> reference at rest: {rest_s:.3} s (bound {bound:.3} s)");
    assert!(
        rest_s <= bound,
        "{label}: at rest {rest_s:.3} s after the last message, bound {bound:.3} s"
    );
    assert!(
        bridge_log.contains("went quiet"),
        "{label}: no zero after the stream\n{bridge_log}"
    );
}
