//! The tunnel beside one daemon measurement: a second iceoryx2 domain in the scratch directory
//! stands for the other computer, certificates from the shipped script, the shipped Zenoh
//! configurations pointed at them and at a loopback port, `balanced-tunnel robot` in the
//! daemon's domain and `balanced-tunnel viewer` in the second one; and how what crossed is
//! reported.

use std::fmt::Write as _;
use std::os::unix::fs::DirBuilderExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use bench::crossing::{Crossing, CrossingCounts, POLL};
use bench::window::Agreement;
use ipc_types::root::{CONFIG_ENV, SHM_DIR};
use serde::Serialize;

use crate::runner::{binary_of, Harness, Proc, WARMUP};
use crate::Cli;

const TUNNEL: &str = "balanced-tunnel";
/// What the tunnel logs unless told otherwise: refused peers and link changes, no chatter.
const TUNNEL_LOG: &str = "warn,zenoh_transport=info";
/// The shipped files the set-up starts from, relative to the deploy directory.
const FILES: [&str; 4] = [
    "iceoryx2/iceoryx2.toml",
    "tunnel/make-certs.sh",
    "tunnel/robot.json5",
    "tunnel/viewer.json5",
];

/// The tunnel's executable, or why there is none.
pub(crate) fn tunnel_binary(ctx: &Harness) -> Result<PathBuf> {
    binary_of(ctx, TUNNEL, "cargo build --release -p tunnel")
}

/// Everything a tunnel measurement needs, looked for before the first measurement starts.
pub(crate) fn preflight(ctx: &Harness) -> Result<()> {
    tunnel_binary(ctx)?;
    for file in FILES {
        let path = ctx.deploy.join(file);
        if !path.is_file() {
            bail!("{} is missing (--deploy-dir)", path.display());
        }
    }
    Ok(())
}

/// The robot side's port in round `round`: 20000 + pid % 20000, one more per round, so that no
/// round waits for the previous round's socket.
pub(crate) fn port(round: u64) -> u16 {
    (20_000 + u64::from(std::process::id()) % 20_000 + round) as u16
}

/// Both sides of the tunnel, running.
pub(crate) struct Bridge {
    robot: Proc,
    viewer: Proc,
    /// The iceoryx2 configuration of the viewer's domain.
    pub(crate) viewer_domain: PathBuf,
    /// Its shared-memory prefix.
    viewer_shm: String,
}

impl Bridge {
    /// Writes the second domain, the certificates and the Zenoh configurations into `dir` and
    /// starts both sides for the daemon of `prefix`, the robot's listening on `port`.
    pub(crate) fn start(
        ctx: &Harness,
        dir: &Path,
        prefix: &str,
        label: &str,
        port: u16,
    ) -> Result<Self> {
        let exe = tunnel_binary(ctx)?;
        let (viewer_domain, viewer_shm) = domain(ctx, dir, label)?;
        let (robot_zenoh, viewer_zenoh) = zenoh_configs(ctx, dir, port)?;
        let propagate = ctx.cli.tunnel_propagate_us.to_string();
        let discover = ctx.cli.tunnel_discover_ms.to_string();
        let args = |role: &str, zenoh: &Path| -> Vec<String> {
            vec![
                role.into(),
                "--zenoh".into(),
                zenoh.display().to_string(),
                "--prefix".into(),
                prefix.into(),
                "--propagate-us".into(),
                propagate.clone(),
                "--discover-ms".into(),
                discover.clone(),
            ]
        };
        let robot_args = args("robot", &robot_zenoh);
        let robot = Proc::spawn_with(
            "balanced-tunnel robot",
            &exe,
            &robot_args.iter().map(String::as_str).collect::<Vec<_>>(),
            dir.join("tunnel-robot.log"),
            None,
            &[("RUST_LOG", TUNNEL_LOG)],
        )?;
        // The robot side listens before the viewer side connects.
        std::thread::sleep(Duration::from_millis(300));
        // The viewer side stands for another computer: off the control thread's CPU.
        let others = os::thread::cpus_except(ctx.cli.cpu)?;
        let viewer_args = args("viewer", &viewer_zenoh);
        let viewer = Proc::spawn_with(
            "balanced-tunnel viewer",
            &exe,
            &viewer_args.iter().map(String::as_str).collect::<Vec<_>>(),
            dir.join("tunnel-viewer.log"),
            (!others.is_empty()).then_some(&others[..]),
            &[
                ("RUST_LOG", TUNNEL_LOG),
                (CONFIG_ENV, &viewer_domain.display().to_string()),
            ],
        )?;
        Ok(Self {
            robot,
            viewer,
            viewer_domain,
            viewer_shm,
        })
    }

    /// An error naming the side that has ended, with the logs of both.
    pub(crate) fn check(&mut self) -> Result<()> {
        let ended = [&mut self.robot, &mut self.viewer]
            .into_iter()
            .find_map(|side| (!side.alive()).then(|| side.name.clone()));
        match ended {
            Some(name) => bail!("{name} ended during the run; {}", self.logs()),
            None => Ok(()),
        }
    }

    /// The ends of both sides' logs.
    pub(crate) fn logs(&self) -> String {
        let mut out = String::new();
        for side in [&self.robot, &self.viewer] {
            let _ = write!(out, "\n--- {} log:\n{}", side.name, side.log_tail());
        }
        out
    }

    /// Stops both sides (SIGTERM, then SIGKILL after 5 s); how each ended.
    pub(crate) fn stop(&mut self) -> String {
        let mut ends = Vec::new();
        for side in [&mut self.robot, &mut self.viewer] {
            let status = side.stop(Duration::from_secs(5));
            ends.push(format!("{} {}", side.name, ended(status)));
        }
        self.remove_viewer_shm();
        ends.join(", ")
    }

    /// What iceoryx2 keeps in shared memory under the viewer domain's prefix (its node counter
    /// outlives every node): that prefix is this run's alone.
    fn remove_viewer_shm(&self) {
        let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
            return;
        };
        for entry in entries.flatten() {
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(&self.viewer_shm)
            {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

impl Drop for Bridge {
    /// A measurement that fails midway leaves neither side running nor their shared memory.
    fn drop(&mut self) {
        for side in [&mut self.robot, &mut self.viewer] {
            side.stop(Duration::from_secs(2));
        }
        self.remove_viewer_shm();
    }
}

fn ended(status: Option<ExitStatus>) -> String {
    match status {
        Some(s) if s.success() => "stopped cleanly".into(),
        Some(s) => match (s.code(), s.signal()) {
            (_, Some(9)) => "killed after 5 s".into(),
            (Some(code), _) => format!("exited with {code}"),
            (_, Some(signal)) => format!("ended by signal {signal}"),
            _ => format!("{s}"),
        },
        None => "status unknown".into(),
    }
}

/// The viewer's iceoryx2 domain: the shipped configuration with a root in `dir` and a prefix of
/// its own. The path of its configuration, and the prefix.
fn domain(ctx: &Harness, dir: &Path, label: &str) -> Result<(PathBuf, String)> {
    let root = dir.join("viewer-iox2");
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(&root)
        .with_context(|| format!("{}", root.display()))?;
    let prefix = format!("blat{}{}_", std::process::id(), label.replace('-', "_"));
    let text = edited(
        &ctx.deploy.join("iceoryx2/iceoryx2.toml"),
        &[
            ("/run/balanced/iceoryx2/", format!("{}/", root.display())),
            ("prefix = \"balanced_\"", format!("prefix = \"{prefix}\"")),
        ],
    )?;
    let path = dir.join("viewer-iceoryx2.toml");
    std::fs::write(&path, text).with_context(|| format!("{}", path.display()))?;
    Ok((path, prefix))
}

/// Certificates for `localhost` in `dir/certs` and both sides' Zenoh configurations.
fn zenoh_configs(ctx: &Harness, dir: &Path, port: u16) -> Result<(PathBuf, PathBuf)> {
    let certs = dir.join("certs");
    let script = ctx.deploy.join("tunnel/make-certs.sh");
    let out = Command::new("bash")
        .arg(&script)
        .arg(&certs)
        .arg("localhost")
        .output()
        .with_context(|| format!("running {}", script.display()))?;
    if !out.status.success() {
        bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let users = std::fs::read_to_string(certs.join("users.txt")).context("users.txt")?;
    let password = users
        .trim()
        .strip_prefix("viewer:")
        .context("users.txt has no `viewer:` line")?
        .to_string();
    let certs_dir = format!("{}/", certs.display());
    let mut written = Vec::new();
    // The endpoints' addresses only: the protocol is the files' (a --deploy-dir with tls/
    // endpoints measures that link).
    for (file, subs) in [
        (
            "robot.json5",
            vec![("/0.0.0.0:7447\"", format!("/127.0.0.1:{port}\""))],
        ),
        (
            "viewer.json5",
            vec![
                ("/robot.local:7447\"", format!("/localhost:{port}\"")),
                ("CHANGE-ME", password.clone()),
            ],
        ),
    ] {
        let mut subs = subs;
        subs.push(("/etc/balanced/tunnel/", certs_dir.clone()));
        let text = edited(&ctx.deploy.join("tunnel").join(file), &subs)?;
        let path = dir.join(file);
        std::fs::write(&path, text).with_context(|| format!("{}", path.display()))?;
        written.push(path);
    }
    let viewer = written.pop().context("the viewer's configuration")?;
    let robot = written.pop().context("the robot's configuration")?;
    Ok((robot, viewer))
}

/// `file` with every `(from, to)` replaced; an error if a `from` is not in it.
fn edited(file: &Path, subs: &[(&str, String)]) -> Result<String> {
    let mut text = std::fs::read_to_string(file).with_context(|| format!("{}", file.display()))?;
    for (from, to) in subs {
        if !text.contains(from) {
            bail!("{}: no {from:?} to replace", file.display());
        }
        text = text.replace(from, to);
    }
    Ok(text)
}

/// The header line of the tunnel's set-up.
pub(crate) fn describe(cli: &Cli) -> String {
    format!(
        "+tunnel: the daemon alone but for balanced-tunnel robot in its iceoryx2 domain (any CPU) \
         and balanced-tunnel viewer in a second one (off CPU {cpu}), over Zenoh on loopback with \
         QUIC, mutual TLS and user/password, --propagate-us {} --discover-ms {}; one state \
         subscriber in each domain, polled every {} µs off CPU {cpu}; window from {} s after the \
         first sample crossed",
        cli.tunnel_propagate_us,
        cli.tunnel_discover_ms,
        POLL.as_micros(),
        WARMUP.as_secs(),
        cpu = cli.cpu,
    )
}

/// What crossed in every round, pooled.
#[derive(Default)]
pub(crate) struct Remote {
    pub(crate) crossing: Crossing,
    pub(crate) rounds: Vec<CrossingCounts>,
    pub(crate) stops: Vec<String>,
}

impl Remote {
    pub(crate) fn add(&mut self, crossing: &Crossing, stops: String) {
        self.crossing = self.crossing.merged(crossing);
        self.rounds.push(crossing.counts);
        self.stops.push(stops);
    }

    /// The loss line of the table's notes.
    pub(crate) fn loss_line(&self) -> String {
        let c = &self.crossing.counts;
        let mut line = format!(
            "remote state +tunnel: the robot-side subscriber saw {} of {} periods in the window(s); \
             the viewer-side subscriber never received {} of them ({:.3} %); it received {} in {:.1} s \
             ({:.1} samples/s)",
            c.near_seen,
            c.periods,
            c.lost,
            c.lost_percent(),
            c.far_received,
            c.window_ns as f64 / 1e9,
            c.far_rate_hz(),
        );
        if self.rounds.len() > 1 {
            let per: Vec<String> = self
                .rounds
                .iter()
                .map(|r| format!("{} lost of {}", r.lost, r.near_seen))
                .collect();
            let _ = write!(line, "; by round: {}", per.join(", "));
        }
        if self.stops.len() == 1 {
            let _ = write!(line, "; tunnels: {}", self.stops[0]);
        } else {
            let by_round: Vec<String> = (self.stops.iter().enumerate())
                .map(|(i, s)| format!("round {}: {s}", i + 1))
                .collect();
            let _ = write!(line, "; tunnels: {}", by_round.join("; "));
        }
        line
    }
}

/// The tunnel's part of the JSON report.
#[derive(Serialize)]
pub(crate) struct TunnelReport {
    pub(crate) propagate_us: u64,
    pub(crate) discover_ms: u64,
    pub(crate) skipped_deadlines: u64,
    pub(crate) agreements: Vec<Agreement>,
    /// Pooled over the rounds.
    pub(crate) crossing: CrossingCounts,
    pub(crate) lost_percent: f64,
    pub(crate) received_per_s: f64,
    pub(crate) rounds: Vec<CrossingCounts>,
    pub(crate) stops: Vec<String>,
}

impl TunnelReport {
    pub(crate) fn new(
        ctx: &Harness,
        remote: Remote,
        skipped_deadlines: u64,
        agreements: Vec<Agreement>,
    ) -> Self {
        let c = remote.crossing.counts;
        Self {
            propagate_us: ctx.cli.tunnel_propagate_us,
            discover_ms: ctx.cli.tunnel_discover_ms,
            skipped_deadlines,
            agreements,
            crossing: c,
            lost_percent: c.lost_percent(),
            received_per_s: c.far_rate_hz(),
            rounds: remote.rounds,
            stops: remote.stops,
        }
    }
}
