//! The two uses of a replay: the check that the recording's own configuration reproduces it
//! bit for bit ([`check`]), and the counterfactual of another configuration on the same
//! inputs ([`counterfactual`]).

use std::path::{Path, PathBuf};

use daemon::config::{DaemonConfig, LoadError};
use figures::FiguresError;
use monitor::mcap_out::McapOut;
use monitor::MonitorError;
use records::{trace_rows, ObserverRecord, StateRecord, TraceRow};
use serde::Serialize;
use thiserror::Error;

use crate::compare::{self, Difference};
use crate::engine::Replayer;
use crate::log::{Log, LogError};

/// Why a replay could not be run or written.
#[derive(Debug, Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("{path}: the recording holds no configuration (recorded by a daemon that did not publish it, or balanced-log attached after it ended): give one with --config")]
    NoConfig { path: PathBuf },
    #[error("the configuration {path}: {source}")]
    Config {
        path: PathBuf,
        #[source]
        source: LoadError,
    },
    #[error(transparent)]
    Write(#[from] MonitorError),
    #[error(transparent)]
    Figure(#[from] FiguresError),
}

/// The configuration to replay with: `config` when given, the recording's otherwise.
pub fn configuration(log: &Log, config: Option<&Path>) -> Result<DaemonConfig, ReplayError> {
    match config {
        Some(path) => DaemonConfig::load(path).map_err(|source| ReplayError::Config {
            path: path.to_path_buf(),
            source,
        }),
        None => {
            let sources = log.sources.as_ref().ok_or_else(|| ReplayError::NoConfig {
                path: log.path.clone(),
            })?;
            DaemonConfig::from_sources(sources).map_err(|source| ReplayError::Config {
                path: log.path.clone(),
                source,
            })
        }
    }
}

/// What a check found.
#[derive(Debug, Clone, Serialize)]
pub struct Checked {
    /// Periods replayed (up to and including the first that differs).
    pub periods: usize,
    /// Frames the replay produced, received and sent.
    pub frames: usize,
    pub first_difference: Option<Difference>,
    /// The configuration replayed.
    pub config_sha256: String,
}

/// Replays every period with `cfg` and stops at the first difference.
pub fn check(log: &Log, cfg: &DaemonConfig) -> Checked {
    let mut replayer = Replayer::new(cfg);
    let mut checked = Checked {
        periods: 0,
        frames: 0,
        first_difference: None,
        config_sha256: cfg.sources.sha256(),
    };
    for period in &log.periods {
        let out = replayer.step(period);
        checked.periods += 1;
        checked.frames += out.frames.len();
        if let Some(d) = compare::period(period, out) {
            checked.first_difference = Some(d);
            break;
        }
    }
    checked
}

/// What a counterfactual wrote and how far it is from the recording.
#[derive(Debug, Clone, Serialize)]
pub struct Counterfactual {
    pub periods: usize,
    /// Where the other controller first commanded something else.
    pub first_difference: Option<Difference>,
    /// Largest |τ replayed − τ recorded| over the periods both controlled, right and left
    /// wheel, N·m.
    pub max_torque_change_nm: [f64; 2],
    pub mcap: PathBuf,
    pub figure: Option<PathBuf>,
    pub config_sha256: String,
}

/// Where a counterfactual goes: its MCAP (zstd chunks at `zstd_level`, 0 for the default)
/// and, optionally, the comparison figure.
#[derive(Debug, Clone)]
pub struct Output<'a> {
    pub mcap: &'a Path,
    pub figure: Option<&'a Path>,
    pub zstd_level: u32,
}

/// Replays every period with `cfg`, writes what it produced to `out.mcap` (the recording's
/// channels, the configuration attached) and, with `out.figure`, the recorded and replayed
/// torques and applied inputs over time.
pub fn counterfactual(
    log: &Log,
    cfg: &DaemonConfig,
    out: &Output,
) -> Result<Counterfactual, ReplayError> {
    let figure = out.figure;
    let mut replayer = Replayer::new(cfg);
    let mut mcap = McapOut::create(out.mcap, &log.prefix, out.zstd_level, log.encoding)?;
    let start_ns = log.periods.first().map_or(0, |p| p.state.t_ns);
    mcap.attach_config(&cfg.sources.to_toml(), start_ns)?;
    let mut first_difference = None;
    let mut max_change = [0.0f64; 2];
    let (mut states, mut observers) = (Vec::new(), Vec::new());
    for period in &log.periods {
        let out = replayer.step(period);
        if first_difference.is_none() {
            first_difference = compare::period(period, out);
        }
        mcap.write_all(&out.frames)?;
        for s in &out.states {
            mcap.write(s)?;
            let both_control = s.mode == period.state.mode;
            if both_control {
                max_change[0] = max_change[0].max((s.tau_right - period.state.tau_right).abs());
                max_change[1] = max_change[1].max((s.tau_left - period.state.tau_left).abs());
            }
            states.push(StateRecord::from(s));
        }
        for o in &out.observers {
            mcap.write(o)?;
            observers.push(ObserverRecord::from(o));
        }
        for e in &out.events {
            mcap.write(e)?;
        }
    }
    let mcap = mcap.close()?;
    let figure = match figure {
        Some(path) => {
            let recorded: Vec<StateRecord> = log.periods.iter().map(|p| p.state.clone()).collect();
            let recorded_observers: Vec<ObserverRecord> = log
                .periods
                .iter()
                .filter_map(|p| p.observer.clone())
                .collect();
            let recorded_rows = trace_rows(&recorded, &recorded_observers, &[]);
            let replayed_rows = trace_rows(&states, &observers, &[]);
            Some(comparison_figure(path, &recorded_rows, &replayed_rows)?)
        }
        None => None,
    };
    Ok(Counterfactual {
        periods: log.periods.len(),
        first_difference,
        max_torque_change_nm: max_change,
        mcap,
        figure,
        config_sha256: cfg.sources.sha256(),
    })
}

fn comparison_figure(
    path: &Path,
    recorded: &[TraceRow],
    replayed: &[TraceRow],
) -> Result<PathBuf, FiguresError> {
    figures::write_overlay(
        path,
        "replay comparison",
        "Recorded vs replayed with another configuration (open loop: same measured inputs)",
        &[
            ("right wheel torque, N·m", |r| r.tau_right),
            ("left wheel torque, N·m", |r| r.tau_left),
            ("C_theta, N·m", |r| r.c_theta),
            ("C_delta, N·m", |r| r.c_delta),
            ("observer d2_hat, rad/s²", |r| r.d2_hat),
        ],
        &[("recorded", recorded), ("replayed", replayed)],
    )
}
