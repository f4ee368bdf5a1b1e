//! `balanced-replay` (also `balanced replay`): a recording fed again through the control loop.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use replay::{check, counterfactual, Log};

/// Replays a balanced-log recording through the daemon's control loop.
///
/// Without --config: with the configuration the recording holds, and checks that every frame,
/// state sample, observer sample and event comes out bit for bit (exit 0), or names the first
/// period and field that differs (exit 1). With --config FILE of another configuration: writes
/// what that controller would have commanded on the same measurements (open loop) to --out and
/// a comparison figure to --figure. Exit 2: the recording or the configuration cannot be used.
#[derive(Parser)]
#[command(name = "balanced-replay", version)]
struct Cli {
    /// The recording (balanced-log --out), finished or cut short.
    log: PathBuf,
    /// Another configuration to replay with (a counterfactual unless it is the recording's).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where the counterfactual's MCAP goes (default: LOG with .replay.mcap).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where the comparison figure goes (default: LOG with .replay.png).
    #[arg(long)]
    figure: Option<PathBuf>,
    /// zstd level of the written MCAP's chunks (0: zstd's default; 19 packs a golden log).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=22))]
    zstd_level: u32,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    json: bool,
}

fn beside(log: &Path, ext: &str) -> PathBuf {
    log.with_extension(ext)
}

fn run(cli: &Cli) -> Result<ExitCode, replay::ReplayError> {
    let started = Instant::now();
    let log = Log::read(&cli.log)?;
    let read_s = started.elapsed().as_secs_f64();
    if let Some(why) = &log.cut_short {
        eprintln!(
            "balanced-replay: {} ends early ({why}): replaying up to its last whole chunk",
            cli.log.display()
        );
    }
    let cfg = replay::run::configuration(&log, cli.config.as_deref())?;
    let recorded_sha = log.sources.as_ref().map(|s| s.sha256());
    let same = recorded_sha.as_deref() == Some(cfg.sources.sha256().as_str());
    let periods = log.periods.len();
    if same && cli.out.is_none() {
        let checked = check(&log, &cfg);
        let total_s = started.elapsed().as_secs_f64();
        if cli.json {
            println!("{}", serde_json::to_string(&checked).unwrap_or_default());
        }
        eprintln!(
            "balanced-replay: {} periods, {} frames with the recorded configuration (sha256 {}) in {total_s:.3} s (reading {read_s:.3} s){}",
            checked.periods,
            checked.frames,
            checked.config_sha256,
            if log.incomplete_tail > 0 {
                format!("; the last {} period(s) not replayed: their frames are not all in the file", log.incomplete_tail)
            } else {
                String::new()
            }
        );
        return Ok(match checked.first_difference {
            None => {
                eprintln!("balanced-replay: identical to the recording, bit for bit");
                ExitCode::SUCCESS
            }
            Some(d) => {
                eprintln!("balanced-replay: differs from the recording: {d}");
                ExitCode::from(1)
            }
        });
    }
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| beside(&cli.log, "replay.mcap"));
    let figure = cli
        .figure
        .clone()
        .unwrap_or_else(|| beside(&cli.log, "replay.png"));
    let result = counterfactual(
        &log,
        &cfg,
        &replay::run::Output {
            mcap: &out,
            figure: Some(&figure),
            zstd_level: cli.zstd_level,
        },
    )?;
    if cli.json {
        println!("{}", serde_json::to_string(&result).unwrap_or_default());
    }
    eprintln!(
        "balanced-replay: {periods} periods replayed open loop with {} (sha256 {}) in {:.3} s: {}{}",
        cli.config.as_deref().unwrap_or(Path::new("the recorded configuration")).display(),
        result.config_sha256,
        started.elapsed().as_secs_f64(),
        result.mcap.display(),
        result.figure.as_ref().map(|f| format!(", {}", f.display())).unwrap_or_default()
    );
    match &result.first_difference {
        Some(d) => eprintln!(
            "balanced-replay: first difference {d}; largest torque change right {:.6} N·m, left {:.6} N·m",
            result.max_torque_change_nm[0], result.max_torque_change_nm[1]
        ),
        None => eprintln!("balanced-replay: the same commands as recorded"),
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let cli = cli_docs::parse::<Cli>();
    match run(&cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("balanced-replay: error: {:#}", anyhow::Error::new(e));
            ExitCode::from(2)
        }
    }
}
