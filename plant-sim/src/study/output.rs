//! What a study writes: `study.csv` (one line per cell), `study.md` (the tables of
//! docs/controller-study.md) and the figures.

use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use control::Switching;
use serde::Serialize;
use sim::{Metrics, TraceRow};

use super::{plotted, CellResult, Condition, Study, StudyError, NOMINAL};
use crate::offline::Case;
use figures::{self, Bar, BarSeries};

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
    if c.timing != sim::TimingPreset::Quiet {
        parts.push(format!(
            "`{}` timing (late and missed periods, docs/compensated-surface.md §9)",
            c.timing.name()
        ));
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
