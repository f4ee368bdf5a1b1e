//! balanced-identify: the robot's parameters from a `balanced-log` recording of it balancing
//! under an excitation reference (docs/identification.md, "Using it").

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use identify::{identify, Anchor, AnchorKind, Identification, Known, Options, Sample};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum AnchorArg {
    /// Jr, one wheel's inertia (default value: the robot file's jr).
    Jr,
    /// L, the centre of gravity's height above the axle (default value: the robot file's l).
    L,
    /// The drives' mean torque scale (default value: 1, the motor constants trusted).
    Torque,
}

/// Identifies the robot's parameters from a recording (MCAP) of it balancing.
#[derive(Debug, Parser)]
#[command(name = "balanced-identify", version)]
struct Cli {
    /// The recording, written by balanced-log.
    log: PathBuf,
    /// The robot parameter file (robot.toml): mp, mr, r, d_bar and g are taken as measured.
    #[arg(long)]
    robot: PathBuf,
    /// Write the identified `[robot]` file here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every figure as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Low-pass cutoff of the zero-phase filter, Hz.
    #[arg(long, default_value_t = Options::DEFAULT_CUTOFF_HZ)]
    cutoff_hz: f64,
    /// Butterworth order (even).
    #[arg(long, default_value_t = 4)]
    order: usize,
    /// Start of the window, s since the first Running sample.
    #[arg(long)]
    from: Option<f64>,
    /// End of the window, s since the first Running sample.
    #[arg(long)]
    to: Option<f64>,
    /// The figure that fixes the scale, which the recording cannot (docs/identification.md).
    #[arg(long, value_enum, default_value_t = AnchorArg::Jr)]
    anchor: AnchorArg,
    /// The anchor's value (default: see --anchor).
    #[arg(long)]
    anchor_value: Option<f64>,
    /// The anchor's relative standard deviation.
    #[arg(long, default_value_t = 0.1)]
    anchor_sd: f64,
}

#[derive(Debug, thiserror::Error)]
enum CliError {
    #[error("reading {path}: {source}")]
    Robot {
        path: PathBuf,
        source: settings::ConfigError,
    },
    #[error(transparent)]
    Recording(#[from] monitor::MonitorError),
    #[error("{path}: {source}")]
    Identify {
        path: PathBuf,
        source: identify::IdentifyError,
    },
    #[error("not writing {path}: the identified parameters are not physical:\n{detail}")]
    Implausible { path: PathBuf, detail: String },
    #[error("the identified robot file does not read back ({source}); not written to {path}")]
    RoundTrip {
        path: PathBuf,
        source: settings::ConfigError,
    },
    #[error("writing {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("encoding the report: {0}")]
    Json(#[from] serde_json::Error),
}

fn write(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text).map_err(|source| CliError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The recording's state samples, Running flagged, time in seconds of CLOCK_MONOTONIC.
fn samples(log: &Path) -> Result<Vec<Sample>, CliError> {
    let rec = monitor::readback::read_partial_of(log, &[monitor::readback::Payload::State])?;
    if let Some(why) = &rec.cut_short {
        eprintln!("{}: cut short ({why}); using what was read", log.display());
    }
    let running = ipc_types::Mode::Running.code();
    Ok(rec
        .states
        .iter()
        .map(|s| Sample {
            seq: s.seq,
            t: s.t_ns as f64 * 1e-9,
            running: s.mode == running,
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
            tau_right: s.tau_right,
            tau_left: s.tau_left,
        })
        .collect())
}

fn run(cli: &Cli) -> Result<(), CliError> {
    let robot_err = |source| CliError::Robot {
        path: cli.robot.clone(),
        source,
    };
    let text = settings::read(&cli.robot).map_err(robot_err)?;
    let file = settings::parse_robot(&cli.robot, &text).map_err(robot_err)?;
    let (kind, default) = match cli.anchor {
        AnchorArg::Jr => (AnchorKind::WheelInertia, file.jr),
        AnchorArg::L => (AnchorKind::ComHeight, file.l),
        AnchorArg::Torque => (AnchorKind::TorqueScale, 1.0),
    };
    let opts = Options {
        cutoff_hz: cli.cutoff_hz,
        order: cli.order,
        from_s: cli.from,
        to_s: cli.to,
        ..Options::new(Anchor {
            kind,
            value: cli.anchor_value.unwrap_or(default),
            rel_sd: cli.anchor_sd,
        })
    };
    let samples = samples(&cli.log)?;
    let id: Identification =
        identify(&samples, &Known::from(&file), &opts).map_err(|source| CliError::Identify {
            path: cli.log.clone(),
            source,
        })?;
    print!("{}", identify::table(&id, &file));
    if let Some(path) = &cli.json {
        write(path, &serde_json::to_string_pretty(&id)?)?;
    }
    if let Some(path) = &cli.out {
        if !id.problems.is_empty() {
            let detail: Vec<String> = id
                .problems
                .iter()
                .map(|p| format!("  {}", p.detail))
                .collect();
            return Err(CliError::Implausible {
                path: path.clone(),
                detail: detail.join("\n"),
            });
        }
        let toml = identify::robot_toml(&id, &cli.log.display().to_string());
        settings::parse_robot(path, &toml).map_err(|source| CliError::RoundTrip {
            path: path.clone(),
            source,
        })?;
        write(path, &toml)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = cli_docs::parse::<Cli>();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("balanced-identify: {e}");
            ExitCode::FAILURE
        }
    }
}
