//! `balanced-sim study`: the paper's controller and its baselines over a grid of stresses, in the
//! offline simulator. The design (docs/controller-study.md) is one factor at a time around the
//! nominal condition, plus "stressed" conditions combining several; every cell is one
//! independent run, spread over worker threads.

use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use control::baselines::{Lqr, LqrWeights, Pid, PidGains, RiccatiError};
use control::sim::{run_to_end, OfflineSim, SensorError, SensorNoise, Sensors};
use control::{ControlConfig, Controller, Disturbance, Gains, Metrics, Model, Surface};
use control::{RobotParams, TrackingLaw};
use control::{Switching, TraceRow};
use serde::Serialize;
use thiserror::Error;

use crate::offline::Case;
use figures::{self, Bar, BarSeries, FiguresError};

/// Why a study could not complete.
#[derive(Debug, Error)]
pub enum StudyError {
    #[error("unknown {kind} `{name}`; expected one of {expected}")]
    UnknownName {
        kind: &'static str,
        name: String,
        expected: String,
    },
    #[error("{controller}: {source}")]
    Design {
        controller: &'static str,
        #[source]
        source: RiccatiError,
    },
    #[error(transparent)]
    Sensors(#[from] SensorError),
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
    #[error(transparent)]
    Figures(#[from] FiguresError),
    #[error("the selection has no cells (LQR and PID have no switching function, so `sat` conditions skip them)")]
    Empty,
    #[error("a study worker panicked")]
    Panicked,
}

/// A controller under study: how to build it from the configuration and the controller's model
/// (which the mismatch conditions scale away from the plant's).
pub struct ControllerSpec {
    /// Name on the command line and in study.csv.
    pub name: &'static str,
    /// Name in tables and figures.
    pub label: &'static str,
    /// Whether `switching` (sign/sat) means anything to it.
    pub uses_switching: bool,
    build: BuildFn,
}

/// Builds a controller from the configuration and the controller's model.
type BuildFn = fn(&ControlConfig, Model) -> Result<Box<dyn TrackingLaw + Send>, RiccatiError>;

/// The sliding-mode controller on `surface`, with or without the observer, whatever surface the
/// configuration names.
fn smc(
    cfg: &ControlConfig,
    model: Model,
    surface: Surface,
    observer: bool,
) -> Box<dyn TrackingLaw + Send> {
    let gains = Gains {
        surface,
        ..cfg.gains
    };
    Box::new(Controller::new(model, gains, cfg.limits, cfg.period()).with_observer(observer))
}

/// The compared controllers, in table order. Another variant is one more entry.
pub const CONTROLLERS: &[ControllerSpec] = &[
    ControllerSpec {
        name: "smc-ndo",
        label: "paper SMC+NDO",
        uses_switching: true,
        build: |cfg, model| Ok(smc(cfg, model, Surface::Paper, true)),
    },
    ControllerSpec {
        name: "smc-ndo-comp",
        label: "compensated SMC+NDO",
        uses_switching: true,
        build: |cfg, model| Ok(smc(cfg, model, Surface::Compensated, true)),
    },
    ControllerSpec {
        name: "smc",
        label: "SMC alone",
        uses_switching: true,
        build: |cfg, model| Ok(smc(cfg, model, Surface::Paper, false)),
    },
    ControllerSpec {
        name: "lqr",
        label: "LQR",
        uses_switching: false,
        build: |cfg, model| {
            let w = LqrWeights::default();
            Ok(Box::new(Lqr::new(
                &model,
                cfg.gains,
                cfg.limits,
                cfg.period(),
                &w,
            )?))
        },
    },
    ControllerSpec {
        name: "pid",
        label: "PID cascade",
        uses_switching: false,
        build: |cfg, _| {
            let pid = PidGains::default();
            Ok(Box::new(Pid::new(cfg.gains, pid, cfg.limits, cfg.period())))
        },
    },
];

/// One operating condition: the factors of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Condition {
    /// Name on the command line and in study.csv.
    pub name: &'static str,
    /// The paper's disturbance times this.
    pub disturbance_scale: f64,
    /// Mp and L of the controller's model over the plant's (1 = exact).
    pub mp_scale: f64,
    pub l_scale: f64,
    /// Sensor noise of [`SensorNoise::TYPICAL`].
    pub noise: bool,
    /// Periods of measurement latency.
    pub latency: usize,
    pub switching: Switching,
}

/// The paper's §IV: its disturbance, an exact model, perfect sensors, no latency, `sign`.
pub const NOMINAL: Condition = Condition {
    name: "nominal",
    disturbance_scale: 1.0,
    mp_scale: 1.0,
    l_scale: 1.0,
    noise: false,
    latency: 0,
    switching: Switching::Sign,
};

/// A payload on top that the controller does not know about (it believes the robot 20 % lighter
/// and its centre of gravity 20 % lower than they are), a consumer IMU's noise and one period of
/// latency, under the paper's disturbance.
pub const STRESSED: Condition = Condition {
    name: "stressed",
    mp_scale: 0.8,
    l_scale: 0.8,
    noise: true,
    latency: 1,
    ..NOMINAL
};

/// The conditions, in table order: one factor at a time around [`NOMINAL`], then the combined
/// stresses.
pub const CONDITIONS: &[Condition] = &[
    NOMINAL,
    Condition {
        name: "dist-x0",
        disturbance_scale: 0.0,
        ..NOMINAL
    },
    Condition {
        name: "dist-x3",
        disturbance_scale: 3.0,
        ..NOMINAL
    },
    Condition {
        name: "mp+20",
        mp_scale: 1.2,
        ..NOMINAL
    },
    Condition {
        name: "mp-20",
        mp_scale: 0.8,
        ..NOMINAL
    },
    Condition {
        name: "l+20",
        l_scale: 1.2,
        ..NOMINAL
    },
    Condition {
        name: "l-20",
        l_scale: 0.8,
        ..NOMINAL
    },
    Condition {
        name: "noise",
        noise: true,
        ..NOMINAL
    },
    Condition {
        name: "latency-1",
        latency: 1,
        ..NOMINAL
    },
    Condition {
        name: "latency-2",
        latency: 2,
        ..NOMINAL
    },
    Condition {
        name: "sat",
        switching: Switching::Sat,
        ..NOMINAL
    },
    STRESSED,
    Condition {
        name: "stressed-sat",
        switching: Switching::Sat,
        ..STRESSED
    },
    // Every factor of the grid at its harshest.
    Condition {
        name: "worst",
        disturbance_scale: 3.0,
        latency: 2,
        ..STRESSED
    },
];

/// Looks names up in a table, refusing unknown ones with the list of known ones.
fn select<T>(
    kind: &'static str,
    all: &'static [T],
    name: impl Fn(&T) -> &'static str,
    wanted: &[String],
) -> Result<Vec<&'static T>, StudyError> {
    if wanted.is_empty() {
        return Ok(all.iter().collect());
    }
    wanted
        .iter()
        .map(|w| {
            all.iter()
                .find(|x| name(x) == w)
                .ok_or_else(|| StudyError::UnknownName {
                    kind,
                    name: w.clone(),
                    expected: all.iter().map(&name).collect::<Vec<_>>().join(", "),
                })
        })
        .collect()
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Study {
    pub config: ControlConfig,
    pub duration_s: f64,
    pub cases: Vec<Case>,
    pub conditions: Vec<&'static Condition>,
    pub controllers: Vec<&'static ControllerSpec>,
    pub jobs: usize,
}

impl std::fmt::Debug for ControllerSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

impl Study {
    /// A study of the named conditions and controllers (all when empty).
    pub fn new(
        config: ControlConfig,
        duration_s: f64,
        cases: Vec<Case>,
        conditions: &[String],
        controllers: &[String],
        jobs: usize,
    ) -> Result<Self, StudyError> {
        let study = Self {
            config,
            duration_s,
            cases: if cases.is_empty() {
                vec![Case::Line, Case::Circle]
            } else {
                cases
            },
            conditions: select("condition", CONDITIONS, |c| c.name, conditions)?,
            controllers: select("controller", CONTROLLERS, |c| c.name, controllers)?,
            jobs: jobs.max(1),
        };
        if study.cells().is_empty() {
            return Err(StudyError::Empty);
        }
        Ok(study)
    }

    /// The cells, in table order; a controller is not run under a switching function it does
    /// not have (its cell would repeat the `sign` one).
    pub fn cells(&self) -> Vec<Cell> {
        let mut cells = Vec::new();
        for &case in &self.cases {
            for &condition in &self.conditions {
                for &controller in &self.controllers {
                    if condition.switching != Switching::Sign && !controller.uses_switching {
                        continue;
                    }
                    cells.push(Cell {
                        case,
                        condition,
                        controller,
                    });
                }
            }
        }
        cells
    }

    /// Runs every cell on `jobs` threads; results come back in cell order.
    pub fn run(&self) -> Result<Vec<CellResult>, StudyError> {
        let cells = self.cells();
        let next = AtomicUsize::new(0);
        let results: Mutex<Vec<Option<Result<CellResult, StudyError>>>> =
            Mutex::new((0..cells.len()).map(|_| None).collect());
        let ok = std::thread::scope(|scope| {
            let workers: Vec<_> = (0..self.jobs.min(cells.len()))
                .map(|_| {
                    scope.spawn(|| loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(cell) = cells.get(i) else { break };
                        let result = cell.run(&self.config, self.duration_s);
                        if let Ok(mut all) = results.lock() {
                            all[i] = Some(result);
                        }
                    })
                })
                .collect();
            workers.into_iter().all(|w| w.join().is_ok())
        });
        if !ok {
            return Err(StudyError::Panicked);
        }
        results
            .into_inner()
            .map_err(|_| StudyError::Panicked)?
            .into_iter()
            .map(|r| r.unwrap_or(Err(StudyError::Panicked)))
            .collect()
    }
}

/// One run of the grid.
#[derive(Debug, Clone, Copy)]
pub struct Cell {
    pub case: Case,
    pub condition: &'static Condition,
    pub controller: &'static ControllerSpec,
}

/// Every how many periods a kept trace keeps a row (the figures draw at most 4000 points).
const TRACE_STRIDE: usize = 4;

/// A finished cell.
#[derive(Debug, Clone)]
pub struct CellResult {
    pub cell: Cell,
    pub metrics: Metrics,
    /// Every [`TRACE_STRIDE`]th row, for the conditions whose traces are plotted.
    pub trace: Vec<TraceRow>,
}

impl Cell {
    fn run(&self, base: &ControlConfig, duration_s: f64) -> Result<CellResult, StudyError> {
        let c = self.condition;
        let mut cfg = base.clone();
        cfg.gains.switching = c.switching;
        let believed = RobotParams {
            mp: cfg.robot.mp * c.mp_scale,
            l: cfg.robot.l * c.l_scale,
            ..cfg.robot
        };
        let law = (self.controller.build)(&cfg, Model::new(believed)).map_err(|source| {
            StudyError::Design {
                controller: self.controller.name,
                source,
            }
        })?;
        let noise = c.noise.then_some(SensorNoise::TYPICAL);
        let sim = OfflineSim::new(
            Model::new(cfg.robot),
            law,
            self.case.reference(None),
            Disturbance::Paper {
                scale: c.disturbance_scale,
            },
            cfg.limits.tilt_rad,
        )
        .with_sensors(Sensors::new(noise, c.latency)?);
        let (rows, metrics) = run_to_end(sim, duration_s);
        let trace = if plotted(c) {
            rows.iter().step_by(TRACE_STRIDE).copied().collect()
        } else {
            Vec::new()
        };
        Ok(CellResult {
            cell: *self,
            metrics,
            trace,
        })
    }
}

/// Conditions whose traces are drawn.
fn plotted(c: &Condition) -> bool {
    c.name == NOMINAL.name || c.name == STRESSED.name
}

/// One line of study.csv.
#[derive(Debug, Serialize)]
struct CsvRow {
    case: &'static str,
    condition: &'static str,
    controller: &'static str,
    disturbance_scale: f64,
    mp_scale: f64,
    l_scale: f64,
    noise: bool,
    latency_periods: usize,
    switching: Switching,
    fell: bool,
    fell_at_s: Option<f64>,
    max_abs_theta: f64,
    x_e_rms_last10: f64,
    y_e_rms_last10: f64,
    delta_e_rms_last10: f64,
    tau_wheel_max: f64,
    chattering_index: f64,
}

/// Writes `study.csv`, `study.md` and, unless `figures` is false, the PNG figures into `dir`
/// (created if missing). Returns the written paths.
pub fn write_outputs(
    study: &Study,
    results: &[CellResult],
    dir: &Path,
    figures: bool,
) -> Result<Vec<PathBuf>, StudyError> {
    std::fs::create_dir_all(dir).map_err(|source| StudyError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let csv_path = dir.join("study.csv");
    write_csv(results, &csv_path)?;
    let md_path = dir.join("study.md");
    std::fs::write(&md_path, markdown(study, results)).map_err(|source| StudyError::Io {
        path: md_path.clone(),
        source,
    })?;
    let mut written = vec![csv_path, md_path];
    if figures {
        written.extend(write_figures(study, results, dir)?);
    }
    Ok(written)
}

fn write_csv(results: &[CellResult], path: &Path) -> Result<(), StudyError> {
    let csv_err = |source| StudyError::Csv {
        path: path.to_path_buf(),
        source,
    };
    let file = File::create(path).map_err(|source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut w = csv::Writer::from_writer(BufWriter::new(file));
    for r in results {
        let (c, m) = (r.cell.condition, &r.metrics);
        w.serialize(CsvRow {
            case: r.cell.case.name(),
            condition: c.name,
            controller: r.cell.controller.name,
            disturbance_scale: c.disturbance_scale,
            mp_scale: c.mp_scale,
            l_scale: c.l_scale,
            noise: c.noise,
            latency_periods: c.latency,
            switching: c.switching,
            fell: m.fell,
            fell_at_s: m.fell_at_s,
            max_abs_theta: m.max_abs_theta,
            x_e_rms_last10: m.x_e_rms_last10,
            y_e_rms_last10: m.y_e_rms_last10,
            delta_e_rms_last10: m.delta_e_rms_last10,
            tau_wheel_max: m.tau_wheel_max,
            chattering_index: m.chattering_index,
        })
        .map_err(csv_err)?;
    }
    w.flush().map_err(|source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A metric of the Markdown tables: column title, unit and accessor.
struct Column {
    title: &'static str,
    get: fn(&Metrics) -> f64,
    decimals: usize,
}

const COLUMNS: &[Column] = &[
    Column {
        title: "max \\|θ\\| (rad)",
        get: |m| m.max_abs_theta,
        decimals: 3,
    },
    Column {
        title: "x_e RMS (m)",
        get: |m| m.x_e_rms_last10,
        decimals: 4,
    },
    Column {
        title: "y_e RMS (m)",
        get: |m| m.y_e_rms_last10,
        decimals: 4,
    },
    Column {
        title: "δ_e RMS (rad)",
        get: |m| m.delta_e_rms_last10,
        decimals: 4,
    },
    Column {
        title: "peak \\|τ\\| (N·m)",
        get: |m| m.tau_wheel_max,
        decimals: 3,
    },
    Column {
        title: "chattering (N·m/period)",
        get: |m| m.chattering_index,
        decimals: 4,
    },
];

fn cell_text(m: &Metrics, column: &Column) -> String {
    match m.fell_at_s {
        Some(t) => format!("fell @ {t:.2} s"),
        None => format!("{:.*}", column.decimals, (column.get)(m)),
    }
}

fn describe(c: &Condition) -> String {
    let mut parts = Vec::new();
    if c.disturbance_scale != 1.0 {
        parts.push(format!("disturbance ×{}", c.disturbance_scale));
    }
    for (name, scale) in [("Mp", c.mp_scale), ("L", c.l_scale)] {
        if scale != 1.0 {
            parts.push(format!(
                "controller's {name} {:+.0} %",
                (scale - 1.0) * 100.0
            ));
        }
    }
    if c.noise {
        parts.push("sensor noise".to_string());
    }
    if c.latency > 0 {
        let unit = if c.latency == 1 { "period" } else { "periods" };
        parts.push(format!("measurement latency {} {unit}", c.latency));
    }
    if c.switching != Switching::Sign {
        parts.push(format!("`{:?}` switching", c.switching).to_lowercase());
    }
    if parts.is_empty() {
        "the paper's §IV".to_string()
    } else {
        parts.join(", ")
    }
}

/// study.md: a headline table per case (nominal and stressed, every metric), then one table per
/// metric and case with conditions as rows and controllers as columns.
fn markdown(study: &Study, results: &[CellResult]) -> String {
    let find = |case: Case, cond: &str, ctrl: &str| {
        results.iter().find(|r| {
            r.cell.case == case && r.cell.condition.name == cond && r.cell.controller.name == ctrl
        })
    };
    let mut md = String::new();
    let _ = writeln!(
        md,
        "{} s per run at {} Hz; RMS over the last 10 s; \"fell @ t\" where |θ| passed {} rad.\n",
        study.duration_s, study.config.rate_hz, study.config.limits.tilt_rad
    );
    let _ = writeln!(md, "Conditions:\n");
    for c in &study.conditions {
        let _ = writeln!(md, "- `{}`: {}", c.name, describe(c));
    }
    md.push('\n');
    for &case in &study.cases {
        let headline: Vec<&Condition> = study
            .conditions
            .iter()
            .copied()
            .filter(|c| plotted(c))
            .collect();
        if !headline.is_empty() {
            let _ = writeln!(md, "### Case {} — headline\n", case.name());
            let _ = write!(md, "| controller | condition |");
            for col in COLUMNS {
                let _ = write!(md, " {} |", col.title);
            }
            let _ = write!(md, "\n|---|---|");
            md.push_str(&"---:|".repeat(COLUMNS.len()));
            md.push('\n');
            for cond in &headline {
                for ctrl in &study.controllers {
                    let Some(r) = find(case, cond.name, ctrl.name) else {
                        continue;
                    };
                    let _ = write!(md, "| {} | {} |", ctrl.label, cond.name);
                    for col in COLUMNS {
                        let _ = write!(md, " {} |", cell_text(&r.metrics, col));
                    }
                    md.push('\n');
                }
            }
            md.push('\n');
        }
        for col in COLUMNS {
            let _ = writeln!(md, "### Case {} — {}\n", case.name(), col.title);
            let _ = write!(md, "| condition |");
            for ctrl in &study.controllers {
                let _ = write!(md, " {} |", ctrl.label);
            }
            let _ = write!(md, "\n|---|");
            md.push_str(&"---:|".repeat(study.controllers.len()));
            md.push('\n');
            for cond in &study.conditions {
                let _ = write!(md, "| {} |", cond.name);
                for ctrl in &study.controllers {
                    let text = find(case, cond.name, ctrl.name)
                        .map_or_else(|| "—".to_string(), |r| cell_text(&r.metrics, col));
                    let _ = write!(md, " {text} |");
                }
                md.push('\n');
            }
            md.push('\n');
        }
    }
    md
}

fn write_figures(
    study: &Study,
    results: &[CellResult],
    dir: &Path,
) -> Result<Vec<PathBuf>, StudyError> {
    let mut written = Vec::new();
    let groups: Vec<&'static str> = study.conditions.iter().map(|c| c.name).collect();
    for &case in &study.cases {
        let file = match case {
            Case::Line => "xe_rms_line.png",
            Case::Circle => "xe_rms_circle.png",
        };
        let series: Vec<BarSeries> = study
            .controllers
            .iter()
            .map(|ctrl| BarSeries {
                label: ctrl.label,
                bars: study
                    .conditions
                    .iter()
                    .map(|cond| {
                        results
                            .iter()
                            .find(|r| {
                                r.cell.case == case
                                    && r.cell.condition.name == cond.name
                                    && r.cell.controller.name == ctrl.name
                            })
                            .map_or(Bar::Absent, |r| match r.metrics.fell {
                                true => Bar::Fell,
                                false => Bar::Value(r.metrics.x_e_rms_last10),
                            })
                    })
                    .collect(),
            })
            .collect();
        let heading = format!("case {}: xₑ RMS over the last 10 s (× = fell)", case.name());
        written.push(figures::write_bar_chart(
            &dir.join(file),
            file,
            &heading,
            "xₑ RMS [m]",
            &groups,
            &series,
        )?);

        for cond in study.conditions.iter().filter(|c| plotted(c)) {
            let file = match (case, cond.name == NOMINAL.name) {
                (Case::Line, true) => "traces_line_nominal.png",
                (Case::Line, false) => "traces_line_stressed.png",
                (Case::Circle, true) => "traces_circle_nominal.png",
                (Case::Circle, false) => "traces_circle_stressed.png",
            };
            let runs: Vec<(&'static str, &[TraceRow])> = results
                .iter()
                .filter(|r| r.cell.case == case && r.cell.condition.name == cond.name)
                .map(|r| (r.cell.controller.label, r.trace.as_slice()))
                .collect();
            if runs.is_empty() {
                continue;
            }
            let heading = format!(
                "case {}, {}: pitch and along-track error",
                case.name(),
                cond.name
            );
            written.push(figures::write_overlay(
                &dir.join(file),
                file,
                &heading,
                &[("pitch θ [rad]", |r| r.theta), ("xₑ [m]", |r| r.x_e)],
                &runs,
            )?);
        }
    }
    Ok(written)
}
