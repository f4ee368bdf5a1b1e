//! `balanced-sim`: the robot on the bus (`run`), plant and controller in lock-step (`offline`),
//! or the paper's controller against baselines over a grid of stresses (`study`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use clap::{Parser, Subcommand};
use control::{gaincheck, Model, Surface};
use drivers::BusSpec;
use plant_sim::offline::{
    load_profile, load_timing, write_outputs, Case, OfflineError, OfflineRun,
};
use plant_sim::realtime::{Faults, Scenario, Silence};
use plant_sim::sim_config::SimConfig;
use plant_sim::study::{write_outputs as write_study, Study};
use sim::Disturbance;
use sim::StepRule;

#[derive(Parser)]
#[command(name = "balanced-sim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DisturbanceArg {
    /// The paper's §IV sinusoids.
    Paper,
    /// No disturbance.
    None,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SurfaceArg {
    /// σ = (ẋ − v_c) + λ3(θ̇ + λ2θ) of the paper's (31).
    Paper,
    /// σ = (ẋ − v_c) + λ3(θ̇ + λ2(θ − θ*)), θ* from the estimated disturbances.
    Compensated,
}

impl From<SurfaceArg> for Surface {
    fn from(arg: SurfaceArg) -> Self {
        match arg {
            SurfaceArg::Paper => Surface::Paper,
            SurfaceArg::Compensated => Surface::Compensated,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Be the robot on the bus: two ODrive axes and an IMU, the plant integrated in real time.
    Run {
        /// The bus: can:IFACE or shm:NAME.
        #[arg(long, value_parser = parse_bus)]
        bus: BusSpec,
        /// The simulator's configuration (e.g. deploy/config/sim.toml).
        #[arg(long)]
        config: PathBuf,
        /// The disturbance acting on the plant.
        #[arg(long, value_enum, default_value = "config")]
        scenario: Scenario,
        /// Commissioning: the robot never leaves its stand (held at `[plant] stand_pitch_rad`), its
        /// wheels turn free in the air; standard input takes hand turns, one a line:
        /// `turn right|left forward|backward`.
        #[arg(long, conflicts_with = "scenario")]
        stand: bool,
        /// Fault injection: stop sending these sensor frames (heartbeats continue) from
        /// --silence-after seconds after the robot leaves its stand (with --stand: after the
        /// start). The moment is logged with the CLOCK_MONOTONIC time of the last period whose
        /// frames were all sent.
        #[arg(long, value_enum, requires = "silence_after")]
        silence: Option<Silence>,
        /// Seconds after the robot leaves its stand (the drives first armed; with --stand, after
        /// the start) at which --silence begins.
        #[arg(long, requires = "silence", value_parser = non_negative)]
        silence_after: Option<f64>,
    },
    /// Plant and controller stepped in lock-step in one process, far faster than real time.
    #[command(allow_negative_numbers = true)]
    Offline {
        /// Reference case of the paper's §IV.
        #[arg(long, value_enum)]
        case: Case,
        /// Configuration file (default: the built-in deploy/config/paper.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Simulated time, s.
        #[arg(long, default_value_t = 40.0)]
        duration: f64,
        /// Control rate, Hz (default: the configuration's rate_hz).
        #[arg(long)]
        rate: Option<f64>,
        /// Disturbance acting on the plant.
        #[arg(long, value_enum, default_value = "paper")]
        disturbance: DisturbanceArg,
        /// Sliding surface, overriding the configuration's controller.surface.
        #[arg(long, value_enum)]
        surface: Option<SurfaceArg>,
        /// CSV velocity profile (`t,v,omega`) replacing the case's (v_r, ω_r); the case's q_r0 stays.
        #[arg(long)]
        profile: Option<PathBuf>,
        /// The computer's timing: `quiet` (lock-step), `loaded`, `vm`, or a TOML file of
        /// wake-up latency points (docs/compensated-surface.md §9).
        #[arg(long, default_value = "quiet")]
        timing: String,
        /// Seed of a preset's latency draws.
        #[arg(long, default_value_t = 1)]
        timing_seed: u64,
        /// Tell the controller the nominal step whatever the timing (how a controller that
        /// ignores its clock fares), instead of the measured one.
        #[arg(long)]
        nominal_step: bool,
        /// Run even when the gain check fails (to show what the check prevents).
        #[arg(long)]
        skip_gain_check: bool,
        /// Skip the PNG figures.
        #[arg(long)]
        no_figures: bool,
        /// Output directory for trace.csv, metrics.json and the figures.
        #[arg(long)]
        out: PathBuf,
    },
    /// The paper's controller and its baselines over a grid of stresses (docs/controller-study.md).
    Study {
        /// Configuration file (default: the built-in deploy/config/paper.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Simulated time per run, s.
        #[arg(long, default_value_t = 40.0)]
        duration: f64,
        /// Cases to run (default: both).
        #[arg(long, value_enum, value_delimiter = ',')]
        cases: Vec<Case>,
        /// Conditions to run, by name (default: all; an unknown name lists them).
        #[arg(long, value_delimiter = ',')]
        conditions: Vec<String>,
        /// Controllers to run, by name (default: all; an unknown name lists them).
        #[arg(long, value_delimiter = ',')]
        controllers: Vec<String>,
        /// Worker threads (default: the available cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Skip the PNG figures.
        #[arg(long)]
        no_figures: bool,
        /// Output directory for study.csv, study.md and the figures.
        #[arg(long)]
        out: PathBuf,
    },
}

fn positive(name: &'static str, value: f64) -> Result<f64, OfflineError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(OfflineError::Argument { name, value })
    }
}

fn non_negative(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{text:?} is not a finite number of seconds ≥ 0")),
    }
}

fn parse_bus(text: &str) -> Result<BusSpec, String> {
    BusSpec::parse(text).map_err(|e| e.to_string())
}

/// What `run` simulates: the free robot under a scenario, or the stand.
enum RunMode {
    Free(Scenario),
    Stand,
}

fn run(bus: &BusSpec, config: &Path, mode: RunMode, faults: Faults) -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cfg = match SimConfig::load(config) {
        Ok(cfg) => cfg,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            tracing::error!("installing signal handlers: {e}");
            return ExitCode::FAILURE;
        }
    }
    let result = match mode {
        RunMode::Free(scenario) => {
            plant_sim::realtime::run_with_faults(&cfg, bus, scenario, faults, &stop)
        }
        RunMode::Stand => match plant_sim::stand::spawn_stdin_reader() {
            Ok(hands) => plant_sim::realtime::run_on_stand(&cfg, bus, faults, hands, &stop),
            Err(e) => Err(anyhow::anyhow!("starting the stdin reader: {e}")),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn study(
    config: Option<&Path>,
    duration: f64,
    cases: Vec<Case>,
    conditions: &[String],
    controllers: &[String],
    jobs: Option<usize>,
    no_figures: bool,
    out: &Path,
) -> ExitCode {
    let started = Instant::now();
    let setup = (|| -> anyhow::Result<Study> {
        let cfg = match config {
            Some(path) => settings::load_control(path)?,
            None => control::paper_defaults(),
        };
        // The study runs both surfaces, whichever the file names: each must pass the validation.
        for surface in [control::Surface::Paper, control::Surface::Compensated] {
            let gains = control::Gains {
                surface,
                ..cfg.gains
            };
            control::ControlConfig::from_parts(cfg.robot, cfg.rate_hz, gains, cfg.limits)
                .map_err(settings::ConfigError::from)?;
        }
        let jobs = match jobs {
            Some(0) => anyhow::bail!("--jobs must be at least 1"),
            Some(n) => n,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        Ok(Study::new(
            cfg,
            positive("duration", duration)?,
            cases,
            conditions,
            controllers,
            jobs,
        )?)
    })();
    let study = match setup {
        Ok(study) => study,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let cells = study.cells().len();
    let written = study.run().and_then(|results| {
        let simulated = started.elapsed();
        write_study(&study, &results, out, !no_figures).map(|paths| (paths, simulated))
    });
    match written {
        Ok((paths, simulated)) => {
            println!(
                "{cells} runs of {} s on {} threads in {:.2} s (simulation {:.2} s); wrote {} files to {}",
                study.duration_s,
                study.jobs,
                started.elapsed().as_secs_f64(),
                simulated.as_secs_f64(),
                paths.len(),
                out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    let cli = cli_docs::parse::<Cli>();
    match cli.command {
        Command::Study {
            config,
            duration,
            cases,
            conditions,
            controllers,
            jobs,
            no_figures,
            out,
        } => study(
            config.as_deref(),
            duration,
            cases,
            &conditions,
            &controllers,
            jobs,
            no_figures,
            &out,
        ),
        Command::Run {
            bus,
            config,
            scenario,
            stand,
            silence,
            silence_after,
        } => {
            let faults = Faults {
                silence: silence.zip(silence_after),
            };
            let mode = if stand {
                RunMode::Stand
            } else {
                RunMode::Free(scenario)
            };
            run(&bus, &config, mode, faults)
        }
        Command::Offline {
            case,
            config,
            duration,
            rate,
            disturbance,
            surface,
            profile,
            timing,
            timing_seed,
            nominal_step,
            skip_gain_check,
            no_figures,
            out,
        } => {
            let started = Instant::now();
            let run = (|| -> Result<_, OfflineError> {
                let mut cfg = match &config {
                    Some(path) => settings::load_control(path)?,
                    None => control::paper_defaults(),
                };
                if let Some(rate) = rate {
                    cfg.rate_hz = positive("rate", rate)?;
                }
                if let Some(surface) = surface {
                    cfg.gains.surface = surface.into();
                }
                // The overridden configuration through the validation the file passed.
                let cfg = control::ControlConfig::from_parts(
                    cfg.robot,
                    cfg.rate_hz,
                    cfg.gains,
                    cfg.limits,
                )
                .map_err(settings::ConfigError::from)?;
                let rule = if nominal_step {
                    StepRule::Nominal
                } else {
                    StepRule::Measured
                };
                let timing =
                    load_timing(&timing, cfg.period(), timing_seed)?.map(|model| (model, rule));
                Ok(OfflineRun {
                    case,
                    config: cfg,
                    duration_s: positive("duration", duration)?,
                    disturbance: match disturbance {
                        DisturbanceArg::Paper => Disturbance::Paper { scale: 1.0 },
                        DisturbanceArg::None => Disturbance::None,
                    },
                    profile: profile.as_deref().map(load_profile).transpose()?,
                    timing,
                })
            })();
            let run = match run {
                Ok(run) => run,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let report = gaincheck::check(
                &Model::new(run.config.robot),
                &run.config.gains,
                run.config.period(),
            );
            if !report.is_stable() {
                for fault in &report.faults {
                    eprintln!("gain check: {fault}");
                }
                if !skip_gain_check {
                    return ExitCode::from(2);
                }
                eprintln!(
                    "warning: running with gains that fail the gain check (--skip-gain-check)"
                );
            }
            let outcome = run.simulate();
            let simulated = started.elapsed();
            let written = write_outputs(&outcome, &out).and_then(|()| {
                if no_figures {
                    Ok(Vec::new())
                } else {
                    let title = format!("case {} ({} Hz)", case.name(), run.config.rate_hz);
                    Ok(figures::write_figures(&outcome.rows, &out, &title)?)
                }
            });
            match written {
                Ok(figures) => {
                    let m = &outcome.metrics;
                    println!(
                        "case {} ({} surface): fell={} max|theta|={:.4} rad, RMS last 10 s: x_e={:.4} m y_e={:.4} m delta_e={:.4} rad, chattering {:.4} N.m",
                        case.name(),
                        outcome.surface.name(),
                        m.fell,
                        m.max_abs_theta,
                        m.x_e_rms_last10,
                        m.y_e_rms_last10,
                        m.delta_e_rms_last10,
                        m.chattering_index
                    );
                    println!(
                        "wrote {}/trace.csv, metrics.json and {} figures in {:.1} ms (simulation {:.1} ms)",
                        out.display(),
                        figures.len(),
                        started.elapsed().as_secs_f64() * 1e3,
                        simulated.as_secs_f64() * 1e3
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
