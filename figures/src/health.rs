//! The figures of the robot's health (the table in the crate docs): the battery, the drives'
//! temperatures and derating, and each wheel's torque command against the drive's estimate,
//! with the time spent at each health level shaded.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::draw::{
    decimate, draw_banded_time_panels, encode_png, ensure_font, rasterise, time_range,
    write_in_parallel, Band, Panel, Series, FOURTH, REFERENCE, ROBOT, THIRD,
};
use crate::{FiguresError, HealthRow};

/// The files [`write_health_figures`] writes, in order.
pub const HEALTH_FIGURES: [&str; 3] = [
    "health_battery.png",
    "health_thermal.png",
    "health_torque.png",
];

/// Shades of the levels past `Ok`: warning, tracking stopped, controlled stop.
const WARN: RGBColor = RGBColor(0xf2, 0xc2, 0x00);
const LIMP: RGBColor = RGBColor(0xf5, 0x80, 0x00);
const STOP: RGBColor = RGBColor(0xd0, 0x10, 0x10);

/// Renders the health figures into `dir`, which must exist, and returns the written paths in
/// the order of [`HEALTH_FIGURES`]. `title` heads every figure. Each figure shades the spans
/// at `Warn`, `Limp` and `Stop` of the level that governs it: the battery's, the
/// temperatures', and the overall level behind the torques. NaN values (telemetry not yet
/// received) are left out.
pub fn write_health_figures(
    rows: &[HealthRow],
    dir: &Path,
    title: &str,
) -> Result<Vec<PathBuf>, FiguresError> {
    if rows.is_empty() {
        return Err(FiguresError::Empty);
    }
    ensure_font()?;
    let jobs = [Figure::Battery, Figure::Thermal, Figure::Torque];
    let jobs: Vec<(&'static str, Figure)> = HEALTH_FIGURES.iter().copied().zip(jobs).collect();
    write_in_parallel(dir, &jobs, |figure, file| render(figure, file, rows, title))
}

#[derive(Debug, Clone, Copy)]
enum Figure {
    Battery,
    Thermal,
    Torque,
}

/// The spans in which `level` is past `Ok`: each from the sample that reached the level to the
/// one that left it (or the last sample). Codes without a level are not shaded.
fn level_bands(rows: &[HealthRow], level: fn(&HealthRow) -> u8) -> Vec<Band> {
    let shade = |code: u8| match code {
        1 => Some(("Warn", WARN)),
        2 => Some(("Limp", LIMP)),
        3 => Some(("Stop", STOP)),
        _ => None,
    };
    let mut bands = Vec::new();
    let mut open: Option<(u8, f64)> = None;
    for r in rows {
        let code = level(r);
        match open {
            Some((c, _)) if c == code => continue,
            Some((c, t0)) => {
                if let Some((label, color)) = shade(c) {
                    bands.push(Band {
                        t0,
                        t1: r.t,
                        label,
                        color,
                    });
                }
            }
            None => {}
        }
        open = Some((code, r.t));
    }
    if let (Some((c, t0)), Some(last)) = (open, rows.last()) {
        if let Some((label, color)) = shade(c) {
            bands.push(Band {
                t0,
                t1: last.t,
                label,
                color,
            });
        }
    }
    bands
}

/// Renders one figure to PNG bytes.
fn render(
    figure: Figure,
    file: &'static str,
    rows: &[HealthRow],
    title: &str,
) -> Result<Vec<u8>, FiguresError> {
    let draw_err = |e: DrawingAreaErrorKind<_>| FiguresError::Draw {
        file,
        message: e.to_string(),
    };
    let series = |label, color, y: &dyn Fn(&HealthRow) -> f64| Series {
        label,
        color,
        points: decimate(rows, y),
    };
    let (heading, panels, bands) = match figure {
        Figure::Battery => (
            format!("{title}: battery (shaded: battery level)"),
            vec![
                Panel {
                    y_desc: "battery voltage [V]",
                    series: vec![series("voltage", ROBOT, &|r| r.battery_v)],
                },
                Panel {
                    y_desc: "battery current [A]",
                    series: vec![series("current", THIRD, &|r| r.battery_current_a)],
                },
                Panel {
                    y_desc: "state of charge [%]",
                    series: vec![series("SoC", FOURTH, &|r| r.soc_pct)],
                },
            ],
            level_bands(rows, |r| r.battery_level),
        ),
        Figure::Thermal => {
            let wheel = |y_desc, i: usize| Panel {
                y_desc,
                series: vec![
                    series("FET", REFERENCE, &move |r| r.fet_temp_c[i]),
                    series("motor", ROBOT, &move |r| r.motor_temp_c[i]),
                ],
            };
            (
                format!("{title}: drive temperatures and derating (shaded: thermal level)"),
                vec![
                    wheel("right temperature [°C]", 0),
                    wheel("left temperature [°C]", 1),
                    Panel {
                        y_desc: "torque limit (derate) [%]",
                        series: vec![
                            series("right", ROBOT, &|r| r.derate_pct[0]),
                            series("left", REFERENCE, &|r| r.derate_pct[1]),
                        ],
                    },
                ],
                level_bands(rows, |r| r.thermal_level),
            )
        }
        Figure::Torque => {
            let wheel = |y_desc, i: usize| Panel {
                y_desc,
                series: vec![
                    // The command first, so the drive's estimate is drawn over it.
                    series("command", REFERENCE, &move |r| r.torque_command_nm[i]),
                    series("estimate", ROBOT, &move |r| r.torque_estimate_nm[i]),
                ],
            };
            (
                format!("{title}: torque command and drive estimate, motor side (shaded: level)"),
                vec![
                    wheel("right torque [N·m]", 0),
                    wheel("left torque [N·m]", 1),
                ],
                level_bands(rows, |r| r.level),
            )
        }
    };
    let rgb = rasterise(file, |root| {
        let per_panel = panels.iter().map(|p| (p, bands.as_slice()));
        draw_banded_time_panels(root, &heading, time_range(rows), per_panel).map_err(draw_err)
    })?;
    encode_png(file, &rgb)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, level: u8) -> HealthRow {
        HealthRow {
            t,
            level,
            ..HealthRow::default()
        }
    }

    #[test]
    fn bands_span_each_level_past_ok_from_reaching_it_to_leaving_it() {
        let rows = [
            row(0.0, 0),
            row(1.0, 1),
            row(2.0, 1),
            row(3.0, 2),
            row(4.0, 0),
            row(5.0, 7),
            row(6.0, 3),
            row(7.0, 3),
        ];
        let bands: Vec<(f64, f64, &str)> = level_bands(&rows, |r| r.level)
            .iter()
            .map(|b| (b.t0, b.t1, b.label))
            .collect();
        assert_eq!(
            bands,
            [(1.0, 3.0, "Warn"), (3.0, 4.0, "Limp"), (6.0, 7.0, "Stop")]
        );
        assert!(level_bands(&rows[..1], |r| r.level).is_empty());
        assert!(level_bands(&[], |r| r.level).is_empty());
    }
}
