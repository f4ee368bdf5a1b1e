//! `balanced demo`: the simulator, the daemon and a logger as separate processes, one of the
//! paper's cases run in real time, everything stopped cleanly, the log and figures left behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use drivers::BusSpec;
use ipc_types::services::{node, subscribe};
use ipc_types::{Mode, ServiceNames, StateSample};

/// The paper's two cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoCase {
    Line,
    Circle,
}

impl DemoCase {
    fn name(self) -> &'static str {
        match self {
            DemoCase::Line => "line",
            DemoCase::Circle => "circle",
        }
    }

    /// The `[reference]` lines of deploy/config/paper.toml for this case.
    fn reference(self) -> &'static str {
        match self {
            DemoCase::Line => "kind = \"line\"\nv = 0.2\nomega = 0.0\nstart = [0.28, 0.52, 0.0]",
            DemoCase::Circle => CIRCLE,
        }
    }
}

const CIRCLE: &str =
    "kind = \"circle\"\nv = 0.2\nomega = 0.1\nstart = [0.5, -0.2, 1.0471975511965976]";

pub struct DemoArgs {
    pub case: DemoCase,
    /// `shm` or `can:IFACE`.
    pub bus: String,
    pub seconds: f64,
    pub out: PathBuf,
    /// Where paper.toml, sim.toml and robot.toml are.
    pub config_dir: Option<PathBuf>,
}

/// deploy/config of the source tree this binary was built in, or of the working directory.
fn find_config_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let candidates = [
        PathBuf::from("deploy/config"),
        // target/<profile>/balanced → <repo>/deploy/config
        exe.parent()
            .and_then(Path::parent)
            .and_then(Path::parent)
            .map(|p| p.join("deploy/config"))
            .unwrap_or_default(),
        PathBuf::from("/usr/local/share/balanced/config"),
    ];
    candidates
        .into_iter()
        .find(|d| d.join("paper.toml").is_file() && d.join("sim.toml").is_file())
        .context("cannot find deploy/config (paper.toml, sim.toml): run from the source tree or pass --config-dir")
}

fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let path = exe.with_file_name(name);
    if !path.is_file() {
        bail!(
            "{} not found next to {} (build the workspace: cargo build --release)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

/// A copy of `file` from `from` into `to` with substitutions.
fn write_config(from: &Path, to: &Path, file: &str, subs: &[(&str, &str)]) -> Result<PathBuf> {
    let mut text =
        std::fs::read_to_string(from.join(file)).with_context(|| format!("reading {file}"))?;
    for (a, b) in subs {
        if !text.contains(a) {
            bail!("{file} has no {a:?} to replace");
        }
        text = text.replace(a, b);
    }
    let path = to.join(file);
    std::fs::write(&path, text)?;
    Ok(path)
}

struct Managed {
    name: &'static str,
    child: Child,
}

impl Managed {
    fn spawn(name: &'static str, exe: &Path, args: &[&str], log: &Path) -> Result<Self> {
        let child = Command::new(exe)
            .args(args)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log)?)
            .spawn()
            .with_context(|| format!("starting {name}"))?;
        Ok(Self { name, child })
    }

    fn exited(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(Some(_)))
    }

    /// SIGTERM, then up to `timeout` to exit, then SIGKILL.
    fn stop(&mut self, timeout: Duration) -> bool {
        // SAFETY: signalling our own child.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.success();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        eprintln!("{} did not stop within {timeout:?}: killed", self.name);
        let _ = self.child.kill();
        let _ = self.child.wait();
        false
    }
}

impl Drop for Managed {
    fn drop(&mut self) {
        if !self.exited() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

pub fn run(args: DemoArgs) -> Result<()> {
    // `shm` is a bus of the demo's own; anything else is a bus like every program's `--bus`.
    let bus = match args.bus.as_str() {
        "shm" => BusSpec::Shm(format!("demo-{}", std::process::id())),
        other => BusSpec::parse(other)
            .map_err(|e| anyhow!("--bus: {e}; or --bus shm for a bus of the demo's own"))?,
    };
    if let BusSpec::Can(iface) = &bus {
        if !Path::new("/sys/class/net").join(iface).exists() {
            bail!(
                "CAN interface {iface} does not exist; create a virtual one (modprobe vcan; ip link add dev {iface} type vcan; ip link set up {iface}) or use --bus shm"
            );
        }
    }
    let bus = bus.to_string();
    let config_dir = match args.config_dir {
        Some(d) => d,
        None => find_config_dir()?,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let out = args.out.canonicalize()?;
    let prefix = format!("demo-{}", std::process::id());
    let prefix_line = format!("prefix = \"{prefix}\"");
    let reference = args.case.reference();
    let daemon_cfg = write_config(
        &config_dir,
        &out,
        "paper.toml",
        // Armed by the demo once the logger records, so the log holds the whole run.
        &[
            ("prefix = \"balanced\"", &prefix_line),
            (CIRCLE, reference),
            ("arm_on_start = true", "arm_on_start = false"),
        ],
    )?;
    let sim_cfg = write_config(
        &config_dir,
        &out,
        "sim.toml",
        &[("prefix = \"balanced\"", &prefix_line)],
    )?;
    std::fs::copy(config_dir.join("robot.toml"), out.join("robot.toml"))?;
    let mcap = out.join(format!("demo-{}.mcap", args.case.name()));
    let _ = std::fs::remove_file(&mcap);

    println!(
        "balanced demo: case {} on {bus}, {} s; logs and results in {}",
        args.case.name(),
        args.seconds,
        out.display()
    );
    let mut sim = Managed::spawn(
        "balanced-sim",
        &sibling("balanced-sim")?,
        &[
            "run",
            "--bus",
            &bus,
            "--config",
            path_str(&sim_cfg)?,
            "--scenario",
            args.case.name(),
        ],
        &out.join("sim.log"),
    )?;
    std::thread::sleep(Duration::from_millis(300));
    let mut daemon = Managed::spawn(
        "balanced",
        &std::env::current_exe()?,
        &["run", "--config", path_str(&daemon_cfg)?, "--bus", &bus],
        &out.join("daemon.log"),
    )?;
    let mut logger = Managed::spawn(
        "balanced-log",
        &sibling("balanced-log")?,
        &[
            "--out",
            path_str(&mcap)?,
            "--prefix",
            &prefix,
            "--csv",
            path_str(&out.join("demo.csv"))?,
        ],
        &out.join("log.log"),
    )?;

    let names = ServiceNames::new(&prefix)?;
    let me = node(&format!("balanced-demo-{}", std::process::id()))?;
    let deadline = Instant::now() + Duration::from_secs(15);
    let states = loop {
        match subscribe::<StateSample>(&me, &names) {
            Ok(s) => break s,
            Err(_) if Instant::now() < deadline && !daemon.exited() => {
                std::thread::sleep(Duration::from_millis(50))
            }
            Err(e) => bail!(
                "the daemon did not come up ({e}); see {}",
                out.join("daemon.log").display()
            ),
        }
    };

    // The logger retries missing services every second: give it time to attach, then arm.
    std::thread::sleep(Duration::from_millis(1500));
    arm(&me, &names)?;

    let mut running_since: Option<Instant> = None;
    let mut last: Option<StateSample> = None;
    let mut tail: Vec<(f64, f64, f64)> = Vec::new();
    let mut last_print = Instant::now() - Duration::from_secs(1);
    let started = Instant::now();
    loop {
        while let Ok(Some(s)) = states.receive() {
            if s.mode == Mode::Running.code() {
                running_since.get_or_insert_with(Instant::now);
                tail.push((s.x_e, s.y_e, s.delta_e));
            }
            last = Some(*s);
        }
        let elapsed = running_since.map_or(0.0, |t| t.elapsed().as_secs_f64());
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(s) = last {
                let mode = Mode::try_from(s.mode).map_or("?", |m| m.name());
                println!(
                    "  t = {elapsed:5.1} s  {mode:<8}  x_e {:+.3} m  y_e {:+.3} m  δ_e {:+.3} rad  θ {:+.3} rad",
                    s.x_e, s.y_e, s.delta_e, s.theta
                );
            }
        }
        if elapsed >= args.seconds {
            break;
        }
        if running_since.is_none() && started.elapsed() > Duration::from_secs(15) {
            eprintln!(
                "the daemon did not reach Running; see {}",
                out.join("daemon.log").display()
            );
            break;
        }
        if daemon.exited() || sim.exited() {
            eprintln!("a process ended early; see the logs in {}", out.display());
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    println!("stopping: daemon (drives idle), logger, simulator");
    let daemon_ok = daemon.stop(Duration::from_secs(10));
    let logger_ok = logger.stop(Duration::from_secs(10));
    let sim_ok = sim.stop(Duration::from_secs(10));

    let n = tail.len();
    let last10 = &tail[n.saturating_sub(10_000)..];
    println!(
        "tracking, last 10 s: x_e RMS {:.4} m, y_e RMS {:.4} m, δ_e RMS {:.4} rad",
        rms(last10.iter().map(|t| t.0)),
        rms(last10.iter().map(|t| t.1)),
        rms(last10.iter().map(|t| t.2))
    );
    let figures = out.join("figures");
    let plotted = Command::new(sibling("balanced-log")?)
        .args(["plot", path_str(&mcap)?, "--out", path_str(&figures)?])
        .stdout(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    println!("log:     {}", mcap.display());
    println!("csv:     {}", out.join("demo.csv").display());
    if plotted {
        println!("figures: {}", figures.display());
    } else {
        eprintln!("figures could not be rendered from {}", mcap.display());
    }
    if !(daemon_ok && logger_ok && sim_ok && plotted && running_since.is_some()) {
        bail!(
            "the demo did not finish cleanly; see the logs in {}",
            out.display()
        );
    }
    Ok(())
}

/// Sends the arm command and waits for the daemon's answer.
fn arm(me: &iceoryx2::node::Node<ipc_types::Svc>, names: &ServiceNames) -> Result<()> {
    let client = ipc_types::services::open_command_service(me, names)?
        .client_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("command client: {e:?}"))?;
    let pending = client
        .send_copy(ipc_types::CommandRequest {
            kind: ipc_types::CommandKind::Arm.code(),
            ..Default::default()
        })
        .map_err(|e| anyhow::anyhow!("sending the arm command: {e:?}"))?;
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(answer)) = pending.receive() {
            if answer.accepted == 1 {
                return Ok(());
            }
            bail!("the daemon refused to arm: {}", answer.reason);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    bail!("no answer to the arm command")
}

fn path_str(p: &Path) -> Result<&str> {
    p.to_str()
        .with_context(|| format!("{} is not UTF-8", p.display()))
}
