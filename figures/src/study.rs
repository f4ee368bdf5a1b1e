//! The figures of the controller study: grouped bar charts of a metric per controller, and
//! several runs' time plots overlaid.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::draw::{
    decimate, draw_time_panels, encode_png_small, ensure_font, rasterise, tick_formatter,
    write_png, DrawResult, Panel, Series, DESC_SIZE, FONT_FAMILY, FOURTH, LABEL_SIZE, REFERENCE,
    ROBOT, THIRD, TITLE_SIZE, Y_TICKS,
};
use crate::{FiguresError, TraceRow};

/// Colours of the compared runs in the study's figures, in the order the runs are given.
const PALETTE: [RGBColor; 6] = [
    ROBOT,
    REFERENCE,
    THIRD,
    FOURTH,
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
];

/// One bar of a grouped bar chart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bar {
    Value(f64),
    /// The run fell: drawn as a cross at the top of the chart.
    Fell,
    /// Not run (the factor does not apply to this controller).
    Absent,
}

/// One colour of a grouped bar chart: a bar per group.
pub struct BarSeries {
    pub label: &'static str,
    pub bars: Vec<Bar>,
}

/// Renders a grouped bar chart into `path`: one group per entry of `groups`, one bar per series
/// in each group.
pub fn write_bar_chart(
    path: &Path,
    file: &'static str,
    heading: &str,
    y_desc: &'static str,
    groups: &[&'static str],
    series: &[BarSeries],
) -> Result<PathBuf, FiguresError> {
    ensure_font()?;
    let draw_err = |e: DrawingAreaErrorKind<_>| FiguresError::Draw {
        file,
        message: e.to_string(),
    };
    let rgb = rasterise(file, |root| {
        draw_bars(root, heading, y_desc, groups, series).map_err(draw_err)
    })?;
    write_png(path, encode_png_small(file, &rgb)?)
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    heading: &str,
    y_desc: &'static str,
    groups: &[&'static str],
    series: &[BarSeries],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(heading, (FONT_FAMILY, TITLE_SIZE))?;
    let top = series
        .iter()
        .flat_map(|s| s.bars.iter())
        .filter_map(|b| match b {
            Bar::Value(v) if v.is_finite() => Some(*v),
            _ => None,
        })
        .fold(0.0, f64::max);
    // Head-room above the tallest bar for the legend and the crosses of fallen runs.
    let y1 = if top > 0.0 { 1.4 * top } else { 1.0 };
    let n = groups.len().max(1);
    let mut chart = ChartBuilder::on(&body)
        .margin(8)
        .margin_right(24)
        .x_label_area_size(40)
        .y_label_area_size(100)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..y1)?;
    let y_fmt = tick_formatter(0.0, y1, Y_TICKS);
    chart
        .configure_mesh()
        .y_desc(y_desc)
        .label_style((FONT_FAMILY, LABEL_SIZE))
        .axis_desc_style((FONT_FAMILY, DESC_SIZE))
        .light_line_style(WHITE)
        .bold_line_style(BLACK.mix(0.12))
        .disable_x_mesh()
        .x_labels(0)
        .y_labels(Y_TICKS)
        .y_label_formatter(&y_fmt)
        .draw()?;
    // Group names under their groups, placed in pixels: a numeric axis would put its ticks at
    // round numbers, not at the groups.
    let style = TextStyle::from((FONT_FAMILY, LABEL_SIZE - 2).into_font())
        .pos(Pos::new(HPos::Center, VPos::Top));
    for (g, name) in groups.iter().enumerate() {
        let (x, y) = chart.backend_coord(&(g as f64, 0.0));
        root.draw(&Text::new(*name, (x, y + 8), style.clone()))?;
    }
    let width = 0.8 / series.len().max(1) as f64;
    for (k, s) in series.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let left = |g: usize| g as f64 - 0.4 + k as f64 * width;
        chart
            .draw_series(s.bars.iter().enumerate().filter_map(|(g, b)| match *b {
                Bar::Value(v) if v.is_finite() => Some(Rectangle::new(
                    [(left(g), 0.0), (left(g) + 0.9 * width, v)],
                    color.filled(),
                )),
                _ => None,
            }))?
            .label(s.label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], color.filled()));
        chart.draw_series(s.bars.iter().enumerate().filter_map(|(g, b)| match b {
            Bar::Fell => Some(Cross::new(
                (left(g) + 0.45 * width, 0.96 * y1),
                8,
                color.stroke_width(3),
            )),
            _ => None,
        }))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FONT_FAMILY, LABEL_SIZE))
        .draw()?;
    Ok(())
}

/// A panel of [`write_overlay`]: its axis description and the column it plots.
pub type OverlayPanel = (&'static str, fn(&TraceRow) -> f64);

/// Renders stacked time plots of several runs overlaid, one colour per run, into `path`.
pub fn write_overlay(
    path: &Path,
    file: &'static str,
    heading: &str,
    panels: &[OverlayPanel],
    runs: &[(&'static str, &[TraceRow])],
) -> Result<PathBuf, FiguresError> {
    if runs.iter().all(|(_, rows)| rows.is_empty()) {
        return Err(FiguresError::Empty);
    }
    ensure_font()?;
    let draw_err = |e: DrawingAreaErrorKind<_>| FiguresError::Draw {
        file,
        message: e.to_string(),
    };
    let t1 = runs
        .iter()
        .filter_map(|(_, rows)| rows.last().map(|r| r.t))
        .fold(0.0, f64::max);
    let panels: Vec<Panel> = panels
        .iter()
        .map(|&(y_desc, column)| Panel {
            y_desc,
            series: runs
                .iter()
                .enumerate()
                .map(|(k, &(label, rows))| Series {
                    label,
                    color: PALETTE[k % PALETTE.len()],
                    points: decimate(rows, column),
                })
                .collect(),
        })
        .collect();
    let range = if t1 > 0.0 { (0.0, t1) } else { (0.0, 1.0) };
    let rgb = rasterise(file, |root| {
        draw_time_panels(root, heading, range, &panels).map_err(draw_err)
    })?;
    write_png(path, encode_png_small(file, &rgb)?)
}
