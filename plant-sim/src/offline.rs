//! `balanced-sim offline`: plant and controller stepped in lock-step in one process, writing the
//! trace, the metrics and the figures of a run.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use control::{ControlConfig, Profile, Reference, Surface, VelocityTable};
use serde::Serialize;
use settings::{ConfigError, ProfileError};
use sim::{
    Disturbance, Metrics, OfflineSim, StepRule, TimingError, TimingModel, TimingPreset, TraceRow,
};
use thiserror::Error;

/// The paper's two reference cases (§IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Case {
    /// Case 1: a straight line.
    Line,
    /// Case 2: a circle.
    Circle,
}

impl Case {
    /// The case's reference; with `profile`, the velocity comes from the table instead, starting
    /// from the case's initial pose q_r0.
    pub fn reference(self, profile: Option<&VelocityTable>) -> Reference {
        let reference = match self {
            Case::Line => Reference::paper_line(),
            Case::Circle => Reference::paper_circle(),
        };
        match profile {
            Some(table) => {
                let mut reference = reference;
                let start = reference.sample().pose;
                Reference::new(Profile::Table(table.clone()), start)
            }
            None => reference,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Case::Line => "line",
            Case::Circle => "circle",
        }
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct OfflineRun {
    pub case: Case,
    pub config: ControlConfig,
    pub duration_s: f64,
    pub disturbance: Disturbance,
    /// A CSV velocity profile replacing the case's constant (v_r, ω_r).
    pub profile: Option<VelocityTable>,
    /// The computer's timing (None: lock-step) and the step the controller is told.
    pub timing: Option<(TimingModel, StepRule)>,
}

/// A timing file for `--timing FILE`: the wake-up latency's distribution as
/// [cumulative probability, µs] points (the latency harness's percentiles), and the seed.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TimingFile {
    latency_us: Vec<(f64, f64)>,
    #[serde(default)]
    seed: u64,
}

/// `--timing`'s argument: a preset's name (`quiet`, `loaded`, `vm`), or a timing file. `None`
/// is lock-step (`quiet`).
pub fn load_timing(
    arg: &str,
    period_s: f64,
    seed: u64,
) -> Result<Option<TimingModel>, OfflineError> {
    if let Some(preset) = TimingPreset::from_name(arg) {
        return Ok(preset.model(period_s, seed));
    }
    let path = Path::new(arg);
    let text = settings::read(path)?;
    let file: TimingFile = settings::parse_toml(path, &text)?;
    TimingModel::new(&file.latency_us, file.seed)
        .map(Some)
        .map_err(|source| OfflineError::Timing {
            path: path.to_path_buf(),
            source,
        })
}

/// Why an offline run could not complete.
#[derive(Debug, Error)]
pub enum OfflineError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{path}: {source}")]
    Profile {
        path: PathBuf,
        #[source]
        source: ProfileError,
    },
    #[error("{path}: {source}")]
    Timing {
        path: PathBuf,
        #[source]
        source: TimingError,
    },
    #[error("--{name} must be a finite number > 0 (got {value})")]
    Argument { name: &'static str, value: f64 },
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
    #[error("cannot write {path}: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error(transparent)]
    Figures(#[from] figures::FiguresError),
}

/// A finished run.
#[derive(Debug)]
pub struct Outcome {
    /// The sliding surface that ran.
    pub surface: Surface,
    pub rows: Vec<TraceRow>,
    pub metrics: Metrics,
}

/// The contents of `metrics.json`: the run's metrics and the surface that produced them.
#[derive(Serialize)]
struct MetricsFile<'a> {
    surface: Surface,
    #[serde(flatten)]
    metrics: &'a Metrics,
}

impl OfflineRun {
    /// Simulates the run in memory.
    pub fn simulate(&self) -> Outcome {
        let reference = self.case.reference(self.profile.as_ref());
        let (rows, metrics) = match self.timing {
            None => sim::simulate(&self.config, reference, self.disturbance, self.duration_s),
            Some((model, rule)) => {
                let cfg = &self.config;
                let run = OfflineSim::new(
                    control::Model::new(cfg.robot),
                    control::Controller::from_config(cfg),
                    reference,
                    self.disturbance,
                    cfg.limits.tilt_rad,
                )
                .with_timing(model, rule);
                sim::run_to_end(run, self.duration_s)
            }
        };
        Outcome {
            surface: self.config.gains.surface,
            rows,
            metrics,
        }
    }
}

/// Reads a CSV velocity profile (`t,v,omega`).
pub fn load_profile(path: &Path) -> Result<VelocityTable, OfflineError> {
    let text = std::fs::read_to_string(path).map_err(|source| OfflineError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    settings::parse_profile(&text).map_err(|source| OfflineError::Profile {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `trace.csv` and `metrics.json` into `dir` (created if missing).
pub fn write_outputs(outcome: &Outcome, dir: &Path) -> Result<(), OfflineError> {
    std::fs::create_dir_all(dir).map_err(|source| OfflineError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let trace = dir.join("trace.csv");
    let csv_err = |source| OfflineError::Csv {
        path: trace.clone(),
        source,
    };
    let file = File::create(&trace).map_err(|source| OfflineError::Io {
        path: trace.clone(),
        source,
    })?;
    let mut w = csv::Writer::from_writer(BufWriter::with_capacity(1 << 20, file));
    for row in &outcome.rows {
        w.serialize(row).map_err(csv_err)?;
    }
    w.flush().map_err(|source| OfflineError::Io {
        path: trace.clone(),
        source,
    })?;

    let metrics = dir.join("metrics.json");
    let file = MetricsFile {
        surface: outcome.surface,
        metrics: &outcome.metrics,
    };
    let text = serde_json::to_string_pretty(&file).map_err(|source| OfflineError::Json {
        path: metrics.clone(),
        source,
    })?;
    std::fs::write(&metrics, text + "\n").map_err(|source| OfflineError::Io {
        path: metrics.clone(),
        source,
    })?;
    Ok(())
}
