//! `balanced-latency`: in one run on one machine, cyclictest's wake-up latency as the floor,
//! then the daemon at the same rate, priority and CPU against `balanced-sim` over the shm bus,
//! alone and with monitors and a logger attached (and, with `--tunnel`, with `balanced-tunnel`
//! bridging its telemetry to a second iceoryx2 domain); one table of min / p50 / p99 / p99.9 /
//! max and the daemon/cyclictest ratios. A benchmark: it reports, it asserts nothing about time.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use bench::cyclictest::CyclictestRun;
use bench::dist::{Distribution, Summary};
use bench::window::Agreement;
use clap::Parser;
use serde::Serialize;

use remote::{Remote, TunnelReport};
use runner::{daemon_run, Attach, DaemonRun, Harness};

mod remote;
mod runner;

#[derive(Parser, Debug)]
#[command(
    name = "balanced-latency",
    version,
    about = "Wake-up latency, compute time and sensor-to-actuation of the daemon against cyclictest"
)]
pub(crate) struct Cli {
    /// Seconds each measurement runs (cyclictest, daemon alone, daemon with clients).
    #[arg(long, default_value_t = 60)]
    seconds: u64,
    /// Repeat the three measurements this many times, interleaved, and pool the samples, so
    /// that a shared machine's bad minute does not land on one of them only.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=20))]
    rounds: u64,
    /// Monitors attached in the third measurement (a logger is attached too).
    #[arg(long, default_value_t = 8)]
    monitors: usize,
    /// SCHED_FIFO priority of cyclictest and of the daemon's control thread.
    #[arg(long, default_value_t = 80)]
    priority: u8,
    /// CPU of cyclictest and of the daemon's control thread.
    #[arg(long, default_value_t = 1)]
    cpu: usize,
    /// Control rate, Hz (cyclictest's interval is its period).
    #[arg(long, default_value_t = 1000)]
    rate_hz: u32,
    /// Directory of the balanced binaries (default: this binary's).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// The configurations to start from (deploy/config of this checkout by default).
    #[arg(long)]
    config_dir: Option<PathBuf>,
    /// The cyclictest executable.
    #[arg(long, default_value = "cyclictest")]
    cyclictest: PathBuf,
    /// PM QoS bound on CPU idle-exit latency, µs, that both cyclictest and the daemon hold on
    /// /dev/cpu_dma_latency while they run (cyclictest's default is 0), or `off` for neither.
    #[arg(long, default_value = "0", value_parser = parse_pm_qos)]
    pm_qos_us: PmQos,
    /// The daemon holds no PM QoS request even when cyclictest does: what the daemon measured
    /// before it held one.
    #[arg(long)]
    daemon_without_pm_qos: bool,
    /// Extra `[rt]` lines for the daemon's configuration, e.g. `cpu_dma_latency_us = 0`.
    #[arg(long = "daemon-rt", value_name = "LINE")]
    daemon_rt: Vec<String>,
    /// Let the simulator run on the control thread's CPU too (by default it is kept off it: on
    /// the robot, the drives and sensors it stands in for are not processes on that CPU).
    #[arg(long)]
    sim_anywhere: bool,
    /// Also write everything measured as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Keep the scratch directory (configs, logs, the logger's MCAP) here instead of deleting it.
    #[arg(long)]
    keep: Option<PathBuf>,
    /// Also measure, in each round, the daemon alone but for `balanced-tunnel` bridging its
    /// telemetry over Zenoh (QUIC, mutual TLS, user/password, loopback) to a second iceoryx2
    /// domain, and how its state samples cross: latency and loss.
    #[arg(long)]
    tunnel: bool,
    /// The tunnel's `--propagate-us` (both sides).
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(100..=100_000))]
    tunnel_propagate_us: u64,
    /// The tunnel's `--discover-ms` (both sides).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(10..=10_000))]
    tunnel_discover_ms: u64,
    /// The `balanced` and `balanced-sim` executables of another build (e.g. the commit before a
    /// change), in this directory, measured alone in every round right after this build's
    /// daemon alone: a before/after comparison in one interleaved run. Adds its rows and the
    /// ratios to them. Both programs come from it: builds of different versions may not share
    /// a bus.
    #[arg(long, value_name = "DIR")]
    baseline: Option<PathBuf>,
    /// Run the daemon and the simulator on this SocketCAN interface (e.g. `vcan0`) instead of a
    /// shared-memory bus of their own.
    #[arg(long, value_name = "IFACE")]
    can: Option<String>,
    /// The shipped iceoryx2 and tunnel files: iceoryx2/iceoryx2.toml, tunnel/make-certs.sh,
    /// tunnel/robot.json5, tunnel/viewer.json5 (deploy/ of this checkout by default).
    #[arg(long)]
    deploy_dir: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy)]
struct PmQos(Option<u32>);

fn parse_pm_qos(text: &str) -> Result<PmQos, String> {
    if text == "off" {
        return Ok(PmQos(None));
    }
    text.parse()
        .map(|us| PmQos(Some(us)))
        .map_err(|_| format!("{text:?} is neither a number of µs nor `off`"))
}

/// Pooled samples of one measurement over the rounds.
#[derive(Default)]
struct Pooled {
    wake: Distribution,
    compute: Distribution,
    sense_to_act: Distribution,
    missed: u64,
    periods: u64,
    agreements: Vec<Agreement>,
    remote: Remote,
}

impl Pooled {
    fn add(&mut self, run: DaemonRun) {
        if let Some(r) = run.remote {
            self.remote.add(&r.crossing, r.stops);
        }
        self.wake = self.wake.merged(&run.window.wake());
        self.compute = self.compute.merged(&run.window.compute());
        self.sense_to_act = self.sense_to_act.merged(&run.window.sense_to_act());
        self.missed += run.window.missed();
        self.periods += run.window.cycles();
        self.agreements.push(run.agreement);
    }
}

#[derive(Serialize)]
struct Row {
    name: String,
    summary: Option<Summary>,
    /// Wake-ups later than one period (skipped deadlines for the daemon's "skipped" row).
    late: u64,
}

#[derive(Serialize)]
struct Report {
    seconds: u64,
    rounds: u64,
    monitors: usize,
    priority: u8,
    cpu: usize,
    rate_hz: u32,
    pm_qos: Option<String>,
    rows: Vec<Row>,
    daemon_skipped_deadlines: u64,
    loaded_skipped_deadlines: u64,
    agreements_alone: Vec<Agreement>,
    agreements_loaded: Vec<Agreement>,
    /// With `--tunnel` only.
    #[serde(skip_serializing_if = "Option::is_none")]
    tunnel: Option<TunnelReport>,
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

fn ratio(a: Option<Summary>, b: Option<Summary>, f: fn(&Summary) -> u64) -> String {
    match (a, b) {
        (Some(a), Some(b)) if f(&b) > 0 => format!("{:.2}", f(&a) as f64 / f(&b) as f64),
        _ => "-".into(),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let exe = std::env::current_exe().context("this executable's path")?;
    let bins = match &cli.bin_dir {
        Some(d) => d.clone(),
        None => exe.parent().context("this executable's directory")?.into(),
    };
    let configs = cli
        .config_dir
        .clone()
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config"));
    let deploy = cli
        .deploy_dir
        .clone()
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy"));
    let scratch = match &cli.keep {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("balanced-latency-{}", std::process::id())),
    };
    std::fs::create_dir_all(&scratch)?;
    let ctx = Harness {
        cli,
        bins,
        configs,
        deploy,
        scratch,
    };
    let result = measure(&ctx);
    if ctx.cli.keep.is_none() {
        let _ = std::fs::remove_dir_all(&ctx.scratch);
    }
    result
}

fn measure(ctx: &Harness) -> Result<()> {
    let cli = &ctx.cli;
    let period_ns = 1_000_000_000 / u64::from(cli.rate_hz);
    let cyclictest = CyclictestRun {
        priority: cli.priority,
        cpu: cli.cpu,
        interval_us: period_ns / 1000,
        duration: Duration::from_secs(cli.seconds),
        pm_qos_us: cli.pm_qos_us.0,
    };
    let mut floor = Distribution::default();
    let mut pm_qos = None;
    let mut alone = Pooled::default();
    let mut loaded = Pooled::default();
    let mut tunnel = Pooled::default();
    let mut baseline = Pooled::default();
    if cli.tunnel {
        remote::preflight(ctx)?;
    }
    for round in 0..cli.rounds {
        eprintln!(
            "round {}/{}: cyclictest {} s",
            round + 1,
            cli.rounds,
            cli.seconds
        );
        let ct = cyclictest.run(&cli.cyclictest)?;
        pm_qos = ct.pm_qos.clone();
        floor = floor.merged(&Distribution::new(ct.latencies_ns));
        eprintln!(
            "round {}/{}: daemon alone {} s",
            round + 1,
            cli.rounds,
            cli.seconds
        );
        alone.add(daemon_run(
            ctx,
            &format!("alone{round}"),
            Attach::Alone,
            None,
        )?);
        if let Some(dir) = &cli.baseline {
            eprintln!(
                "round {}/{}: baseline daemon alone {} s",
                round + 1,
                cli.rounds,
                cli.seconds
            );
            baseline.add(daemon_run(
                ctx,
                &format!("baseline{round}"),
                Attach::Alone,
                Some(dir),
            )?);
        }
        eprintln!(
            "round {}/{}: daemon with {} monitors and a logger {} s",
            round + 1,
            cli.rounds,
            cli.monitors,
            cli.seconds
        );
        loaded.add(daemon_run(
            ctx,
            &format!("loaded{round}"),
            Attach::Clients(cli.monitors),
            None,
        )?);
        if cli.tunnel {
            eprintln!(
                "round {}/{}: daemon with the tunnel bridging {} s",
                round + 1,
                cli.rounds,
                cli.seconds
            );
            tunnel.add(daemon_run(
                ctx,
                &format!("tunnel{round}"),
                Attach::Tunnel(remote::port(round)),
                None,
            )?);
        }
    }

    let with = format!("+{} monitors, logger", cli.monitors);
    let mut rows = vec![
        Row {
            name: "cyclictest wake-up".into(),
            summary: floor.summary(),
            late: floor.count_above(period_ns),
        },
        Row {
            name: "daemon wake-up".into(),
            summary: alone.wake.summary(),
            late: alone.wake.count_above(period_ns),
        },
        Row {
            name: "daemon compute".into(),
            summary: alone.compute.summary(),
            late: alone.compute.count_above(period_ns),
        },
        Row {
            name: "daemon sensor-to-actuation".into(),
            summary: alone.sense_to_act.summary(),
            late: alone.sense_to_act.count_above(period_ns),
        },
        Row {
            name: format!("daemon wake-up {with}"),
            summary: loaded.wake.summary(),
            late: loaded.wake.count_above(period_ns),
        },
        Row {
            name: format!("daemon compute {with}"),
            summary: loaded.compute.summary(),
            late: loaded.compute.count_above(period_ns),
        },
        Row {
            name: format!("daemon sensor-to-actuation {with}"),
            summary: loaded.sense_to_act.summary(),
            late: loaded.sense_to_act.count_above(period_ns),
        },
    ];
    if cli.baseline.is_some() {
        for (name, d) in [
            ("baseline wake-up", &baseline.wake),
            ("baseline compute", &baseline.compute),
            ("baseline sensor-to-actuation", &baseline.sense_to_act),
        ] {
            rows.push(Row {
                name: name.into(),
                summary: d.summary(),
                late: d.count_above(period_ns),
            });
        }
    }
    if cli.tunnel {
        let crossing = &tunnel.remote.crossing;
        for (name, d) in [
            ("daemon wake-up +tunnel", &tunnel.wake),
            ("daemon compute +tunnel", &tunnel.compute),
            ("daemon sensor-to-actuation +tunnel", &tunnel.sense_to_act),
            (
                "remote state latency (robot subscriber → viewer subscriber)",
                &crossing.near_to_far,
            ),
            (
                "remote state latency (period start → viewer subscriber)",
                &crossing.start_to_far,
            ),
        ] {
            rows.push(Row {
                name: name.into(),
                summary: d.summary(),
                late: d.count_above(period_ns),
            });
        }
    }

    let mut out = String::new();
    writeln!(
        out,
        "{} s x {} round(s) each, 1/{} s period, SCHED_FIFO {} on CPU {}; PM QoS {}{}; simulator {}; daemon [rt] extra: {}",
        cli.seconds,
        cli.rounds,
        cli.rate_hz,
        cli.priority,
        cli.cpu,
        match (cli.pm_qos_us.0, cli.daemon_without_pm_qos) {
            (None, _) => "off".to_string(),
            (Some(us), false) => format!("{us} µs"),
            (Some(us), true) => format!("{us} µs for cyclictest only"),
        },
        pm_qos
            .as_deref()
            .map_or(String::new(), |q| format!(" (cyclictest: {q})")),
        if cli.sim_anywhere {
            "on any CPU".to_string()
        } else {
            format!("off CPU {}", cli.cpu)
        },
        if cli.daemon_rt.is_empty() {
            "none".to_string()
        } else {
            cli.daemon_rt.join("; ")
        },
    )?;
    if cli.tunnel {
        writeln!(out, "{}", remote::describe(cli))?;
    }
    writeln!(out)?;
    writeln!(
        out,
        "| µs | n | min | p50 | p99 | p99.9 | max | > 1 period |"
    )?;
    writeln!(out, "|---|---:|---:|---:|---:|---:|---:|---:|")?;
    for r in &rows {
        match r.summary {
            Some(s) => writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                r.name,
                s.count,
                us(s.min_ns),
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
                r.late
            )?,
            None => writeln!(out, "| {} | 0 | | | | | | |", r.name)?,
        }
    }
    let (ct, a, l) = (rows[0].summary, rows[1].summary, rows[4].summary);
    writeln!(out)?;
    writeln!(out, "| wake-up ratio | min | p50 | p99 | p99.9 | max |")?;
    writeln!(out, "|---|---:|---:|---:|---:|---:|")?;
    let mut ratios = vec![
        ("daemon / cyclictest".to_string(), a, ct),
        (format!("daemon {with} / cyclictest"), l, ct),
        (format!("daemon {with} / daemon"), l, a),
    ];
    if cli.tunnel {
        ratios.push(("daemon +tunnel / daemon".into(), tunnel.wake.summary(), a));
    }
    if cli.baseline.is_some() {
        let (c, s2a) = (rows[2].summary, rows[3].summary);
        ratios.push((
            "compute: daemon / baseline".into(),
            c,
            baseline.compute.summary(),
        ));
        ratios.push((
            "sensor-to-actuation: daemon / baseline".into(),
            s2a,
            baseline.sense_to_act.summary(),
        ));
    }
    for (name, x, y) in ratios {
        writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} |",
            ratio(x, y, |s| s.min_ns),
            ratio(x, y, |s| s.p50_ns),
            ratio(x, y, |s| s.p99_ns),
            ratio(x, y, |s| s.p999_ns),
            ratio(x, y, |s| s.max_ns),
        )?;
    }
    writeln!(out)?;
    let per_k = |n: u64, of: u64| 1000.0 * n as f64 / of.max(1) as f64;
    writeln!(
        out,
        "skipped deadlines: daemon {} in {} periods ({:.2}/1000), {with} {} in {} ({:.2}/1000); cyclictest wake-ups later than a period: {} in {} ({:.2}/1000)",
        alone.missed,
        alone.periods,
        per_k(alone.missed, alone.periods),
        loaded.missed,
        loaded.periods,
        per_k(loaded.missed, loaded.periods),
        rows[0].late,
        floor.len(),
        per_k(rows[0].late, floor.len() as u64),
    )?;
    if cli.tunnel {
        writeln!(
            out,
            "skipped deadlines +tunnel: {} in {} periods ({:.2}/1000)",
            tunnel.missed,
            tunnel.periods,
            per_k(tunnel.missed, tunnel.periods),
        )?;
        writeln!(out, "{}", tunnel.remote.loss_line())?;
    }
    for (name, pooled) in [("alone", &alone), (&*with, &loaded), ("+tunnel", &tunnel)] {
        for (i, ag) in pooled.agreements.iter().enumerate() {
            writeln!(
                out,
                "{}",
                agreement_line(&format!("{name}, round {}", i + 1), ag)
            )?;
        }
    }
    print!("{out}");

    if let Some(path) = &cli.json {
        let report = Report {
            seconds: cli.seconds,
            rounds: cli.rounds,
            monitors: cli.monitors,
            priority: cli.priority,
            cpu: cli.cpu,
            rate_hz: cli.rate_hz,
            pm_qos,
            daemon_skipped_deadlines: alone.missed,
            loaded_skipped_deadlines: loaded.missed,
            rows,
            agreements_alone: alone.agreements,
            agreements_loaded: loaded.agreements,
            tunnel: cli
                .tunnel
                .then(|| TunnelReport::new(ctx, tunnel.remote, tunnel.missed, tunnel.agreements)),
        };
        std::fs::write(path, serde_json::to_vec_pretty(&report)?)
            .with_context(|| format!("{}", path.display()))?;
    }
    Ok(())
}

/// One line on whether the daemon's published statistics match its per-period samples.
fn agreement_line(name: &str, a: &Agreement) -> String {
    let mut line = format!(
        "published loop statistics ({name}): {} periods, {} not received; ",
        a.cycles, a.lost
    );
    if a.holds() {
        line.push_str("histograms identical to the per-period samples for ");
        let names: Vec<&str> = a.metrics.iter().map(|m| m.name).collect();
        line.push_str(&names.join(", "));
        let _ = write!(
            line,
            "; skipped deadlines {} = {}",
            a.overruns_published, a.overruns_sampled
        );
    } else {
        line.push_str("DISAGREE:");
        if a.overruns_published != a.overruns_sampled {
            let _ = write!(
                line,
                " skipped deadlines published {} vs sampled {};",
                a.overruns_published, a.overruns_sampled
            );
        }
        for m in &a.metrics {
            if !m.histograms_identical || m.published_count != m.sampled_count {
                let _ = write!(
                    line,
                    " {} histogram of {} vs {} samples;",
                    m.name, m.published_count, m.sampled_count
                );
            }
            for q in m.quantiles.iter().filter(|q| !q.same_bucket) {
                let _ = write!(
                    line,
                    " {} {} exact {} µs, published ≤ {} µs;",
                    m.name,
                    q.label,
                    us(q.exact_ns),
                    us(q.published_ns)
                );
            }
        }
    }
    line
}
