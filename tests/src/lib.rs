//! Harness of the end-to-end tests: the real binaries (`balanced`, `balanced-sim`, …) started
//! as separate processes on a unique bus and IPC prefix, and a collector that records what
//! they publish over iceoryx2.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use drivers::BusSpec;
use ipc_types::services::{node, subscribe};
use ipc_types::{
    EventSample, HealthSample, Mode, ObserverSample, ServiceNames, StateSample, TruthSample,
};

/// The workspace root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A binary of the workspace, built into the same target directory as this test.
/// `cargo test --workspace` builds every package's binaries before any test runs.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory");
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is not built: run the end-to-end tests with `cargo test --workspace` (or build the workspace's binaries first)",
        path.display()
    );
    path
}

/// A unique name for a test's bus and prefix.
pub fn unique(test: &str) -> String {
    format!("e{}-{test}", std::process::id())
}

/// The `--bus` argument of the shm bus `name`, checked as the binaries check it.
pub fn shm_bus_of(name: &str) -> String {
    BusSpec::shm(name)
        .unwrap_or_else(|e| panic!("test bus {name:?}: {e}"))
        .to_string()
}

/// A `--bus` argument, checked as the binaries check it.
pub fn checked_bus(spec: &str) -> String {
    BusSpec::parse(spec)
        .unwrap_or_else(|e| panic!("test bus: {e}"))
        .to_string()
}

/// A scratch directory for a test.
pub fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-e2e-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `deploy/config/<file>` into `dir` with substitutions (and robot.toml next to it).
pub fn config(dir: &Path, file: &str, substitutions: &[(&str, String)]) -> PathBuf {
    let mut text = std::fs::read_to_string(repo().join("deploy/config").join(file)).unwrap();
    for (from, to) in substitutions {
        assert!(text.contains(from), "{from:?} not in {file}");
        text = text.replace(from, to);
    }
    let path = dir.join(file);
    std::fs::write(&path, text).unwrap();
    std::fs::copy(
        repo().join("deploy/config/robot.toml"),
        dir.join("robot.toml"),
    )
    .unwrap();
    path
}

/// A child process with its stderr in a log file; killed on drop.
pub struct Proc {
    pub name: &'static str,
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    pub fn spawn(name: &'static str, exe: &Path, args: &[&str], log: PathBuf) -> Self {
        Self::spawn_env(name, exe, args, log, &[])
    }

    /// [`Proc::spawn`] with `env` added to the inherited environment.
    pub fn spawn_env(
        name: &'static str,
        exe: &Path,
        args: &[&str],
        log: PathBuf,
        env: &[(&str, &str)],
    ) -> Self {
        let child = os::child::logged_command(exe, args, &log)
            .unwrap_or_else(|e| panic!("{}: {e}", log.display()))
            .env("RUST_LOG", "info")
            .envs(env.iter().copied())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()));
        Self { name, child, log }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Sends `signal` (`libc::SIGTERM`, …); a child that has gone already is no error.
    pub fn signal(&self, signal: i32) {
        let _ = os::child::signal(&self.child, signal);
    }

    /// Waits for exit; kills the process after `timeout` and returns `None`.
    pub fn wait(&mut self, timeout: Duration) -> Option<ExitStatus> {
        match os::child::wait_timeout(&mut self.child, timeout) {
            Ok(Some(status)) => Some(status),
            _ => {
                os::child::kill_and_reap(&mut self.child);
                None
            }
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        os::child::kill_and_reap(&mut self.child);
    }
}

/// Everything published during a run.
#[derive(Default, Clone)]
pub struct Recording {
    pub states: Vec<StateSample>,
    pub observer: Vec<ObserverSample>,
    pub truth: Vec<TruthSample>,
    pub events: Vec<EventSample>,
    pub health: Vec<HealthSample>,
}

/// Subscribes to a daemon's and a simulator's services and records them on a thread.
pub struct Collector {
    data: Arc<Mutex<Recording>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Collector {
    /// Waits up to `timeout` for the services of `prefix` to exist, then records.
    pub fn start(prefix: &str, timeout: Duration) -> Self {
        let names = ServiceNames::new(prefix).unwrap();
        let data = Arc::new(Mutex::new(Recording::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (data2, stop2) = (Arc::clone(&data), Arc::clone(&stop));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let n = node(&format!("e2e-collector-{}", std::process::id())).unwrap();
            let deadline = Instant::now() + timeout;
            let open = |deadline: Instant| loop {
                if let (Ok(s), Ok(o), Ok(t), Ok(e), Ok(h)) = (
                    subscribe::<StateSample>(&n, &names),
                    subscribe::<ObserverSample>(&n, &names),
                    subscribe::<TruthSample>(&n, &names),
                    subscribe::<EventSample>(&n, &names),
                    subscribe::<HealthSample>(&n, &names),
                ) {
                    return Some((s, o, t, e, h));
                }
                if Instant::now() > deadline {
                    return None;
                }
                std::thread::sleep(Duration::from_millis(20));
            };
            let Some((s, o, t, e, h)) = open(deadline) else {
                let _ = ready_tx.send(false);
                return;
            };
            let _ = ready_tx.send(true);
            while !stop2.load(Ordering::Relaxed) {
                {
                    let mut d = data2.lock().unwrap();
                    while let Ok(Some(x)) = s.receive() {
                        d.states.push(*x);
                    }
                    while let Ok(Some(x)) = o.receive() {
                        d.observer.push(*x);
                    }
                    while let Ok(Some(x)) = t.receive() {
                        d.truth.push(*x);
                    }
                    while let Ok(Some(x)) = e.receive() {
                        d.events.push(*x);
                    }
                    while let Ok(Some(x)) = h.receive() {
                        d.health.push(*x);
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        let ready = ready_rx
            .recv_timeout(timeout + Duration::from_secs(1))
            .unwrap_or(false);
        assert!(
            ready,
            "the services of prefix {prefix:?} did not appear within {timeout:?}"
        );
        Self {
            data,
            stop,
            thread: Some(thread),
        }
    }

    pub fn snapshot(&self) -> Recording {
        self.data.lock().unwrap().clone()
    }

    /// Waits until the daemon publishes `mode`.
    pub fn wait_for_mode(&self, mode: Mode, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if self
                .data
                .lock()
                .unwrap()
                .states
                .last()
                .is_some_and(|s| s.mode == mode.code())
            {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    pub fn finish(mut self) -> Recording {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.snapshot()
    }
}

impl Drop for Collector {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Tracking metrics of the daemon's Running period, like the offline metrics.
#[derive(Debug, Clone, Copy)]
pub struct Tracking {
    pub running_s: f64,
    pub max_abs_theta: f64,
    pub x_e_rms_last10: f64,
    pub y_e_rms_last10: f64,
    pub delta_e_rms_last10: f64,
    /// max |d_i − d̂_i| over the last 10 s, d from the simulator, d̂ from the daemon.
    pub d_err_max_last10: [f64; 3],
    /// RMS of d_i − d̂_i over the last 10 s (a machine stall shows in the max, hardly here).
    pub d_err_rms_last10: [f64; 3],
    /// Samples the recording is missing (gaps in the daemon's sequence numbers).
    pub state_gaps: u64,
}

fn rms(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt()
}

impl Recording {
    /// Metrics over the samples in Running.
    pub fn tracking(&self) -> Tracking {
        let running: Vec<&StateSample> = self
            .states
            .iter()
            .filter(|s| s.mode == Mode::Running.code())
            .collect();
        assert!(!running.is_empty(), "the daemon never ran");
        let t0 = running[0].t_ns;
        let t_end = running.last().unwrap().t_ns;
        let last10: Vec<&&StateSample> = running
            .iter()
            .filter(|s| s.t_ns + 10_000_000_000 >= t_end)
            .collect();
        let col = |f: fn(&StateSample) -> f64| last10.iter().map(|s| f(s)).collect::<Vec<f64>>();
        let max_abs_theta = self
            .truth
            .iter()
            .filter(|t| t.t_ns >= t0 && t.t_ns <= t_end)
            .map(|t| t.theta.abs())
            .fold(0.0, f64::max);
        // d̂ against the true d nearest in time.
        let mut truth: Vec<&TruthSample> = self.truth.iter().collect();
        truth.sort_by_key(|t| t.t_ns);
        let mut d_err = [0.0f64; 3];
        let mut d_sq = [0.0f64; 3];
        let mut d_n = 0usize;
        for o in self
            .observer
            .iter()
            .filter(|o| o.t_ns + 10_000_000_000 >= t_end && o.t_ns <= t_end)
        {
            let i = truth
                .partition_point(|t| t.t_ns < o.t_ns)
                .min(truth.len().saturating_sub(1));
            if let Some(t) = truth.get(i) {
                for (((err, sq), d), d_hat) in
                    d_err.iter_mut().zip(d_sq.iter_mut()).zip(t.d).zip(o.d_hat)
                {
                    *err = err.max((d - d_hat).abs());
                    *sq += (d - d_hat) * (d - d_hat);
                }
                d_n += 1;
            }
        }
        let gaps = self
            .states
            .windows(2)
            .map(|w| w[1].seq.saturating_sub(w[0].seq + 1))
            .sum();
        Tracking {
            running_s: (t_end - t0) as f64 * 1e-9,
            max_abs_theta,
            x_e_rms_last10: rms(&col(|s| s.x_e)),
            y_e_rms_last10: rms(&col(|s| s.y_e)),
            delta_e_rms_last10: rms(&col(|s| s.delta_e)),
            d_err_max_last10: d_err,
            d_err_rms_last10: d_sq.map(|sq| (sq / d_n.max(1) as f64).sqrt()),
            state_gaps: gaps,
        }
    }
}

fn with_prefix<'a>(
    prefix: &(&'a str, String),
    subs: &[(&'a str, String)],
) -> Vec<(&'a str, String)> {
    let mut all = vec![prefix.clone()];
    all.extend(subs.iter().cloned());
    all
}

/// A simulator and a daemon on one bus, under a test's unique prefix.
///
/// Bind both processes when destructuring (`sim: _sim`): a field left to `..` is dropped, and
/// dropping a [`Proc`] kills it.
pub struct System {
    /// The test's unique bus and prefix name.
    pub name: String,
    /// Its scratch directory (configs and logs).
    pub dir: PathBuf,
    pub sim: Proc,
    pub daemon: Proc,
}

impl System {
    /// Starts `balanced-sim run` (with `scenario`) and then `balanced run` on `bus`
    /// (`None`: a shm bus of the test's own name), with substitutions in copies of
    /// deploy/config/paper.toml and sim.toml. The prefix is substituted in both.
    pub fn start(
        test: &str,
        bus: Option<&str>,
        scenario: &str,
        daemon_subs: &[(&str, String)],
        sim_subs: &[(&str, String)],
    ) -> Self {
        let name = unique(test);
        let dir = scratch(test);
        let prefix = ("prefix = \"balanced\"", format!("prefix = \"{name}\""));
        let daemon_cfg = config(&dir, "paper.toml", &with_prefix(&prefix, daemon_subs));
        let sim_cfg = config(&dir, "sim.toml", &with_prefix(&prefix, sim_subs));
        let bus = bus.map_or_else(|| shm_bus_of(&name), checked_bus);
        let sim = Proc::spawn(
            "balanced-sim",
            &binary("balanced-sim"),
            &[
                "run",
                "--bus",
                &bus,
                "--config",
                sim_cfg.to_str().unwrap(),
                "--scenario",
                scenario,
            ],
            dir.join("sim.log"),
        );
        let daemon = Proc::spawn(
            "balanced",
            &binary("balanced"),
            &[
                "run",
                "--config",
                daemon_cfg.to_str().unwrap(),
                "--bus",
                &bus,
            ],
            dir.join("daemon.log"),
        );
        Self {
            name,
            dir,
            sim,
            daemon,
        }
    }

    /// Both logs, for failure messages.
    pub fn logs(&self) -> String {
        format!(
            "--- daemon ---\n{}\n--- simulator ---\n{}",
            self.daemon.log(),
            self.sim.log()
        )
    }
}

/// CLOCK_MONOTONIC, ns: the clock the daemon and the simulator stamp their samples with.
pub use os::clock::monotonic_ns;

/// Starts `balanced-sim run` with the config `dir/sim.toml` written by [`System::start`] (or
/// [`System::start_with_sim_args`]), `extra` arguments appended, its log in `dir/log`.
pub fn spawn_sim(dir: &Path, bus: &str, scenario: &str, extra: &[&str], log: &str) -> Proc {
    let cfg = dir.join("sim.toml");
    let mut args = vec![
        "run",
        "--bus",
        bus,
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        scenario,
    ];
    args.extend_from_slice(extra);
    Proc::spawn(
        "balanced-sim",
        &binary("balanced-sim"),
        &args,
        dir.join(log),
    )
}

/// Starts `balanced run` with the config `dir/paper.toml` written by [`System::start`], its
/// log in `dir/log`.
pub fn spawn_daemon(dir: &Path, bus: &str, log: &str) -> Proc {
    let cfg = dir.join("paper.toml");
    Proc::spawn(
        "balanced",
        &binary("balanced"),
        &["run", "--config", cfg.to_str().unwrap(), "--bus", bus],
        dir.join(log),
    )
}

/// Runs `balanced-monitor --prefix PREFIX command ARGS…`; its exit status and output.
pub fn monitor_command(prefix: &str, args: &[&str]) -> (ExitStatus, String) {
    monitor_command_with(prefix, args, Vec::<(&str, String)>::new())
}

/// [`monitor_command`] with `envs` added to its environment (e.g. another iceoryx2 domain's).
pub fn monitor_command_with<K, V>(
    prefix: &str,
    args: &[&str],
    envs: impl IntoIterator<Item = (K, V)>,
) -> (ExitStatus, String)
where
    K: AsRef<std::ffi::OsStr>,
    V: AsRef<std::ffi::OsStr>,
{
    let out = Command::new(binary("balanced-monitor"))
        .args(["--prefix", prefix, "command"])
        .args(args)
        .envs(envs)
        .output()
        .expect("starting balanced-monitor");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status, text)
}

/// The value of `key=VALUE` in the first log line that contains `marker`.
pub fn log_field(log: &str, marker: &str, key: &str) -> Option<String> {
    let line = log.lines().find(|l| l.contains(marker))?;
    let pattern = format!("{key}=");
    let at = line.find(&pattern)? + pattern.len();
    Some(
        line[at..]
            .split(|c: char| c.is_whitespace())
            .next()?
            .to_string(),
    )
}

impl System {
    /// [`System::start`] on the test's own shm bus, with `sim_args` appended to the
    /// simulator's command line (e.g. its fault injection flags).
    pub fn start_with_sim_args(
        test: &str,
        scenario: &str,
        sim_args: &[&str],
        daemon_subs: &[(&str, String)],
        sim_subs: &[(&str, String)],
    ) -> Self {
        let name = unique(test);
        let dir = scratch(test);
        let prefix = ("prefix = \"balanced\"", format!("prefix = \"{name}\""));
        config(&dir, "paper.toml", &with_prefix(&prefix, daemon_subs));
        config(&dir, "sim.toml", &with_prefix(&prefix, sim_subs));
        let bus = shm_bus_of(&name);
        let sim = spawn_sim(&dir, &bus, scenario, sim_args, "sim.log");
        let daemon = spawn_daemon(&dir, &bus, "daemon.log");
        Self {
            name,
            dir,
            sim,
            daemon,
        }
    }

    /// The shm bus of a system started with `bus = None`.
    pub fn shm_bus(&self) -> String {
        shm_bus_of(&self.name)
    }
}

impl Recording {
    /// The first event of a transition into `mode`.
    pub fn first_event_to(&self, mode: Mode) -> Option<&EventSample> {
        self.events.iter().find(|e| e.to == mode.code())
    }
}

impl Collector {
    /// Waits until `pred` holds for the recording so far.
    pub fn wait_until(&self, timeout: Duration, pred: impl Fn(&Recording) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if pred(&self.data.lock().unwrap()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }
}

/// paper.toml's staleness, heartbeat and telemetry limits at their bounds: a host stall is no fault.
pub fn limits_at_bounds() -> Vec<(&'static str, String)> {
    vec![
        (
            "sensor_stale_min_ms = 50.0",
            "sensor_stale_min_ms = 100.0".into(),
        ),
        (
            "heartbeat_timeout_ms = 300.0",
            "heartbeat_timeout_ms = 500.0".into(),
        ),
        (
            "telemetry_period_ms = 50.0",
            "telemetry_period_ms = 200.0".into(),
        ),
    ]
}

/// Substitutions of deploy/config/paper.toml for a robot at rest at the origin until an
/// operator commands it (`reference.kind = "commands"`), the set-up of the velocity lease's
/// tests: with the paper's circle and its initial pose error the robot still drives to the
/// reference's pose after the reference stops.
pub fn commands_reference() -> Vec<(&'static str, String)> {
    vec![
        ("kind = \"circle\"", "kind = \"commands\"".into()),
        ("v = 0.2\n", "v = 0.0\n".into()),
        ("omega = 0.1\n", "omega = 0.0\n".into()),
        (
            "start = [0.5, -0.2, 1.0471975511965976]",
            "start = [0.0, 0.0, 0.0]".into(),
        ),
    ]
}
