//! `balanced-sim study`: the paper's controller and its baselines over a grid of stresses, in the
//! offline simulator. The design (docs/controller-study.md) is one factor at a time around the
//! nominal condition, plus "stressed" conditions combining several; every cell is one
//! independent run, spread over worker threads.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use control::TrackingLaw;
use control::{
    ControlConfig, Controller, Gains, Model, ObserverKind, RobotParams, Surface, Switching,
};
use sim::baselines::{Lqr, LqrWeights, Pid, PidGains, RiccatiError};
use sim::{
    run_to_end, Disturbance, Metrics, OfflineSim, SensorError, SensorNoise, Sensors, StepRule,
    TimingPreset, TraceRow,
};
use thiserror::Error;

use crate::offline::Case;
use figures::FiguresError;

mod output;

pub use output::write_outputs;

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
/// configuration names; `kind` picks the observer (None: the configuration's, or the surface's
/// default).
fn smc(
    cfg: &ControlConfig,
    model: Model,
    surface: Surface,
    observer: bool,
    kind: Option<ObserverKind>,
) -> Box<dyn TrackingLaw + Send> {
    let gains = Gains {
        surface,
        observer: kind.or(cfg.gains.observer),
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
        build: |cfg, model| Ok(smc(cfg, model, Surface::Paper, true, None)),
    },
    ControllerSpec {
        name: "smc-comp",
        label: "compensated SMC+GPI",
        uses_switching: true,
        build: |cfg, model| Ok(smc(cfg, model, Surface::Compensated, true, None)),
    },
    ControllerSpec {
        name: "smc-comp-ndo",
        label: "compensated SMC+NDO",
        uses_switching: true,
        build: |cfg, model| {
            Ok(smc(
                cfg,
                model,
                Surface::Compensated,
                true,
                Some(ObserverKind::Ndo),
            ))
        },
    },
    ControllerSpec {
        name: "smc",
        label: "SMC alone",
        uses_switching: true,
        build: |cfg, model| Ok(smc(cfg, model, Surface::Paper, false, None)),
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
    /// The computer's timing (`Quiet`: lock-step); each law integrates the measured step.
    pub timing: TimingPreset,
}

/// The seed of the timed conditions' latency draws: one fixed draw, the same for every
/// controller, so that a column compares controllers under the same faults.
const TIMING_SEED: u64 = 1;

/// The paper's §IV: its disturbance, an exact model, perfect sensors, no latency, `sign`.
pub const NOMINAL: Condition = Condition {
    name: "nominal",
    disturbance_scale: 1.0,
    mp_scale: 1.0,
    l_scale: 1.0,
    noise: false,
    latency: 0,
    switching: Switching::Sign,
    timing: TimingPreset::Quiet,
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
    Condition {
        name: "loaded",
        timing: TimingPreset::Loaded,
        ..NOMINAL
    },
    Condition {
        name: "vm",
        timing: TimingPreset::Vm,
        ..NOMINAL
    },
    STRESSED,
    Condition {
        name: "stressed-vm",
        timing: TimingPreset::Vm,
        ..STRESSED
    },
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
    /// Every `TRACE_STRIDE`th row, for the conditions whose traces are plotted.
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
        let mut sim = OfflineSim::new(
            Model::new(cfg.robot),
            law,
            self.case.reference(None),
            Disturbance::Paper {
                scale: c.disturbance_scale,
            },
            cfg.limits.tilt_rad,
        )
        .with_sensors(Sensors::new(noise, c.latency)?);
        if let Some(model) = c.timing.model(cfg.period(), TIMING_SEED) {
            sim = sim.with_timing(model, StepRule::Measured);
        }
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
