//! The figures of one run, like the paper's Figs. 1–8 (the table in the crate docs).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::draw::{
    decimate, draw_path, draw_time_panels, encode_png, ensure_font, path_points, rasterise,
    time_range, write_in_parallel, Panel, Series, FOURTH, REFERENCE, ROBOT, THIRD,
};
use crate::{FiguresError, TraceRow};

/// Renders the figures of a run into `dir`, which must exist, and returns the written paths in
/// the order of the table in the module docs. `title` (e.g. the case name) heads every figure.
///
/// Series longer than [`MAX_POINTS`](crate::MAX_POINTS) are decimated keeping each bucket's minimum and maximum,
/// so chattering keeps its envelope. Non-finite samples are skipped.
pub fn write_figures(
    rows: &[TraceRow],
    dir: &Path,
    title: &str,
) -> Result<Vec<PathBuf>, FiguresError> {
    if rows.is_empty() {
        return Err(FiguresError::Empty);
    }
    ensure_font()?;

    let jobs: [(&'static str, Figure); 5] = [
        ("path.png", Figure::Path),
        ("pitch_yaw.png", Figure::PitchYaw),
        ("pose_errors.png", Figure::PoseErrors),
        ("disturbance_errors.png", Figure::DisturbanceErrors),
        ("torques.png", Figure::Torques),
    ];

    write_in_parallel(dir, &jobs, |figure, file| render(figure, file, rows, title))
}

#[derive(Debug, Clone, Copy)]
enum Figure {
    Path,
    PitchYaw,
    PoseErrors,
    DisturbanceErrors,
    Torques,
}

/// Renders one figure to PNG bytes.
fn render(
    figure: Figure,
    file: &'static str,
    rows: &[TraceRow],
    title: &str,
) -> Result<Vec<u8>, FiguresError> {
    let draw_err = |e: DrawingAreaErrorKind<_>| FiguresError::Draw {
        file,
        message: e.to_string(),
    };
    let rgb = rasterise(file, |root| {
        let series = |label, color, y: fn(&TraceRow) -> f64| Series {
            label,
            color,
            points: decimate(rows, y),
        };
        match figure {
            Figure::Path => {
                let robot = path_points(rows, |r| (r.x_world, r.y_world));
                let reference = path_points(rows, |r| (r.x_ref, r.y_ref));
                let heading = format!("{title}: path in the plane");
                draw_path(root, &heading, &robot, &reference).map_err(draw_err)?;
            }
            Figure::PitchYaw => {
                let panels = [
                    Panel {
                        y_desc: "pitch θ [rad]",
                        series: vec![series("θ", ROBOT, |r| r.theta)],
                    },
                    Panel {
                        y_desc: "yaw δ [rad]",
                        series: vec![
                            // The reference first, so the robot's line is drawn over it.
                            series("δ_ref", REFERENCE, |r| r.delta_ref),
                            series("δ", ROBOT, |r| r.delta),
                        ],
                    },
                ];
                let heading = format!("{title}: pitch and yaw angles");
                draw_time_panels(root, &heading, time_range(rows), &panels).map_err(draw_err)?;
            }
            Figure::PoseErrors => {
                let panels = [
                    Panel {
                        y_desc: "xₑ [m]",
                        series: vec![series("xₑ", ROBOT, |r| r.x_e)],
                    },
                    Panel {
                        y_desc: "yₑ [m]",
                        series: vec![series("yₑ", ROBOT, |r| r.y_e)],
                    },
                    Panel {
                        y_desc: "δₑ [rad]",
                        series: vec![series("δₑ", ROBOT, |r| r.delta_e)],
                    },
                ];
                let heading = format!("{title}: pose errors");
                draw_time_panels(root, &heading, time_range(rows), &panels).map_err(draw_err)?;
            }
            Figure::DisturbanceErrors => {
                let panels = [
                    Panel {
                        y_desc: "d₁ − d₁,est [m/s²]",
                        series: vec![series("d₁", ROBOT, |r| r.d1 - r.d1_hat)],
                    },
                    Panel {
                        y_desc: "d₂ − d₂,est [rad/s²]",
                        series: vec![series("d₂", ROBOT, |r| r.d2 - r.d2_hat)],
                    },
                    Panel {
                        y_desc: "d₃ − d₃,est [rad/s²]",
                        series: vec![series("d₃", ROBOT, |r| r.d3 - r.d3_hat)],
                    },
                ];
                let heading = format!("{title}: disturbance estimate errors");
                draw_time_panels(root, &heading, time_range(rows), &panels).map_err(draw_err)?;
            }
            Figure::Torques => {
                let panels = [
                    Panel {
                        y_desc: "wheel torque [N·m]",
                        series: vec![
                            series("τ_right", ROBOT, |r| r.tau_right),
                            series("τ_left", REFERENCE, |r| r.tau_left),
                        ],
                    },
                    Panel {
                        y_desc: "pitch / yaw torque [N·m]",
                        series: vec![
                            series("Cθ", THIRD, |r| r.c_theta),
                            series("Cδ", FOURTH, |r| r.c_delta),
                        ],
                    },
                ];
                let heading = format!("{title}: torques");
                draw_time_panels(root, &heading, time_range(rows), &panels).map_err(draw_err)?;
            }
        }
        Ok(())
    })?;
    encode_png(file, &rgb)
}
