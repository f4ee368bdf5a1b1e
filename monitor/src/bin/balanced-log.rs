//! balanced-log: records a running balanced daemon (and simulator) to MCAP and CSV, serves it
//! live over the Foxglove WebSocket protocol, and plots recordings.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use ipc_types::DEFAULT_PREFIX;
use monitor::readback;
use monitor::recorder::{RecordOptions, Recording, StopReason, DEFAULT_LIVE};

#[derive(Parser, Debug)]
#[command(
    name = "balanced-log",
    version,
    about = "Record a running balanced daemon to MCAP (and CSV), serve it live to Foxglove, plot recordings",
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    /// MCAP file to write (overwritten if it exists).
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Instance prefix of the services (the daemon's ipc.prefix).
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Also write state samples joined with the observer and truth to this CSV file.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Also serve the channels over the Foxglove WebSocket protocol on ADDR (default 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_LIVE)]
    live: Option<SocketAddr>,
    /// Stop after S seconds.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Sleep between two drains of the subscribers, ms (keep it well below 64 ms at 1 kHz).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=20))]
    poll_ms: u64,
    /// How the messages are written: cdr (ROS 2 CDR with ros2msg schemas: compact, read by
    /// Foxglove, PlotJuggler and python mcap-ros2-support) or json (JSON schemas: readable as text).
    #[arg(long, default_value_t = records::Encoding::Cdr)]
    encoding: records::Encoding,
    /// Also write every bus frame decoded (signals named by the DBC) as JSON on /P/frames/decoded.
    #[arg(long)]
    decoded_frames: bool,
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Print a recording's channels, message counts and sequence ranges.
    Info {
        /// The MCAP file written by balanced-log.
        file: PathBuf,
    },
    /// Write a recording's bus frames as a `candump -L` log (canplayer, cantools).
    ExportCandump {
        /// The MCAP file written by balanced-log.
        file: PathBuf,
        /// Where to write the log (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Interface name written on every line.
        #[arg(long, default_value = "can0")]
        iface: String,
    },
    /// Write a recording's bus frames decoded by the DBC (message, node, signals in physical
    /// units) as JSON lines, one frame per line.
    ExportFrames {
        /// The MCAP file written by balanced-log.
        file: PathBuf,
        /// Where to write the lines (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Render the offline mode's figures from a recording, and its health figures when it has
    /// health samples.
    Plot {
        /// The MCAP file written by balanced-log.
        file: PathBuf,
        /// Directory for the PNG figures (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Title above each figure (default: the file name).
        #[arg(long)]
        title: Option<String>,
    },
}

fn main() -> ExitCode {
    let cli = cli_docs::parse::<Cli>();
    let result = match &cli.command {
        Some(Cmd::Plot { file, out, title }) => plot(file, out, title.as_deref()),
        Some(Cmd::Info { file }) => info(file),
        Some(Cmd::ExportCandump { file, out, iface }) => {
            export_candump(file, out.as_deref(), iface)
        }
        Some(Cmd::ExportFrames { file, out }) => export_frames(file, out.as_deref()),
        None => record(&cli),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("balanced-log: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn plot(file: &std::path::Path, out: &std::path::Path, title: Option<&str>) -> Result<()> {
    let title = title.map(str::to_string).unwrap_or_else(|| {
        file.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "recording".into())
    });
    let written = readback::plot(file, out, &title)?;
    for path in written {
        println!("{}", path.display());
    }
    Ok(())
}

fn export_candump(
    file: &std::path::Path,
    out: Option<&std::path::Path>,
    iface: &str,
) -> Result<()> {
    if iface.is_empty() || iface.contains(char::is_whitespace) {
        bail!("--iface {iface:?}: an interface name has no spaces");
    }
    let rec = readback::read(file)?;
    let log = readback::candump(&rec, iface);
    match out {
        Some(path) => {
            std::fs::write(path, &log).with_context(|| format!("writing {}", path.display()))?;
            eprintln!(
                "balanced-log: {} frames to {}",
                rec.frames.len(),
                path.display()
            );
        }
        None => {
            use std::io::Write;
            std::io::stdout()
                .write_all(log.as_bytes())
                .context("writing standard output")?;
        }
    }
    Ok(())
}

fn export_frames(file: &std::path::Path, out: Option<&std::path::Path>) -> Result<()> {
    use std::io::Write;
    let rec = readback::read_partial_of(file, &[readback::Payload::Frame])?;
    if let Some(why) = &rec.cut_short {
        eprintln!(
            "balanced-log: {}: the recording ends early: {why}",
            file.display()
        );
    }
    let mut sink: Box<dyn Write> = match out {
        Some(path) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    for frame in &rec.frames {
        let decoded = monitor::decoded::DecodedFrameRecord::from(frame);
        serde_json::to_writer(&mut sink, &decoded).context("writing a decoded frame")?;
        sink.write_all(b"\n").context("writing a decoded frame")?;
    }
    sink.flush().context("writing the decoded frames")?;
    if let Some(path) = out {
        eprintln!(
            "balanced-log: {} frames decoded to {}",
            rec.frames.len(),
            path.display()
        );
    }
    Ok(())
}

fn info(file: &std::path::Path) -> Result<()> {
    // A recording cut short (the logger killed, the disk full) is shown up to where it ends.
    let (rec, unfinished) = match readback::read(file) {
        Ok(rec) => (rec, None),
        Err(e) => match readback::read_partial(file) {
            Ok(rec) => (rec, Some(e)),
            Err(_) => return Err(e.into()),
        },
    };
    if let Some(e) = unfinished {
        let why = rec.cut_short.clone().unwrap_or_else(|| e.to_string());
        println!("{}: the recording ends early: {why}", file.display());
    }
    let range = |seqs: Vec<u64>| match (seqs.iter().min(), seqs.iter().max()) {
        (Some(a), Some(b)) => format!("seq {a}..={b}, {} missing", (b - a + 1) - seqs.len() as u64),
        _ => String::new(),
    };
    let ranges = [
        (
            "StateSample",
            range(rec.states.iter().map(|s| s.seq).collect()),
        ),
        (
            "ObserverSample",
            range(rec.observers.iter().map(|s| s.seq).collect()),
        ),
        (
            "LoopStatsSample",
            range(rec.loop_stats.iter().map(|s| s.seq).collect()),
        ),
        (
            "EventSample",
            range(rec.events.iter().map(|s| s.seq).collect()),
        ),
        (
            "TruthSample",
            range(rec.truths.iter().map(|s| s.seq).collect()),
        ),
        (
            "FrameSample",
            // In CDR a message holds a period's frames: say how many frames that is.
            format!(
                "{} frames, {}",
                rec.frames.len(),
                range(rec.frames.iter().map(|s| s.seq).collect())
            ),
        ),
        (
            "HealthSample",
            range(rec.health.iter().map(|s| s.seq).collect()),
        ),
    ];
    println!("{}", file.display());
    for c in &rec.channels {
        let schema = c.schema_name.as_deref().unwrap_or("-");
        let seqs = ranges
            .iter()
            .find(|(k, _)| schema.contains(k))
            .map_or("", |(_, r)| r.as_str());
        println!(
            "  {:<28} {:>8} messages  {:<30} {}/{}  {seqs}",
            c.topic,
            c.messages,
            schema,
            c.schema_encoding.as_deref().unwrap_or("-"),
            c.message_encoding
        );
    }
    if let (Some(a), Some(b)) = (rec.states.first(), rec.states.last()) {
        println!(
            "  state span {:.3} s",
            b.t_ns.saturating_sub(a.t_ns) as f64 * 1e-9
        );
    }
    Ok(())
}

fn record(cli: &Cli) -> Result<()> {
    let Some(out) = cli.out.clone() else {
        bail!("--out FILE.mcap is required");
    };
    let duration = match cli.duration {
        Some(s) if !(s.is_finite() && s > 0.0) => {
            bail!("--duration must be a positive number of seconds")
        }
        Some(s) => Some(Duration::from_secs_f64(s)),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signals")?;
    }
    let opts = RecordOptions {
        prefix: cli.prefix.clone(),
        out: out.clone(),
        csv: cli.csv.clone(),
        live: cli.live,
        duration,
        poll: Duration::from_millis(cli.poll_ms),
        encoding: cli.encoding,
        decoded_frames: cli.decoded_frames,
    };
    let recording = Recording::start(opts)?;
    eprintln!(
        "balanced-log: recording prefix {:?} to {}",
        cli.prefix,
        out.display()
    );
    if let (Some(addr), Some(port)) = (cli.live, recording.live_port()) {
        eprintln!("balanced-log: live: ws://{}:{port}", addr.ip());
    }
    let summary = recording.run(&stop, |topic| eprintln!("balanced-log: attached {topic}"))?;
    let why = match summary.reason {
        StopReason::Signal => "signal",
        StopReason::Duration => "duration elapsed",
        StopReason::DaemonGone => "the daemon's services have no publisher any more",
    };
    eprintln!(
        "balanced-log: stopped ({why}); wrote {}",
        summary.out.display()
    );
    for c in &summary.channels {
        if c.messages > 0 || c.gaps > 0 {
            eprintln!(
                "balanced-log:   {:<28} {:>8} messages{}",
                c.topic,
                c.messages,
                if c.gaps > 0 {
                    format!(", {} lost (subscriber buffer overflowed)", c.gaps)
                } else {
                    String::new()
                }
            );
        }
    }
    match &summary.config_sha256 {
        Some(sha256) => eprintln!("balanced-log:   configuration sha256 {sha256}"),
        None => {
            eprintln!("balanced-log:   no configuration recorded (balanced replay needs --config)")
        }
    }
    if let Some(csv) = &cli.csv {
        eprintln!(
            "balanced-log:   {} rows to {}",
            summary.csv_rows,
            csv.display()
        );
    }
    Ok(())
}
