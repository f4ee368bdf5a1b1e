//! Test fixtures: a scripted robot on the shm bus (two ODrive axes and an IMU that answer the
//! arming handshake, stream sensor frames and record what the daemon sends), and a daemon
//! process started on a copy of the shipped configuration.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use drivers::{AxisState, CanBus, Message, NodeId, NodeMap, ProcedureResult, ShmBus, ShmBusConfig};

/// A command the fake drives received, with its arrival time since the fixture started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    pub at: Duration,
    pub message: Message,
}

/// What the scripted robot does, switchable while it runs.
#[derive(Default)]
pub struct Script {
    /// Stop sending IMU pitch frames.
    pub silence_imu_pitch: AtomicBool,
    /// When the last IMU pitch frame went out.
    pub last_pitch_sent: Mutex<Option<Duration>>,
    /// Axis error bits each drive (0 right, 1 left) reports in its heartbeats; 0 for none.
    pub axis_error: [AtomicU32; 2],
}

/// A healthy drive's four telemetry messages.
pub fn healthy_telemetry(node: NodeId) -> [Message; 4] {
    [
        Message::BusVoltageCurrent {
            node,
            voltage_v: 24.0,
            current_a: 1.5,
        },
        Message::Temperature {
            node,
            fet_c: 35.0,
            motor_c: 40.0,
        },
        Message::Iq {
            node,
            setpoint_a: 2.0,
            measured_a: 2.1,
        },
        Message::Torques {
            node,
            target_nm: 0.2,
            estimate_nm: 0.19,
        },
    ]
}

pub struct FakeRobot {
    pub script: Arc<Script>,
    pub received: Arc<Mutex<Vec<Received>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    pub started: Instant,
}

impl FakeRobot {
    /// Joins shm bus `bus` as drives 0 (right) and 1 (left) and the IMU, at 1 kHz.
    pub fn start(bus: &str) -> Self {
        let mut endpoint = ShmBus::open(
            bus,
            &format!("fake-robot-{}", std::process::id()),
            ShmBusConfig::default(),
        )
        .expect("fake robot joins the shm bus");
        let script = Arc::new(Script::default());
        let received = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let started = Instant::now();
        let (script2, received2, stop2) = (
            Arc::clone(&script),
            Arc::clone(&received),
            Arc::clone(&stop),
        );
        let thread = std::thread::spawn(move || {
            let map = NodeMap::default();
            let nodes = [NodeId::new(0).unwrap(), NodeId::new(1).unwrap()];
            let mut state = [AxisState::Idle; 2];
            let mut k: u64 = 0;
            let mut next = Instant::now();
            while !stop2.load(Ordering::Relaxed) {
                while let Ok(Some(frame)) = endpoint.try_recv() {
                    let Ok(message) = Message::decode(&frame, &map) else {
                        continue;
                    };
                    if let Message::SetAxisState { node, state: s } = message {
                        state[node.get() as usize] = s;
                    }
                    received2.lock().unwrap().push(Received {
                        at: started.elapsed(),
                        message,
                    });
                }
                for (i, node) in nodes.iter().enumerate() {
                    let _ = endpoint.send(
                        &Message::EncoderEstimates {
                            node: *node,
                            pos_turns: 0.0,
                            vel_turns_s: 0.0,
                        }
                        .encode(),
                    );
                    // Telemetry as a healthy drive set to send it every 25 ms does.
                    if k.is_multiple_of(25) {
                        for m in healthy_telemetry(*node) {
                            let _ = endpoint.send(&m.encode());
                        }
                    }
                    if k.is_multiple_of(10) {
                        let _ = endpoint.send(
                            &Message::Heartbeat {
                                node: *node,
                                axis_error: script2.axis_error[i].load(Ordering::Relaxed),
                                axis_state: state[i],
                                procedure_result: ProcedureResult::Success,
                                trajectory_done: false,
                            }
                            .encode(),
                        );
                    }
                }
                if !script2.silence_imu_pitch.load(Ordering::Relaxed) {
                    let _ = endpoint.send(
                        &Message::ImuPitch {
                            pitch_rad: 0.0,
                            pitch_rate_rad_s: 0.0,
                        }
                        .encode(),
                    );
                    *script2.last_pitch_sent.lock().unwrap() = Some(started.elapsed());
                }
                let _ = endpoint.send(
                    &Message::ImuYaw {
                        yaw_rad: 0.0,
                        yaw_rate_rad_s: 0.0,
                    }
                    .encode(),
                );
                k += 1;
                next += Duration::from_millis(1);
                if let Some(wait) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                } else {
                    next = Instant::now();
                }
            }
        });
        Self {
            script,
            received,
            stop,
            thread: Some(thread),
            started,
        }
    }

    pub fn received(&self) -> Vec<Received> {
        self.received.lock().unwrap().clone()
    }

    /// Waits up to `timeout` for `pred` over everything received so far.
    pub fn wait_for(&self, timeout: Duration, pred: impl Fn(&[Received]) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if pred(&self.received.lock().unwrap()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }
}

impl Drop for FakeRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

pub fn is_closed_loop_command(m: &Message, node: u8) -> bool {
    matches!(m, Message::SetAxisState { node: n, state: AxisState::ClosedLoopControl } if n.get() == node)
}

pub fn is_idle_command(m: &Message, node: u8) -> bool {
    matches!(m, Message::SetAxisState { node: n, state: AxisState::Idle } if n.get() == node)
}

pub fn torque(m: &Message, node: u8) -> Option<f32> {
    match m {
        Message::SetInputTorque { node: n, torque_nm } if n.get() == node => Some(*torque_nm),
        _ => None,
    }
}

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A unique name for this test's bus and IPC prefix.
pub fn unique(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

/// A copy of deploy/config/paper.toml with the given substitutions, next to robot.toml.
pub fn config_with(name: &str, substitutions: &[(&str, &str)]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-daemon-test-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut text = std::fs::read_to_string(repo().join("deploy/config/paper.toml")).unwrap();
    for (from, to) in substitutions {
        assert!(text.contains(from), "{from} not in paper.toml");
        text = text.replace(from, to);
    }
    std::fs::write(dir.join("balanced.toml"), text).unwrap();
    std::fs::copy(
        repo().join("deploy/config/robot.toml"),
        dir.join("robot.toml"),
    )
    .unwrap();
    dir.join("balanced.toml")
}

/// The daemon on shm bus `bus`, IPC prefix `prefix`, stderr to a log file.
pub struct Daemon {
    pub child: Child,
    pub log: PathBuf,
}

impl Daemon {
    pub fn start(name: &str, bus: &str, prefix: &str, extra: &[(&str, &str)]) -> Self {
        Self::start_with_env(name, bus, prefix, extra, &[])
    }

    pub fn start_with_env(
        name: &str,
        bus: &str,
        prefix: &str,
        extra: &[(&str, &str)],
        env: &[(&str, &str)],
    ) -> Self {
        let prefix_line = format!("prefix = \"{prefix}\"");
        let mut subs: Vec<(&str, &str)> = vec![("prefix = \"balanced\"", prefix_line.as_str())];
        subs.extend_from_slice(extra);
        let config = config_with(name, &subs);
        let log = config.with_file_name("daemon.log");
        let child = Command::new(env!("CARGO_BIN_EXE_balanced"))
            .args(["run", "--config"])
            .arg(&config)
            .arg("--bus")
            .arg(format!("shm:{bus}"))
            .env("RUST_LOG", "info")
            .envs(env.iter().copied())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("balanced starts");
        Self { child, log }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn signal(&self, signal: i32) {
        // SAFETY: sending a signal to our own child process.
        unsafe {
            libc::kill(self.child.id() as i32, signal);
        }
    }

    /// Waits for the process to exit, killing it after `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
