//! The clients against real processes over real iceoryx2 shared memory.
//!
//! The fixture is this test binary itself, re-run as a separate process with
//! `FIXTURE_ENV` set (see [`fixture_process`]): it creates the daemon's and the simulator's
//! services under a unique prefix and publishes synthetic samples at 1 kHz, each carrying its
//! sequence number, so the tests can check that nothing was lost. It can also serve the command
//! service.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::*;
use ipc_types::services::{create_command_service, create_topic, node};
use ipc_types::{
    histogram_bucket, Cause, CommandKind, CommandResponse, EventSample, FixedText, FrameDirection,
    FrameSample, LatencySummary, LoopStatsSample, Mode, ObserverSample, ServiceNames, StateSample,
    TruthSample, HISTOGRAM_BUCKETS, HISTOGRAM_UPPER_NS,
};
use serde::{Deserialize, Serialize};
use serde_json::Value;

const FIXTURE_ENV: &str = "BALANCED_MONITOR_TEST_FIXTURE";
/// Generous: only reached when something is broken (these machines stall, never for seconds).
const PATIENCE: Duration = Duration::from_secs(30);
const MONITOR: &str = env!("CARGO_BIN_EXE_balanced-monitor");
const LOG: &str = env!("CARGO_BIN_EXE_balanced-log");

// ---------------------------------------------------------------------------------------------
// The fixture publisher.

#[derive(Debug, Clone, Serialize, Deserialize)]
struct FixtureSpec {
    prefix: String,
    /// Control periods to publish; 0 publishes until killed.
    count: u64,
    /// Wait until every service has a subscriber before publishing the first sample.
    wait_for_subscribers: bool,
    /// Create the truth service this long after the daemon's services (0: at once).
    truth_delay_ms: u64,
    /// Exit as soon as `count` periods are published (the daemon going away).
    exit_when_done: bool,
    /// Serve the command service.
    command_server: bool,
}

impl FixtureSpec {
    fn new(prefix: &str) -> Self {
        Self {
            prefix: prefix.to_string(),
            count: 0,
            wait_for_subscribers: false,
            truth_delay_ms: 0,
            exit_when_done: false,
            command_server: false,
        }
    }
}

/// Loop statistics are published every this many periods.
const STATS_EVERY: u64 = 20;
/// Transitions published in the first periods: a fault and a re-arm.
const EVENTS: [(Mode, Mode, Cause, &str); 5] = [
    (Mode::Init, Mode::Arming, Cause::Arm, "arm on start"),
    (
        Mode::Arming,
        Mode::Running,
        Cause::Armed,
        "both drives closed-loop",
    ),
    (
        Mode::Running,
        Mode::Fault,
        Cause::Tilt,
        "tilt 1.3 rad beyond the 0.8 rad limit",
    ),
    (Mode::Fault, Mode::Arming, Cause::Arm, "arm command"),
    (
        Mode::Arming,
        Mode::Running,
        Cause::Armed,
        "both drives closed-loop",
    ),
];

/// The upper edge of the bucket holding 45 µs: the 99th of the 100 samples below.
const WAKEUP_P99_NS: u64 = HISTOGRAM_UPPER_NS[histogram_bucket(45_000)];

fn wakeup_histogram() -> LatencySummary {
    let mut histogram = [0; HISTOGRAM_BUCKETS];
    histogram[histogram_bucket(7_000)] = 90;
    histogram[histogram_bucket(45_000)] = 9;
    histogram[histogram_bucket(1_500_000)] = 1;
    LatencySummary {
        count: 100,
        min_ns: 6_000,
        mean_ns: 30_000,
        max_ns: 1_500_000,
        histogram,
    }
}

fn state(k: u64, t_ns: u64) -> StateSample {
    let x = k as f64 * 1e-3;
    StateSample {
        seq: k,
        t_ns,
        mode: Mode::Running.code(),
        cause: Cause::Armed.code(),
        t_ref: x,
        x_world: x,
        y_world: 2.0 * x,
        delta: 0.5,
        v: 0.2,
        theta: 0.02,
        theta_dot: -0.1,
        omega: 0.1,
        x_ref: x + 0.1,
        y_ref: 2.0 * x - 0.05,
        delta_ref: 0.51,
        v_ref: 0.2,
        omega_ref: 0.1,
        x_e: 0.1,
        y_e: -0.05,
        delta_e: 0.01,
        c_theta: 0.2,
        c_delta: 0.1,
        tau_right: 0.3,
        tau_left: 0.1,
        ..Default::default()
    }
}

/// Frames a period: four received (one with a 29-bit identifier, every tenth period one an RTR
/// request), two sent.
const FRAMES_PER_PERIOD: u64 = 6;

fn frame(k: u64, j: u64, t_ns: u64) -> FrameSample {
    let ids = [0x009, 0x029, 0x7A1, 0x18FF_0001, 0x00E, 0x02E];
    let rtr = j == 2 && k.is_multiple_of(10);
    let dlc = (j + 3).min(8) as u8;
    let mut data = [0u8; 8];
    if !rtr {
        for (i, b) in data.iter_mut().take(dlc as usize).enumerate() {
            *b = (k as u8).wrapping_add(i as u8 * 17);
        }
    }
    FrameSample {
        seq: FRAMES_PER_PERIOD * k + j,
        // 1 ns apart: the next period's first frame is always later (a publication between).
        t_ns: t_ns + j,
        period: k,
        id: ids[j as usize],
        direction: if j < 4 {
            FrameDirection::Rx
        } else {
            FrameDirection::Tx
        }
        .code(),
        extended: u8::from(j == 3),
        rtr: u8::from(rtr),
        dlc,
        data,
    }
}

fn d_hat(k: u64) -> [f64; 3] {
    [k as f64 * 1e-6, -0.5, 0.25]
}

fn d_true(k: u64) -> [f64; 3] {
    [k as f64 * 1e-6 + 0.01, -0.45, 0.2]
}

fn now_ns() -> u64 {
    monitor::tap::monotonic_ns()
}

fn answer(kind: u8, v: f64, omega: f64) -> CommandResponse {
    let (ok, reason) = match CommandKind::try_from(kind) {
        Ok(CommandKind::SetVelocity) if v.abs() > 0.5 || omega.abs() > 1.0 => (
            false,
            format!("v = {v} m/s, ω = {omega} rad/s outside ±0.5 m/s, ±1 rad/s"),
        ),
        Ok(CommandKind::SetVelocity) => (true, format!("tracking v = {v} m/s, ω = {omega} rad/s")),
        Ok(k) => (true, format!("{} done", k.name())),
        Err(e) => (false, e.to_string()),
    };
    CommandResponse {
        accepted: ok as u8,
        mode: Mode::Running.code(),
        reason: FixedText::new(&reason),
        ..Default::default()
    }
}

fn say(line: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "fixture: {line}");
    let _ = out.flush();
}

fn run_fixture(spec: FixtureSpec) {
    let names = ServiceNames::new(&spec.prefix).expect("prefix");
    let node = node(&format!("fixture-{}", std::process::id())).expect("node");
    let state_svc = create_topic::<StateSample>(&node, &names).expect("state service");
    let observer_svc = create_topic::<ObserverSample>(&node, &names).expect("observer service");
    let stats_svc = create_topic::<LoopStatsSample>(&node, &names).expect("stats service");
    let events_svc = create_topic::<EventSample>(&node, &names).expect("events service");
    let frames_svc = create_topic::<FrameSample>(&node, &names).expect("frames service");
    let frames_pub = frames_svc.publisher_builder().create().expect("publisher");
    let state_pub = state_svc.publisher_builder().create().expect("publisher");
    let observer_pub = observer_svc
        .publisher_builder()
        .create()
        .expect("publisher");
    let stats_pub = stats_svc.publisher_builder().create().expect("publisher");
    let events_pub = events_svc.publisher_builder().create().expect("publisher");
    let server = spec.command_server.then(|| {
        create_command_service(&node, &names)
            .expect("command service")
            .server_builder()
            .create()
            .expect("server")
    });
    let started = Instant::now();
    let mut truth = None;
    let open_truth = |truth: &mut Option<_>| {
        if truth.is_none() && started.elapsed() >= Duration::from_millis(spec.truth_delay_ms) {
            let svc = create_topic::<TruthSample>(&node, &names).expect("truth service");
            let publisher = svc.publisher_builder().create().expect("publisher");
            *truth = Some((svc, publisher));
        }
    };
    open_truth(&mut truth);
    let serve = || {
        // History reaches a late subscriber only when the publisher updates its connections;
        // events are rare, so the publisher does it on its own schedule, as a daemon must.
        let _ = events_pub.update_connections();
        if let Some(server) = &server {
            while let Ok(Some(request)) = server.receive() {
                let r = *request.payload();
                let _ = request.send_copy(answer(r.kind, r.v, r.omega));
            }
        }
    };
    say("ready");
    if spec.wait_for_subscribers {
        loop {
            open_truth(&mut truth);
            let counts = [
                state_svc.dynamic_config().number_of_subscribers(),
                observer_svc.dynamic_config().number_of_subscribers(),
                stats_svc.dynamic_config().number_of_subscribers(),
                events_svc.dynamic_config().number_of_subscribers(),
                frames_svc.dynamic_config().number_of_subscribers(),
                truth
                    .as_ref()
                    .map_or(0, |(svc, _)| svc.dynamic_config().number_of_subscribers()),
            ];
            if counts.iter().all(|c| *c > 0) {
                break;
            }
            assert!(
                started.elapsed() < PATIENCE,
                "no subscriber on every service: {counts:?}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    say("publishing");
    let (mut n_state, mut n_obs, mut n_truth, mut n_stats, mut n_events) = (0, 0, 0, 0, 0);
    let mut n_frames = 0;
    let t0 = Instant::now();
    let mut k = 0u64;
    while spec.count == 0 || k < spec.count {
        open_truth(&mut truth);
        let t = now_ns();
        if let Some((m_from, m_to, cause, detail)) = EVENTS.get(k as usize) {
            let e = EventSample {
                seq: k,
                t_ns: t,
                from: m_from.code(),
                to: m_to.code(),
                cause: cause.code(),
                detail: FixedText::new(detail),
                ..Default::default()
            };
            events_pub.send_copy(e).expect("send event");
            n_events += 1;
        }
        state_pub.send_copy(state(k, t)).expect("send state");
        n_state += 1;
        for j in 0..FRAMES_PER_PERIOD {
            frames_pub.send_copy(frame(k, j, t)).expect("send frame");
            n_frames += 1;
        }
        let o = ObserverSample {
            seq: k,
            t_ns: t,
            d_hat: d_hat(k),
            d_dot_hat: [0.0, 0.1, 0.2],
        };
        observer_pub.send_copy(o).expect("send observer");
        n_obs += 1;
        if let Some((_, p)) = &truth {
            let tr = TruthSample {
                seq: k,
                t_ns: t,
                t_sim: k as f64 * 1e-3,
                theta: 0.021,
                x_world: k as f64 * 1e-3,
                d: d_true(k),
                ..Default::default()
            };
            p.send_copy(tr).expect("send truth");
            n_truth += 1;
        }
        if k.is_multiple_of(STATS_EVERY) {
            let s = LoopStatsSample {
                seq: k / STATS_EVERY,
                t_ns: t,
                period_ns: 1_000_000,
                cycles: k + 1,
                overruns: 3,
                wakeup: wakeup_histogram(),
                compute: wakeup_histogram(),
                sense_to_act: wakeup_histogram(),
                frames_in: 4 * (k + 1),
                frames_out: 2 * (k + 1),
                ..Default::default()
            };
            stats_pub.send_copy(s).expect("send stats");
            n_stats += 1;
        }
        serve();
        k += 1;
        // 1 kHz on absolute deadlines; after a stall, no catch-up burst beyond the deadline.
        let deadline = t0 + Duration::from_millis(k);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    say(&format!(
        "done state={n_state} observer={n_obs} truth={n_truth} loop_stats={n_stats} events={n_events} frames={n_frames}"
    ));
    if spec.exit_when_done {
        return;
    }
    let lingering = Instant::now();
    while lingering.elapsed() < Duration::from_secs(120) {
        serve();
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The fixture's entry point: does nothing in a normal test run.
#[test]
fn fixture_process() {
    let Ok(spec) = std::env::var(FIXTURE_ENV) else {
        return;
    };
    let spec: FixtureSpec = serde_json::from_str(&spec).expect("fixture spec");
    run_fixture(spec);
    std::process::exit(0);
}

// ---------------------------------------------------------------------------------------------
// Process helpers.

/// A child process that is killed when the test ends, and the lines it printed.
struct Proc {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
}

impl Proc {
    fn spawn(mut cmd: Command) -> Self {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = cmd.spawn().expect("spawn");
        let (tx, rx) = channel();
        let out = child.stdout.take().expect("stdout");
        let err = child.stderr.take().expect("stderr");
        for stream in [
            Box::new(out) as Box<dyn std::io::Read + Send>,
            Box::new(err),
        ] {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        Self {
            child,
            lines: rx,
            seen: Vec::new(),
        }
    }

    /// Waits for a line containing `start` and returns it from there on (libtest may print
    /// before the fixture's words on the same line).
    fn wait_line(&mut self, start: &str) -> String {
        if let Some(l) = self
            .seen
            .iter()
            .find_map(|l| l.find(start).map(|i| &l[i..]))
        {
            return l.to_string();
        }
        let deadline = Instant::now() + PATIENCE;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if let Some(i) = line.find(start) {
                        return line[i..].to_string();
                    }
                }
                Err(_) => panic!("no line {start:?}; got {:#?}", self.seen),
            }
        }
    }

    fn signal(&self, sig: i32) {
        // SAFETY: sending a signal to our own child by its pid.
        let r = unsafe { libc::kill(self.child.id() as i32, sig) };
        assert_eq!(r, 0, "kill failed");
    }

    /// Waits for the process to exit and returns its exit code and everything it printed.
    fn wait_exit(&mut self) -> (Option<i32>, String) {
        let deadline = Instant::now() + PATIENCE;
        let status = loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                break status;
            }
            assert!(
                Instant::now() < deadline,
                "process did not exit; printed {:#?}",
                self.seen
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        // The reader threads end with the pipes.
        while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(line);
        }
        (status.code(), self.seen.join("\n"))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn fixture(spec: &FixtureSpec) -> Proc {
    let mut cmd = Command::new(std::env::current_exe().expect("test binary"));
    cmd.args([
        "--exact",
        "fixture_process",
        "--nocapture",
        "--test-threads=1",
    ])
    .env(FIXTURE_ENV, serde_json::to_string(spec).expect("spec"));
    Proc::spawn(cmd)
}

fn prefix(test: &str) -> String {
    format!("mt{}_{test}", std::process::id())
}

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-monitor-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn logger(prefix: &str, out: &Path, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(LOG);
    cmd.arg("--prefix")
        .arg(prefix)
        .arg("--out")
        .arg(out)
        .args(extra);
    Proc::spawn(cmd)
}

/// Parses `fixture: done state=N observer=N ...` into (name, N) pairs.
fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

fn done_counts(line: &str) -> Vec<(String, u64)> {
    line.split_once("fixture: done ")
        .map_or("", |(_, rest)| rest)
        .split_whitespace()
        .filter_map(|kv| {
            let (k, v) = kv.split_once('=')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Checks on a recording.

/// Every channel of the recording has its schema in `encoding` and the expected message count,
/// the statistics agree with the messages read, log time is the sample's `t_ns`, and sequence
/// numbers run without a gap from the first sample published; with `decoded`, every frame is
/// also on the decoded channel, and without it there is no such channel.
fn check_recording(
    path: &Path,
    prefix: &str,
    expected: &[(String, u64)],
    encoding: records::Encoding,
    decoded: bool,
) {
    let rec = monitor::readback::read(path).expect("the recording reads back");
    assert_eq!(rec.encoding, Some(encoding));
    let topic = |service: &str| format!("/{prefix}/{service}");
    let (json, cdr) = match encoding {
        records::Encoding::Json => (true, false),
        records::Encoding::Cdr => (false, true),
    };
    let mut wanted = vec![
        (
            "state",
            "balanced.StateSample.v2",
            "balanced_msgs/msg/StateSample",
        ),
        (
            "observer",
            "balanced.ObserverSample.v1",
            "balanced_msgs/msg/ObserverSample",
        ),
        (
            "loop_stats",
            "balanced.LoopStatsSample.v1",
            "balanced_msgs/msg/LoopStatsSample",
        ),
        (
            "events",
            "balanced.EventSample.v1",
            "balanced_msgs/msg/EventSample",
        ),
        (
            "sim/truth",
            "balanced.TruthSample.v1",
            "balanced_msgs/msg/TruthSample",
        ),
        (
            "frames",
            "balanced.FrameSample.v1",
            // In CDR one message holds a period's frames (two when a drain falls inside it).
            "balanced_msgs/msg/FrameSampleBatch",
        ),
    ];
    if decoded {
        wanted.push(("frames/decoded", "balanced.DecodedFrame.v1", ""));
    }
    assert_eq!(rec.channels.len(), wanted.len(), "{:#?}", rec.channels);
    for (service, json_schema, cdr_schema) in wanted {
        let c = rec
            .channels
            .iter()
            .find(|c| c.topic == topic(service))
            .unwrap_or_else(|| panic!("no channel {service}: {:#?}", rec.channels));
        if json || service == "frames/decoded" {
            assert_eq!(c.schema_name.as_deref(), Some(json_schema));
            assert_eq!(c.schema_encoding.as_deref(), Some("jsonschema"));
            assert_eq!(c.message_encoding, "json");
        } else {
            assert!(cdr);
            assert_eq!(c.schema_name.as_deref(), Some(cdr_schema));
            assert_eq!(c.schema_encoding.as_deref(), Some("ros2msg"));
            assert_eq!(c.message_encoding, "cdr");
        }
        let key = if service == "sim/truth" {
            "truth"
        } else {
            service
        };
        match expected.iter().find(|(k, _)| k == key) {
            Some((_, n)) if cdr && key == "frames" => {
                let periods = n / FRAMES_PER_PERIOD;
                assert!(
                    (periods..=*n).contains(&c.messages),
                    "{service}: {} batches for {periods} periods",
                    c.messages
                );
            }
            Some((_, n)) => assert_eq!(c.messages, *n, "{service}: statistics count"),
            None => {}
        }
    }
    // Every frame is also on the decoded channel, when asked for.
    let decoded_channel = rec
        .channels
        .iter()
        .find(|c| c.topic == topic("frames/decoded"));
    assert_eq!(
        decoded_channel.map(|c| c.messages),
        decoded.then_some(rec.frames.len() as u64),
        "{:#?}",
        rec.channels
    );
    let lens = [
        ("state", rec.states.len()),
        ("observer", rec.observers.len()),
        ("loop_stats", rec.loop_stats.len()),
        ("events", rec.events.len()),
        ("truth", rec.truths.len()),
        ("frames", rec.frames.len()),
    ];
    for (key, n) in lens {
        if let Some((_, want)) = expected.iter().find(|(k, _)| k == key) {
            assert_eq!(n as u64, *want, "{key}: messages read");
        }
    }
    let seqs = |v: Vec<u64>| {
        assert!(!v.is_empty());
        for (i, s) in v.iter().enumerate() {
            assert_eq!(*s, i as u64, "gap or reorder in sequence numbers");
        }
    };
    seqs(rec.states.iter().map(|s| s.seq).collect());
    seqs(rec.observers.iter().map(|s| s.seq).collect());
    seqs(rec.truths.iter().map(|s| s.seq).collect());
    seqs(rec.loop_stats.iter().map(|s| s.seq).collect());
    seqs(rec.events.iter().map(|s| s.seq).collect());
    seqs(rec.frames.iter().map(|s| s.seq).collect());
    for f in &rec.frames {
        let k = f.period;
        let j = f.seq - FRAMES_PER_PERIOD * k;
        assert_eq!(*f, frame(k, j, f.t_ns - j));
    }
    for (s, log_time) in rec.states.iter().zip(&rec.state_log_times) {
        assert_eq!(s.t_ns, *log_time);
    }
    let s = &rec.states[7];
    assert_eq!(
        (s.mode_name.as_str(), s.cause_name.as_str()),
        ("Running", "Armed")
    );
    assert_eq!(s.x_world, 7e-3);
    assert_eq!(rec.observers[7].d_hat, d_hat(7));
    assert_eq!(rec.events[2].detail, EVENTS[2].3);
    assert_eq!(rec.events[2].to_name, "Fault");
    assert_eq!(rec.loop_stats[0].wakeup.p99_ns, WAKEUP_P99_NS);
}

// ---------------------------------------------------------------------------------------------
// balanced-monitor.

#[test]
fn monitor_once_without_daemon_says_so() {
    let out = Command::new(MONITOR)
        .args(["--once", "--prefix", &prefix("nodaemon")])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is the daemon running"), "{err}");
    assert!(err.contains(&prefix("nodaemon")), "{err}");
}

#[test]
fn monitor_once_json_is_consistent() {
    let p = prefix("oncejson");
    let mut fx = fixture(&FixtureSpec::new(&p));
    fx.wait_line("fixture: publishing");
    let out = Command::new(MONITOR)
        .args(["--once", "--json", "--prefix", &p])
        .output()
        .expect("run");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON snapshot");
    assert_eq!(v["prefix"], p.as_str());
    for service in ["state", "observer", "loop_stats", "events", "truth"] {
        assert_eq!(v["attached"][service], true, "{service}");
    }
    assert_eq!(v["daemon_gone"], false);

    let st = &v["state"];
    let seq = st["seq"].as_u64().expect("seq");
    let x = seq as f64 * 1e-3;
    assert_eq!(st["mode"], Mode::Running.code());
    assert_eq!(st["mode_name"], "Running");
    assert_eq!(st["cause_name"], "Armed");
    assert_eq!(st["x_world"].as_f64(), Some(x));
    assert_eq!(st["y_world"].as_f64(), Some(2.0 * x));
    assert_eq!(st["x_e"].as_f64(), Some(0.1));
    assert_eq!(st["theta"].as_f64(), Some(0.02));
    assert_eq!(st["tau_right"].as_f64(), Some(0.3));

    let ob = &v["observer"];
    let oseq = ob["seq"].as_u64().expect("seq");
    let dh: Vec<f64> = serde_json::from_value(ob["d_hat"].clone()).expect("d_hat");
    assert_eq!(dh, d_hat(oseq));
    let tr = &v["truth"];
    let d: Vec<f64> = serde_json::from_value(tr["d"].clone()).expect("d");
    assert_eq!(d, d_true(tr["seq"].as_u64().expect("seq")));
    let err: Vec<f64> = serde_json::from_value(v["d_error"].clone()).expect("d_error");
    for i in 0..3 {
        assert_eq!(err[i], d[i] - dh[i]);
    }

    let ls = &v["loop_stats"];
    assert_eq!(
        ls["frames_in"].as_u64(),
        ls["cycles"].as_u64().map(|c| 4 * c)
    );
    assert_eq!(ls["overruns"], 3);
    assert_eq!(ls["wakeup"]["p99_ns"], WAKEUP_P99_NS);
    assert_eq!(ls["wakeup"]["max_ns"], 1_500_000);

    // The transitions came from the events' history: the last one and the last fault.
    assert_eq!(v["last_event"]["to_name"], "Running");
    assert_eq!(v["last_event"]["cause_name"], "Armed");
    assert_eq!(v["last_fault"]["to_name"], "Fault");
    assert_eq!(v["last_fault"]["cause_name"], "Tilt");
    assert_eq!(v["last_fault"]["detail"], EVENTS[2].3);

    // The plain-text snapshot shows the same.
    let out = Command::new(MONITOR)
        .args(["--once", "--prefix", &p])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "Running",
        "Tilt",
        EVENTS[2].3,
        "p99",
        "wake-up",
        "d − d̂",
        "overruns 3",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from\n{text}");
    }
}

#[test]
fn command_gets_accepted_and_rejected_answers() {
    let p = prefix("command");
    let mut spec = FixtureSpec::new(&p);
    spec.command_server = true;
    let mut fx = fixture(&spec);
    fx.wait_line("fixture: publishing");
    let run = |args: &[&str]| {
        let out = Command::new(MONITOR)
            .arg("command")
            .args(args)
            .args(["--prefix", &p])
            .output()
            .expect("run");
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    };
    let (code, text) = run(&["arm"]);
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("Arm: accepted"), "{text}");
    let (code, text) = run(&["velocity", "0.3", "-0.2"]);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("tracking v = 0.3 m/s, ω = -0.2 rad/s"),
        "{text}"
    );
    let (code, text) = run(&["velocity", "3", "0"]);
    assert_eq!(code, Some(3), "{text}");
    assert!(
        text.contains("rejected") && text.contains("outside ±0.5 m/s"),
        "{text}"
    );

    let out = Command::new(MONITOR)
        .args(["command", "estop", "--prefix", &prefix("command_none")])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is the daemon running"));
}

// ---------------------------------------------------------------------------------------------
// balanced-log.

/// Started before any service exists, with the truth appearing later still: the logger keeps
/// looking, records everything, and SIGINT finishes the file without losing a sample.
#[test]
fn log_records_everything_until_sigint() {
    let p = prefix("sigint");
    let dir = scratch("sigint");
    let out = dir.join("run.mcap");
    let csv = dir.join("run.csv");
    let mut log = logger(
        &p,
        &out,
        &[
            "--csv",
            csv.to_str().expect("utf-8"),
            "--encoding",
            "json",
            "--decoded-frames",
        ],
    );
    log.wait_line("balanced-log: recording");
    let mut spec = FixtureSpec::new(&p);
    spec.count = 1000;
    spec.wait_for_subscribers = true;
    spec.truth_delay_ms = 1500;
    let mut fx = fixture(&spec);
    let done = fx.wait_line("fixture: done");
    log.wait_line("balanced-log: attached /");
    log.signal(libc::SIGINT);
    let (code, printed) = log.wait_exit();
    assert_eq!(code, Some(0), "{printed}");
    assert!(printed.contains("stopped (signal)"), "{printed}");
    let expected = done_counts(&done);
    assert_eq!(expected[0], ("state".to_string(), 1000));
    assert_eq!(expected[5], ("frames".to_string(), 6000));
    check_recording(&out, &p, &expected, records::Encoding::Json, true);

    // export-candump: every frame, in time order, as candump -L writes it.
    let dump = dir.join("run.log");
    let export = Command::new(LOG)
        .arg("export-candump")
        .arg(&out)
        .args(["--iface", "vcan1", "--out"])
        .arg(&dump)
        .output()
        .expect("export-candump");
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let text = std::fs::read_to_string(&dump).expect("candump log");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 6000);
    for (i, line) in lines.iter().enumerate() {
        let (k, j) = (i as u64 / FRAMES_PER_PERIOD, i as u64 % FRAMES_PER_PERIOD);
        let parsed: records::CandumpLine = line.parse().expect("a candump -L line");
        let f = frame(k, j, 0);
        assert_eq!(parsed.iface, "vcan1");
        assert_eq!(
            (parsed.id, parsed.extended, parsed.rtr),
            (f.id, f.extended == 1, f.rtr == 1),
            "{line}"
        );
        let (_, body) = line.rsplit_once(' ').expect("frame field");
        let want = match (j, f.rtr == 1) {
            (_, true) => format!("7A1#R{}", f.dlc),
            (3, _) => format!("18FF0001#{}", hex(&f.data[..f.dlc as usize])),
            _ => format!("{:03X}#{}", f.id, hex(&f.data[..f.dlc as usize])),
        };
        assert_eq!(body, want);
        if i > 0 {
            let prev: records::CandumpLine = lines[i - 1].parse().expect("line");
            assert!(parsed.t_us >= prev.t_us, "time order at line {i}");
        }
    }

    // The CSV: one row per state sample, joined with the observer of the same period and truth.
    let mut reader = csv::Reader::from_path(&csv).expect("csv");
    let headers = reader.headers().expect("headers").clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let (seq, obs_seq, d1_hat, d1, x) = (
        col("seq"),
        col("observer_seq"),
        col("d1_hat"),
        col("d1"),
        col("x_world"),
    );
    let mut rows = 0u64;
    for (i, row) in reader.records().enumerate() {
        let row = row.expect("row");
        let k: u64 = row[seq].parse().expect("seq");
        assert_eq!(k, i as u64);
        assert_eq!(row[obs_seq].parse::<u64>().ok(), Some(k));
        assert_eq!(row[d1_hat].parse::<f64>().ok(), Some(d_hat(k)[0]));
        assert_eq!(row[x].parse::<f64>().ok(), Some(k as f64 * 1e-3));
        // Truth is published in the same period, just after the state sample.
        let true_d1: f64 = row[d1].parse().expect("truth joined");
        assert!(
            (true_d1 - d_true(k)[0]).abs() < 2e-6,
            "row {k}: d1 {true_d1}"
        );
        rows += 1;
    }
    assert_eq!(rows, 1000);
}

/// SIGTERM while the fixture is still publishing: the file is finished and holds every sample
/// from the first one up to the signal, without a gap.
#[test]
fn log_finishes_the_file_on_sigterm_mid_stream() {
    let p = prefix("sigterm");
    let dir = scratch("sigterm");
    let out = dir.join("run.mcap");
    let mut spec = FixtureSpec::new(&p);
    spec.wait_for_subscribers = true;
    let mut fx = fixture(&spec);
    fx.wait_line("fixture: ready");
    let mut log = logger(&p, &out, &[]);
    fx.wait_line("fixture: publishing");
    // Let it record a while: at least a few hundred samples, whatever the machine's speed.
    std::thread::sleep(Duration::from_millis(1200));
    log.signal(libc::SIGTERM);
    let (code, printed) = log.wait_exit();
    assert_eq!(code, Some(0), "{printed}");
    assert!(printed.contains("stopped (signal)"), "{printed}");
    check_recording(&out, &p, &[], records::Encoding::Cdr, false);
    let rec = monitor::readback::read(&out).expect("read");
    assert!(rec.states.len() > 100, "only {} states", rec.states.len());
    assert_eq!(rec.events.len(), EVENTS.len());
    drop(fx);
}

/// The daemon exits: the logger notices its services have no publisher any more, finishes the
/// file with every sample and exits 0; `plot` renders the figures from it.
#[test]
fn log_stops_when_the_daemon_goes_and_plot_renders_it() {
    let p = prefix("gone");
    let dir = scratch("gone");
    let out = dir.join("run.mcap");
    let mut spec = FixtureSpec::new(&p);
    spec.count = 600;
    spec.wait_for_subscribers = true;
    spec.exit_when_done = true;
    let mut fx = fixture(&spec);
    fx.wait_line("fixture: ready");
    let mut log = logger(&p, &out, &[]);
    let done = fx.wait_line("fixture: done");
    let (code, printed) = log.wait_exit();
    assert_eq!(code, Some(0), "{printed}");
    assert!(printed.contains("no publisher any more"), "{printed}");
    check_recording(&out, &p, &done_counts(&done), records::Encoding::Cdr, false);

    // export-frames: every frame decoded by the DBC, one JSON line each, from the CDR file.
    let export = Command::new(LOG)
        .arg("export-frames")
        .arg(&out)
        .output()
        .expect("export-frames");
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let text = String::from_utf8(export.stdout).expect("utf-8");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len() as u64, 600 * FRAMES_PER_PERIOD);
    for (i, line) in lines.iter().enumerate() {
        let (k, j) = (i as u64 / FRAMES_PER_PERIOD, i as u64 % FRAMES_PER_PERIOD);
        let got: monitor::decoded::DecodedFrameRecord =
            serde_json::from_str(line).expect("a decoded frame");
        let mut want = monitor::decoded::DecodedFrameRecord::from(&frame(k, j, 0));
        want.t_ns = got.t_ns;
        assert_eq!(got, want, "line {i}");
    }

    let figures = dir.join("figures");
    let plot = Command::new(LOG)
        .arg("plot")
        .arg(&out)
        .arg("--out")
        .arg(&figures)
        .output()
        .expect("plot");
    assert_eq!(
        plot.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&plot.stderr)
    );
    for name in [
        "path.png",
        "pitch_yaw.png",
        "pose_errors.png",
        "disturbance_errors.png",
        "torques.png",
    ] {
        let bytes = std::fs::read(figures.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{name} is not a PNG"
        );
        assert!(bytes.len() > 10_000, "{name} is suspiciously small");
    }
}

#[test]
fn plot_refuses_what_is_not_a_finished_recording() {
    let dir = scratch("notmcap");
    let bogus = dir.join("bogus.mcap");
    std::fs::write(&bogus, b"not an mcap file").expect("write");
    let out = Command::new(LOG)
        .arg("plot")
        .arg(&bogus)
        .arg("--out")
        .arg(dir.join("fig"))
        .output()
        .expect("plot");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("bogus.mcap"));
}

/// `--live`: a Foxglove WebSocket client connecting to the logger sees every channel advertised
/// with its JSON schema and receives the same JSON messages that go to the file.
#[test]
fn log_serves_the_channels_live_over_the_foxglove_websocket_protocol() {
    live_view(records::Encoding::Json);
}

/// The same in CDR, the default: the channels advertised with their `ros2msg` definitions and
/// the messages in CDR.
#[test]
fn log_serves_cdr_live_by_default() {
    live_view(records::Encoding::Cdr);
}

fn live_view(encoding: records::Encoding) {
    use records::CdrMessage;
    use tungstenite::client::IntoClientRequest;
    use tungstenite::http::HeaderValue;
    use tungstenite::stream::MaybeTlsStream;
    use tungstenite::Message;

    let name = format!("live{encoding}");
    let p = prefix(&name);
    let dir = scratch(&name);
    let mut fx = fixture(&FixtureSpec::new(&p));
    fx.wait_line("fixture: publishing");
    let mut args = vec!["--live", "127.0.0.1:0"];
    if encoding == records::Encoding::Json {
        args.extend(["--encoding", "json"]);
    }
    let mut log = logger(&p, &dir.join("run.mcap"), &args);
    let line = log.wait_line("balanced-log: live: ws://");
    let url = line.trim_start_matches("balanced-log: live: ").to_string();
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    // The channels exist once the services are attached.
    log.wait_line(&format!("balanced-log: attached /{p}/sim/truth"));

    let mut request = url.as_str().into_client_request().expect("request");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut ws, _) = tungstenite::connect(request).expect("connect to the live server");
    if let MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(PATIENCE)).expect("timeout");
    }
    let mut advertised: Vec<Value> = Vec::new();
    let wanted =
        ["state", "observer", "loop_stats", "events", "sim/truth"].map(|s| format!("/{p}/{s}"));
    while !wanted
        .iter()
        .all(|t| advertised.iter().any(|c| c["topic"] == t.as_str()))
    {
        match ws.read().expect("read") {
            Message::Text(text) => {
                let v: Value = serde_json::from_str(&text).expect("json");
                if v["op"] == "advertise" {
                    advertised.extend(v["channels"].as_array().cloned().unwrap_or_default());
                }
            }
            Message::Binary(_) | Message::Ping(_) | Message::Pong(_) => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    let state = advertised
        .iter()
        .find(|c| c["topic"] == format!("/{p}/state").as_str())
        .expect("state channel");
    if encoding == records::Encoding::Json {
        assert_eq!(state["encoding"], "json");
        assert_eq!(state["schemaEncoding"], "jsonschema");
        assert_eq!(state["schemaName"], "balanced.StateSample.v2");
        let schema: Value =
            serde_json::from_str(state["schema"].as_str().expect("schema")).expect("schema json");
        assert_eq!(schema["properties"]["theta"]["type"], "number");
    } else {
        assert_eq!(state["encoding"], "cdr");
        assert_eq!(state["schemaEncoding"], "ros2msg");
        assert_eq!(state["schemaName"], "balanced_msgs/msg/StateSample");
        assert_eq!(state["schema"], StateSample::schema().as_str());
    }

    let channel_id = state["id"].as_u64().expect("id");
    let subscribe = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{ "id": 7, "channelId": channel_id }],
    });
    ws.send(Message::text(subscribe.to_string()))
        .expect("subscribe");
    let mut got = 0;
    while got < 5 {
        if let Message::Binary(data) = ws.read().expect("read") {
            // opcode 1 (message data), u32 subscription id, u64 log time, payload.
            assert_eq!(data[0], 1);
            assert_eq!(
                u32::from_le_bytes(data[1..5].try_into().expect("4 bytes")),
                7
            );
            let log_time = u64::from_le_bytes(data[5..13].try_into().expect("8 bytes"));
            let (t_ns, seq, x_world) = match encoding {
                records::Encoding::Json => {
                    let sample: Value = serde_json::from_slice(&data[13..]).expect("json");
                    let seq = sample["seq"].as_u64().expect("seq");
                    (sample["t_ns"].as_u64(), seq, sample["x_world"].as_f64())
                }
                records::Encoding::Cdr => {
                    let sample = StateSample::from_cdr(&data[13..]).expect("a CDR state");
                    (Some(sample.t_ns), sample.seq, Some(sample.x_world))
                }
            };
            assert_eq!(t_ns, Some(log_time));
            assert_eq!(x_world, Some(seq as f64 * 1e-3));
            got += 1;
        }
    }
    let _ = ws.close(None);
    log.signal(libc::SIGINT);
    let (code, printed) = log.wait_exit();
    assert_eq!(code, Some(0), "{printed}");
}
