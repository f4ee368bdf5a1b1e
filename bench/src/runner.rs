//! One measurement of the daemon: its configuration written from the templates, the simulator,
//! the daemon and the attached clients (or the tunnel) started as child processes, the window
//! of per-period samples taken while it runs, and every child stopped again.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use bench::crossing::{Crossing, Probe};
use bench::window::{Agreement, Collector, Window};
use drivers::BusSpec;

use crate::remote::Bridge;
use crate::Cli;

/// A child whose stderr goes to a log file; killed on drop.
pub(crate) struct Proc {
    pub(crate) name: String,
    child: Child,
    log: PathBuf,
}

impl Proc {
    pub(crate) fn spawn(name: &str, exe: &Path, args: &[&str], log: PathBuf) -> Result<Self> {
        Self::spawn_on(name, exe, args, log, None)
    }

    /// [`Proc::spawn`], confined to `cpus` when given.
    pub(crate) fn spawn_on(
        name: &str,
        exe: &Path,
        args: &[&str],
        log: PathBuf,
        cpus: Option<&[usize]>,
    ) -> Result<Self> {
        Self::spawn_with(name, exe, args, log, cpus, &[])
    }

    /// [`Proc::spawn_on`] with `env` added to (or replacing in) the inherited environment.
    pub(crate) fn spawn_with(
        name: &str,
        exe: &Path,
        args: &[&str],
        log: PathBuf,
        cpus: Option<&[usize]>,
        env: &[(&str, &str)],
    ) -> Result<Self> {
        let mut command = os::child::logged_command(exe, args, &log)
            .with_context(|| format!("{}", log.display()))?;
        if let Some(cpus) = cpus {
            os::child::confine_to(&mut command, cpus)
                .with_context(|| format!("confining {name} to CPUs {cpus:?}"))?;
        }
        let child = command
            .env("RUST_LOG", "info")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        Ok(Self {
            name: name.to_string(),
            child,
            log,
        })
    }

    pub(crate) fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGTERM, then SIGKILL after `grace`. The exit status, `None` when it could not be had.
    pub(crate) fn stop(&mut self, grace: Duration) -> Option<ExitStatus> {
        os::child::terminate(&mut self.child, grace).ok()
    }

    pub(crate) fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        os::child::kill_and_reap(&mut self.child);
    }
}

pub(crate) struct Harness {
    pub(crate) cli: Cli,
    pub(crate) bins: PathBuf,
    pub(crate) configs: PathBuf,
    /// The shipped iceoryx2 and tunnel files (deploy/).
    pub(crate) deploy: PathBuf,
    pub(crate) scratch: PathBuf,
}

/// What runs beside the daemon and the simulator in a measurement.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Attach {
    Alone,
    /// Monitors, and a logger when there is at least one.
    Clients(usize),
    /// Both sides of the tunnel, the robot's listening on this port, and a subscriber on each.
    Tunnel(u16),
}

/// One daemon measurement.
pub(crate) struct DaemonRun {
    pub(crate) window: Window,
    pub(crate) agreement: Agreement,
    pub(crate) remote: Option<RemoteRun>,
}

/// What crossed the tunnel in the window of a measurement, and how its sides ended.
pub(crate) struct RemoteRun {
    pub(crate) crossing: Crossing,
    pub(crate) stops: String,
}

/// Running periods left out at the start of every window.
pub(crate) const WARMUP: Duration = Duration::from_secs(2);

fn binary(ctx: &Harness, name: &str) -> Result<PathBuf> {
    binary_of(ctx, name, "cargo build --release --workspace")
}

/// The executable `name` of the binaries' directory, or an error telling how to build it.
pub(crate) fn binary_of(ctx: &Harness, name: &str, build: &str) -> Result<PathBuf> {
    let path = ctx.bins.join(name);
    if !path.is_file() {
        bail!("{name} is not built: no {} ({build})", path.display());
    }
    Ok(path)
}

/// Writes `file` from the configuration directory into `dir`, with `edit` applied line by line.
fn write_config(
    ctx: &Harness,
    dir: &Path,
    file: &str,
    edit: impl Fn(&str) -> Option<String>,
) -> Result<PathBuf> {
    let from = ctx.configs.join(file);
    let text = std::fs::read_to_string(&from).with_context(|| format!("{}", from.display()))?;
    let mut out = String::new();
    for line in text.lines() {
        out.push_str(&edit(line).unwrap_or_else(|| line.to_string()));
        out.push('\n');
    }
    let path = dir.join(file);
    std::fs::write(&path, out).with_context(|| format!("{}", path.display()))?;
    Ok(path)
}

/// Replaces `key = …` lines of a configuration; counts what it replaced.
fn replacing<'a>(
    pairs: &'a [(String, String)],
    hits: &'a std::cell::RefCell<Vec<&'a str>>,
) -> impl Fn(&str) -> Option<String> + 'a {
    move |line| {
        let key = line.split('=').next()?.trim();
        let (k, v) = pairs.iter().find(|(k, _)| k == key)?;
        hits.borrow_mut().push(k);
        Some(format!("{k} = {v}"))
    }
}

/// One measurement, of this build's `balanced` and `balanced-sim` or of those in `other`.
pub(crate) fn daemon_run(
    ctx: &Harness,
    label: &str,
    attach: Attach,
    other: Option<&Path>,
) -> Result<DaemonRun> {
    let program = |name: &str| -> Result<PathBuf> {
        match other {
            Some(dir) => {
                let exe = dir.join(name);
                if !exe.is_file() {
                    bail!("--baseline: no {}", exe.display());
                }
                Ok(exe)
            }
            None => binary(ctx, name),
        }
    };
    let cli = &ctx.cli;
    let prefix = format!("lat{}-{label}", std::process::id());
    let dir = ctx.scratch.join(label);
    std::fs::create_dir_all(&dir)?;
    std::fs::copy(ctx.configs.join("robot.toml"), dir.join("robot.toml"))
        .context("copying robot.toml")?;
    let quoted = format!("\"{prefix}\"");
    // `[rt]` settings: replace the file's line where it has one, else add one after require_rt.
    let mut rt: Vec<(String, String)> = Vec::new();
    if let (Some(us), false) = (cli.pm_qos_us.0, cli.daemon_without_pm_qos) {
        rt.push(("cpu_dma_latency_us".into(), us.to_string()));
    }
    for line in &cli.daemon_rt {
        let (k, v) = line
            .split_once('=')
            .with_context(|| format!("--daemon-rt {line:?}: expected KEY = VALUE"))?;
        rt.push((k.trim().to_string(), v.trim().to_string()));
    }
    let template = std::fs::read_to_string(ctx.configs.join("paper.toml"))
        .with_context(|| format!("{}", ctx.configs.join("paper.toml").display()))?;
    let present: Vec<&str> = template
        .lines()
        .filter_map(|l| l.split_once('=').map(|(k, _)| k.trim()))
        .collect();
    let mut require_rt = "true".to_string();
    for (k, v) in rt.iter().filter(|(k, _)| !present.contains(&k.as_str())) {
        write!(require_rt, "\n{k} = {v}")?;
    }
    let mut daemon_pairs: Vec<(String, String)> = vec![
        ("prefix".into(), quoted.clone()),
        ("priority".into(), cli.priority.to_string()),
        ("cpu".into(), cli.cpu.to_string()),
        // A daemon that cannot get SCHED_FIFO would measure something else: refuse instead.
        ("require_rt".into(), require_rt),
        ("rate_hz".into(), f64::from(cli.rate_hz).to_string()),
    ];
    daemon_pairs.extend(
        rt.into_iter()
            .filter(|(k, _)| present.contains(&k.as_str())),
    );
    let hits = std::cell::RefCell::new(Vec::new());
    let daemon_cfg = write_config(ctx, &dir, "paper.toml", replacing(&daemon_pairs, &hits))?;
    for (k, _) in &daemon_pairs {
        if !hits.borrow().contains(&k.as_str()) {
            bail!("paper.toml has no `{k} =` line to set");
        }
    }
    let sim_pairs = vec![
        ("prefix".to_string(), quoted),
        ("rate_hz".to_string(), f64::from(cli.rate_hz).to_string()),
    ];
    let sim_hits = std::cell::RefCell::new(Vec::new());
    let sim_cfg = write_config(ctx, &dir, "sim.toml", replacing(&sim_pairs, &sim_hits))?;
    let bus = match &cli.can {
        Some(iface) => BusSpec::Can(iface.clone()),
        None => BusSpec::shm(&prefix).with_context(|| format!("the run's bus {prefix:?}"))?,
    }
    .to_string();
    let path = |p: &Path| p.to_string_lossy().into_owned();

    let sim_cpus = if cli.sim_anywhere {
        None
    } else {
        let others = os::thread::cpus_except(cli.cpu)?;
        (!others.is_empty()).then_some(others)
    };
    let mut sim = Proc::spawn_on(
        "balanced-sim",
        &program("balanced-sim")?,
        &[
            "run",
            "--bus",
            &bus,
            "--config",
            &path(&sim_cfg),
            "--scenario",
            "circle",
        ],
        dir.join("sim.log"),
        sim_cpus.as_deref(),
    )?;
    std::thread::sleep(Duration::from_millis(300));
    let mut daemon = Proc::spawn(
        "balanced",
        &program("balanced")?,
        &["run", "--config", &path(&daemon_cfg), "--bus", &bus],
        dir.join("daemon.log"),
    )?;
    let collector = Collector::start(&prefix, Duration::from_secs(15))
        .with_context(|| format!("daemon log:\n{}", daemon.log_tail()))?;
    let clients = match attach {
        Attach::Clients(n) => n,
        Attach::Alone | Attach::Tunnel(_) => 0,
    };
    let mut attached = Vec::new();
    for i in 0..clients {
        attached.push(Proc::spawn(
            "balanced-monitor",
            &binary(ctx, "balanced-monitor")?,
            &["--prefix", &prefix, "--interval-ms", "100"],
            dir.join(format!("monitor-{i}.log")),
        )?);
    }
    if clients > 0 {
        let mcap = dir.join("run.mcap");
        attached.push(Proc::spawn(
            "balanced-log",
            &binary(ctx, "balanced-log")?,
            &["--prefix", &prefix, "--out", &path(&mcap)],
            dir.join("logger.log"),
        )?);
    }
    let mut bridge = match attach {
        Attach::Tunnel(port) => Some(Bridge::start(ctx, &dir, &prefix, label, port)?),
        Attach::Alone | Attach::Clients(_) => None,
    };
    // The subscribers poll every 50 µs: off the control thread's CPU.
    let probe_cpus = Some(os::thread::cpus_except(cli.cpu)?).filter(|c| !c.is_empty());
    let probe = match &bridge {
        Some(b) => Some(
            Probe::start(
                &prefix,
                &b.viewer_domain,
                probe_cpus,
                Duration::from_secs(15),
            )
            .with_context(|| format!("the subscribers on both sides{}", b.logs()))?,
        ),
        None => None,
    };
    let deadline = Instant::now() + Duration::from_secs(15);
    while collector.running_periods() == 0 {
        if Instant::now() > deadline || !daemon.alive() {
            bail!(
                "the daemon did not reach Running; its log:\n{}",
                daemon.log_tail()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // With the tunnel, the warm-up starts once a state sample has crossed it.
    let mut bridged_after = 0;
    if let (Some(b), Some(p)) = (&mut bridge, &probe) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while p.far_received() == 0 {
            b.check()?;
            if Instant::now() > deadline {
                bail!(
                    "no state sample reached the viewer's domain through the tunnel within 30 s; {}",
                    b.logs()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        bridged_after = collector.running_periods();
    }
    let warmup = WARMUP;
    std::thread::sleep(warmup + Duration::from_secs(cli.seconds));
    for p in &mut attached {
        if !p.alive() {
            bail!("{} ended during the run:\n{}", p.name, p.log_tail());
        }
    }
    if let Some(b) = &mut bridge {
        b.check()?;
    }
    // The collector stops before the daemon, so the window ends while it is still Running.
    let received = collector.finish()?;
    // The window's last samples still have the tunnel to cross.
    let arrivals = match probe {
        Some(p) => {
            std::thread::sleep(Duration::from_secs(1));
            Some(p.finish()?)
        }
        None => None,
    };
    for p in &mut attached {
        p.stop(Duration::from_secs(5));
    }
    let stops = bridge.as_mut().map(Bridge::stop);
    let daemon_status = daemon.stop(Duration::from_secs(5));
    sim.stop(Duration::from_secs(5));
    if !daemon_status.is_some_and(|s| s.success()) {
        bail!(
            "the daemon did not stop cleanly ({daemon_status:?}); its log:\n{}",
            daemon.log_tail()
        );
    }
    let skip = bridged_after + (warmup.as_secs_f64() * f64::from(cli.rate_hz)) as usize;
    let window = Window::select(&received, skip)
        .with_context(|| format!("the daemon's log:\n{}", daemon.log_tail()))?;
    let agreement = window.agreement()?;
    let remote = arrivals.zip(stops).map(|(arrivals, stops)| RemoteRun {
        crossing: arrivals.crossing(window.start.cycles, window.end.cycles, window.end.period_ns),
        stops,
    });
    Ok(DaemonRun {
        window,
        agreement,
        remote,
    })
}
