//! PNG figures of a run, like the paper's Figs. 1–8.
//!
//! [`write_figures`] renders five 1200×800 images from a trace:
//!
//! | file | contents | paper |
//! |------|----------|-------|
//! | `path.png` | robot path (X, Y) against the reference path, equal axis scaling | Fig. 1/5 |
//! | `pitch_yaw.png` | θ(t); δ(t) with δ_ref(t) | Fig. 2/6 |
//! | `pose_errors.png` | xₑ, yₑ, δₑ over time | Fig. 3/7 |
//! | `disturbance_errors.png` | dᵢ − d̂ᵢ, i = 1..3, over time | Fig. 4/8 |
//! | `torques.png` | τ_right, τ_left; Cθ, Cδ over time | — |
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/DejaVuSans.ttf`, license in
//! `assets/DejaVuSans-LICENSE.txt`), so rendering needs no system fonts, fontconfig or
//! freetype.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};
use sim::TraceRow;

/// Width of every figure, pixels.
pub const WIDTH: u32 = 1200;
/// Height of every figure, pixels.
pub const HEIGHT: u32 = 800;
/// Most points drawn per series; longer series are decimated to this.
pub const MAX_POINTS: usize = 4000;

/// The family every text style here asks for; also plotters' default for mesh labels.
const FONT_FAMILY: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

const TITLE_SIZE: u32 = 28;
const DESC_SIZE: u32 = 20;
const LABEL_SIZE: u32 = 16;
const X_TICKS: usize = 12;
const Y_TICKS: usize = 6;
/// Time series are drawn 1 px wide: plotters joins wider polylines with mitres, which spike far
/// beyond the data where a chattering signal zigzags.
const LINE_WIDTH: u32 = 1;

const ROBOT: RGBColor = RGBColor(0x1f, 0x4e, 0xb4);
const REFERENCE: RGBColor = RGBColor(0xd6, 0x27, 0x28);
const THIRD: RGBColor = RGBColor(0x2c, 0xa0, 0x2c);
const FOURTH: RGBColor = RGBColor(0xff, 0x7f, 0x0e);

/// Why figures could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    /// The trace has no rows.
    #[error("no trace rows to plot")]
    Empty,
    /// The embedded font was rejected by the font backend.
    #[error("the embedded font could not be loaded")]
    Font,
    /// Drawing into the in-memory bitmap failed.
    #[error("drawing {file}: {message}")]
    Draw {
        /// File name of the figure being drawn.
        file: &'static str,
        /// The drawing backend's description of the failure.
        message: String,
    },
    /// PNG encoding failed.
    #[error("encoding {file}: {message}")]
    Encode {
        /// File name of the figure being encoded.
        file: &'static str,
        /// The encoder's description of the failure.
        message: String,
    },
    /// Writing the file failed (missing or unwritable directory, full disk, …).
    #[error("writing {path}: {source}")]
    Io {
        /// The file that could not be written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A rendering thread panicked.
    #[error("rendering {file} panicked")]
    Panicked {
        /// File name of the figure being rendered.
        file: &'static str,
    },
}

/// Renders the figures of a run into `dir`, which must exist, and returns the written paths in
/// the order of the table in the module docs. `title` (e.g. the case name) heads every figure.
///
/// Series longer than [`MAX_POINTS`] are decimated keeping each bucket's minimum and maximum,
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

    // Each figure is independent and dominated by rasterising and PNG encoding, so they are
    // rendered in parallel.
    let results: Vec<Result<PathBuf, FiguresError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|&(file, figure)| {
                let handle = scope
                    .spawn(move || write_png(&dir.join(file), render(figure, file, rows, title)?));
                (file, handle)
            })
            .collect();
        handles
            .into_iter()
            .map(|(file, handle)| {
                handle
                    .join()
                    .unwrap_or(Err(FiguresError::Panicked { file }))
            })
            .collect()
    });
    results.into_iter().collect()
}

/// Registers the embedded font once per process.
fn ensure_font() -> Result<(), FiguresError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok {
        Ok(())
    } else {
        Err(FiguresError::Font)
    }
}

#[derive(Debug, Clone, Copy)]
enum Figure {
    Path,
    PitchYaw,
    PoseErrors,
    DisturbanceErrors,
    Torques,
}

/// One line in a panel.
struct Series {
    label: &'static str,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

/// One stacked time plot.
struct Panel {
    y_desc: &'static str,
    series: Vec<Series>,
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

/// Draws with `draw` on a [`WIDTH`]×[`HEIGHT`] bitmap and returns its RGB pixels.
fn rasterise(
    file: &'static str,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), FiguresError>,
) -> Result<Vec<u8>, FiguresError> {
    let mut rgb = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| FiguresError::Draw {
            file,
            message: e.to_string(),
        })?;
    }
    Ok(rgb)
}

/// Writes PNG bytes to `path`.
fn write_png(path: &Path, png: Vec<u8>) -> Result<PathBuf, FiguresError> {
    std::fs::write(path, png).map_err(|source| FiguresError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(path.to_path_buf())
}

/// Encodes an RGB buffer of [`WIDTH`]×[`HEIGHT`] pixels, quickly.
fn encode_png(file: &'static str, rgb: &[u8]) -> Result<Vec<u8>, FiguresError> {
    // Plots are mostly flat colour: fast deflate compresses them nearly as well as the default
    // level at a fraction of the time.
    encode_png_with(file, rgb, png::Compression::Fast, png::FilterType::Sub)
}

/// Encodes an RGB buffer of [`WIDTH`]×[`HEIGHT`] pixels about three times smaller than
/// [`encode_png`], for figures that are committed with the documentation.
fn encode_png_small(file: &'static str, rgb: &[u8]) -> Result<Vec<u8>, FiguresError> {
    encode_png_with(file, rgb, png::Compression::Best, png::FilterType::Paeth)
}

fn encode_png_with(
    file: &'static str,
    rgb: &[u8],
    compression: png::Compression,
    filter: png::FilterType,
) -> Result<Vec<u8>, FiguresError> {
    let encode_err = |e: png::EncodingError| FiguresError::Encode {
        file,
        message: e.to_string(),
    };
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let mut encoder = png::Encoder::new(&mut out, WIDTH, HEIGHT);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(compression);
    encoder.set_filter(filter);
    let mut writer = encoder.write_header().map_err(encode_err)?;
    writer.write_image_data(rgb).map_err(encode_err)?;
    writer.finish().map_err(encode_err)?;
    Ok(out)
}

/// First and last time of the trace, widened if the trace is a single instant.
fn time_range(rows: &[TraceRow]) -> (f64, f64) {
    let t0 = rows.first().map_or(0.0, |r| r.t);
    let t1 = rows.last().map_or(1.0, |r| r.t);
    if t0.is_finite() && t1.is_finite() && t1 > t0 {
        (t0, t1)
    } else {
        (t0, t0 + 1.0)
    }
}

/// `(t, y)` of a column, at most [`MAX_POINTS`] points, keeping each bucket's minimum and maximum
/// in time order so a chattering signal keeps its envelope.
fn decimate(rows: &[TraceRow], y: impl Fn(&TraceRow) -> f64) -> Vec<(f64, f64)> {
    if rows.len() <= MAX_POINTS {
        return rows
            .iter()
            .map(|r| (r.t, y(r)))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
    }
    let bucket = rows.len().div_ceil(MAX_POINTS / 2);
    let mut out = Vec::with_capacity(MAX_POINTS);
    for chunk in rows.chunks(bucket) {
        let mut lo: Option<(usize, f64)> = None;
        let mut hi: Option<(usize, f64)> = None;
        for (i, r) in chunk.iter().enumerate() {
            let v = y(r);
            if !v.is_finite() || !r.t.is_finite() {
                continue;
            }
            if lo.is_none_or(|(_, l)| v < l) {
                lo = Some((i, v));
            }
            if hi.is_none_or(|(_, h)| v > h) {
                hi = Some((i, v));
            }
        }
        if let (Some((il, _)), Some((ih, _))) = (lo, hi) {
            let (first, second) = if il <= ih { (il, ih) } else { (ih, il) };
            out.push((chunk[first].t, y(&chunk[first])));
            if second != first {
                out.push((chunk[second].t, y(&chunk[second])));
            }
        }
    }
    out
}

/// A planar path, subsampled evenly to at most [`MAX_POINTS`] points, always keeping the last.
fn path_points(rows: &[TraceRow], xy: impl Fn(&TraceRow) -> (f64, f64)) -> Vec<(f64, f64)> {
    let stride = rows.len().div_ceil(MAX_POINTS).max(1);
    let last = rows.len() - 1;
    rows.iter()
        .enumerate()
        .filter(|(i, _)| i % stride == 0 || *i == last)
        .map(|(_, r)| xy(r))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect()
}

/// Smallest and largest finite value, padded by 5 %; a flat or empty series gets a usable range.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-12 * lo.abs().max(hi.abs()).max(1.0) {
        0.05 * span
    } else {
        (0.1 * hi.abs()).max(1e-3)
    };
    (lo - pad, hi + pad)
}

/// Tick labels with as many decimals as the spacing of about `ticks` ticks over `lo..hi` needs,
/// so one axis has one format, and without a "-0" from rounding.
fn tick_formatter(lo: f64, hi: f64, ticks: usize) -> impl Fn(&f64) -> String {
    let step = (hi - lo).abs() / ticks.max(1) as f64;
    let decimals = if step.is_finite() && step > 0.0 {
        (-step.log10().floor()).clamp(0.0, 9.0) as usize
    } else {
        0
    };
    let zero = 1e-6 * step;
    move |v: &f64| {
        let v = if v.abs() <= zero { 0.0 } else { *v };
        format!("{v:.decimals$}")
    }
}

/// The plot corner, upper right preferred, whose legend-sized box covers the fewest points.
fn legend_corner(
    points: impl Iterator<Item = (f64, f64)>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> SeriesLabelPosition {
    let (wx, wy) = (0.2 * (x1 - x0), 0.3 * (y1 - y0));
    // Upper right, upper left, lower right, lower left.
    let mut counts = [0usize; 4];
    for (x, y) in points {
        let (left, right) = (x < x0 + wx, x > x1 - wx);
        let (low, high) = (y < y0 + wy, y > y1 - wy);
        counts[0] += usize::from(high && right);
        counts[1] += usize::from(high && left);
        counts[2] += usize::from(low && right);
        counts[3] += usize::from(low && left);
    }
    let corners = [
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::LowerRight,
        SeriesLabelPosition::LowerLeft,
    ];
    let best = (0..4).min_by_key(|&i| counts[i]).unwrap_or(0);
    corners[best].clone()
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Stacked time plots sharing the time axis, time label on the bottom one only.
fn draw_time_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    heading: &str,
    (t0, t1): (f64, f64),
    panels: &[Panel],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(heading, (FONT_FAMILY, TITLE_SIZE))?;
    let areas = body.split_evenly((panels.len(), 1));
    let last = panels.len().saturating_sub(1);
    for (i, (area, panel)) in areas.iter().zip(panels).enumerate() {
        let (y0, y1) = padded_range(
            panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1)),
        );
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .margin_right(24)
            .x_label_area_size(if i == last { 50 } else { 28 })
            .y_label_area_size(100)
            .build_cartesian_2d(t0..t1, y0..y1)?;
        let x_fmt = tick_formatter(t0, t1, X_TICKS);
        let y_fmt = tick_formatter(y0, y1, Y_TICKS);
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.y_desc)
            .label_style((FONT_FAMILY, LABEL_SIZE))
            .axis_desc_style((FONT_FAMILY, DESC_SIZE))
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.12))
            .x_labels(X_TICKS)
            .y_labels(Y_TICKS)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt);
        if i == last {
            mesh.x_desc("t [s]");
        }
        mesh.draw()?;
        for (k, s) in panel.series.iter().enumerate() {
            let color = s.color;
            // Later series are translucent so a series drawn over another does not hide it.
            let alpha = if k == 0 { 1.0 } else { 0.7 };
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    color.mix(alpha).stroke_width(LINE_WIDTH),
                ))?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
                });
        }
        if panel.series.len() > 1 {
            let corner = legend_corner(
                panel.series.iter().flat_map(|s| s.points.iter().copied()),
                (t0, t1),
                (y0, y1),
            );
            chart
                .configure_series_labels()
                .position(corner)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .label_font((FONT_FAMILY, LABEL_SIZE))
                .draw()?;
        }
    }
    Ok(())
}

/// Robot path against the reference path with one metre the same length on both axes.
fn draw_path<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    heading: &str,
    robot: &[(f64, f64)],
    reference: &[(f64, f64)],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(heading, (FONT_FAMILY, TITLE_SIZE))?;
    let all = || robot.iter().chain(reference);
    let (x0, x1) = padded_range(all().map(|p| p.0));
    let (y0, y1) = padded_range(all().map(|p| p.1));

    let builder = || {
        let mut b = ChartBuilder::on(&body);
        b.margin(16)
            .margin_right(32)
            .x_label_area_size(50)
            .y_label_area_size(90);
        b
    };
    // The plot area's pixel size is only known once the label areas are laid out; a first
    // build measures it, then the shorter range is widened to equalise metres per pixel.
    let (pw, ph) = builder()
        .build_cartesian_2d(x0..x1, y0..y1)?
        .plotting_area()
        .dim_in_pixel();
    let (pw, ph) = (f64::from(pw.max(1)), f64::from(ph.max(1)));
    let per_px = ((x1 - x0) / pw).max((y1 - y0) / ph);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (hx, hy) = (0.5 * per_px * pw, 0.5 * per_px * ph);

    let (xr, yr) = ((cx - hx, cx + hx), (cy - hy, cy + hy));
    let mut chart = builder().build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
    let x_fmt = tick_formatter(xr.0, xr.1, X_TICKS);
    let y_fmt = tick_formatter(yr.0, yr.1, Y_TICKS * 2);
    chart
        .configure_mesh()
        .x_labels(X_TICKS)
        .y_labels(Y_TICKS * 2)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc("X [m]")
        .y_desc("Y [m]")
        .label_style((FONT_FAMILY, LABEL_SIZE))
        .axis_desc_style((FONT_FAMILY, DESC_SIZE))
        .light_line_style(WHITE)
        .bold_line_style(BLACK.mix(0.12))
        .draw()?;

    chart
        .draw_series(DashedLineSeries::new(
            reference.iter().copied(),
            10,
            6,
            REFERENCE.stroke_width(2),
        ))?
        .label("reference")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], REFERENCE.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            robot.iter().copied(),
            ROBOT.stroke_width(2),
        ))?
        .label("robot")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], ROBOT.stroke_width(2)));
    // Start points, since the paper's cases begin with an offset between robot and reference.
    let starts = [(robot.first(), ROBOT), (reference.first(), REFERENCE)];
    chart.draw_series(
        starts
            .iter()
            .filter_map(|&(p, c)| p.map(|&p| Circle::new(p, 5, c.filled()))),
    )?;

    let corner = legend_corner(robot.iter().chain(reference).copied(), xr, yr);
    chart
        .configure_series_labels()
        .position(corner)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FONT_FAMILY, LABEL_SIZE))
        .draw()?;
    Ok(())
}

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

#[cfg(test)]
mod tests {
    use super::*;

    const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    const FILES: [&str; 5] = [
        "path.png",
        "pitch_yaw.png",
        "pose_errors.png",
        "disturbance_errors.png",
        "torques.png",
    ];

    /// A fresh, empty directory under the system temp dir.
    fn temp_dir(tag: &str) -> PathBuf {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let dir = std::env::temp_dir().join(format!(
            "balanced-figures-{tag}-{}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).expect("create temp dir");
        dir
    }

    /// Cheap deterministic noise in [-1, 1).
    fn noise(i: usize) -> f64 {
        let mut x = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        x ^= x >> 31;
        x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
        x ^= x >> 29;
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// 40 s at 1 kHz of a circle like the paper's case 2, with chattering torques.
    fn circle_rows(n: usize) -> Vec<TraceRow> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 1e-3;
                let delta_ref = std::f64::consts::FRAC_PI_3 + 0.1 * t;
                let (r, decay) = (2.0, (-0.3 * t).exp());
                let x_ref = 0.5 + r * (delta_ref.sin() - std::f64::consts::FRAC_PI_3.sin());
                let y_ref = -0.2 - r * (delta_ref.cos() - std::f64::consts::FRAC_PI_3.cos());
                let x_e = 0.5 * decay + 0.1 * (0.8 * t).sin();
                let y_e = -0.2 * decay + 0.002 * noise(i);
                let delta_e = 1.0 * decay;
                let d1 = -0.2 * (0.6 * t).sin();
                let d2 = -0.5 * (0.8 * t).cos();
                let d3 = -0.3 * (0.5 * t).sin();
                let c_theta = 0.3 * decay * (2.0 * t).sin() + 0.05 * noise(i);
                let c_delta = 0.1 * decay + 0.02 * noise(i + n);
                TraceRow {
                    t,
                    x_world: x_ref - x_e + 0.003 * noise(i + 2 * n),
                    y_world: y_ref - y_e,
                    delta: delta_ref - delta_e,
                    x_ref,
                    y_ref,
                    delta_ref,
                    x_e,
                    y_e,
                    delta_e,
                    theta: 0.12 * decay * (3.0 * t).sin(),
                    c_theta,
                    c_delta,
                    tau_right: c_theta + c_delta,
                    tau_left: c_theta - c_delta,
                    d1,
                    d2,
                    d3,
                    d1_hat: d1 * (1.0 - (-2.0 * t).exp()),
                    d2_hat: d2 * (1.0 - (-t).exp()) + 0.05 * (0.8 * t).sin(),
                    d3_hat: d3 * (1.0 - (-3.0 * t).exp()),
                    ..TraceRow::default()
                }
            })
            .collect()
    }

    /// Width and height from the IHDR chunk, after checking the signature.
    fn png_size(bytes: &[u8]) -> (u32, u32) {
        assert!(bytes.len() > 33, "too short for a PNG");
        assert_eq!(bytes[..8], PNG_SIGNATURE, "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR", "first chunk is IHDR");
        let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
        (be(&bytes[16..20]), be(&bytes[20..24]))
    }

    /// Distinct RGB colours in a decoded PNG.
    fn colour_count(bytes: &[u8]) -> usize {
        let decoder = png::Decoder::new(bytes);
        let mut reader = decoder.read_info().expect("PNG header");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("PNG data");
        let mut colours: Vec<[u8; 3]> = buf[..info.buffer_size()]
            .chunks_exact(3)
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        colours.sort_unstable();
        colours.dedup();
        colours.len()
    }

    #[test]
    fn writes_five_legible_pngs() {
        let dir = temp_dir("ok");
        let rows = circle_rows(40_000);
        let paths = write_figures(&rows, &dir, "case 2 (circle)").expect("figures");
        let names: Vec<_> = paths
            .iter()
            .map(|p| p.file_name().and_then(|n| n.to_str()).unwrap_or(""))
            .collect();
        assert_eq!(names, FILES);

        let blank =
            encode_png("blank.png", &vec![255; (WIDTH * HEIGHT * 3) as usize]).expect("blank PNG");
        for path in &paths {
            assert_eq!(path.parent(), Some(dir.as_path()));
            let bytes = std::fs::read(path).expect("read figure");
            assert_eq!(png_size(&bytes), (WIDTH, HEIGHT), "{}", path.display());
            assert_ne!(bytes, blank, "{} is blank", path.display());
            // Lines, anti-aliased text and the grid give many shades; a blank or text-less
            // image would have only a handful.
            let colours = colour_count(&bytes);
            assert!(colours > 50, "{}: {colours} colours", path.display());
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn study_figures_render_with_fallen_and_absent_bars() {
        let dir = temp_dir("study");
        let series = [
            BarSeries {
                label: "a",
                bars: vec![Bar::Value(0.1), Bar::Fell, Bar::Value(0.3)],
            },
            BarSeries {
                label: "b",
                bars: vec![Bar::Value(0.05), Bar::Absent, Bar::Value(f64::NAN)],
            },
        ];
        let bars = write_bar_chart(
            &dir.join("bars.png"),
            "bars.png",
            "bars",
            "x [m]",
            &["one", "two", "three"],
            &series,
        )
        .expect("bar chart");
        let rows = circle_rows(8000);
        let overlay = write_overlay(
            &dir.join("overlay.png"),
            "overlay.png",
            "overlay",
            &[("θ [rad]", |r| r.theta), ("xₑ [m]", |r| r.x_e)],
            &[("a", &rows), ("b", &rows[..4000])],
        )
        .expect("overlay");
        for path in [bars, overlay] {
            let bytes = std::fs::read(&path).expect("read figure");
            assert_eq!(png_size(&bytes), (WIDTH, HEIGHT));
            assert!(colour_count(&bytes) > 50, "{}", path.display());
        }
        let err = write_overlay(&dir.join("x.png"), "x.png", "x", &[], &[("a", &[])]);
        assert!(matches!(err, Err(FiguresError::Empty)));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn missing_directory_is_an_error() {
        let dir = temp_dir("missing").join("does-not-exist");
        let err = write_figures(&circle_rows(100), &dir, "x").expect_err("must fail");
        assert!(matches!(err, FiguresError::Io { .. }), "{err}");
    }

    #[test]
    fn file_as_directory_is_an_error() {
        let dir = temp_dir("file");
        let file = dir.join("plain-file");
        std::fs::write(&file, b"x").expect("write");
        let err = write_figures(&circle_rows(100), &file, "x").expect_err("must fail");
        assert!(matches!(err, FiguresError::Io { .. }), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn empty_trace_is_an_error() {
        let dir = temp_dir("empty");
        let err = write_figures(&[], &dir, "x").expect_err("must fail");
        assert!(matches!(err, FiguresError::Empty));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn single_row_and_non_finite_values_render() {
        let dir = temp_dir("degenerate");
        let mut rows = circle_rows(1);
        rows[0].theta = f64::NAN;
        write_figures(&rows, &dir, "one row").expect("one row");
        let mut rows = circle_rows(5000);
        rows[10].x_e = f64::INFINITY;
        rows[20].x_world = f64::NAN;
        write_figures(&rows, &dir, "gaps").expect("with gaps");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn decimation_keeps_extremes_and_bound() {
        let mut rows = circle_rows(40_000);
        rows[12_345].tau_right = 9.0;
        rows[23_456].tau_right = -9.0;
        let pts = decimate(&rows, |r| r.tau_right);
        assert!(pts.len() <= MAX_POINTS, "{}", pts.len());
        assert!(pts.contains(&(rows[12_345].t, 9.0)));
        assert!(pts.contains(&(rows[23_456].t, -9.0)));
        assert!(pts.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        assert_eq!(decimate(&rows[..10], |r| r.t).len(), 10);

        let path = path_points(&rows, |r| (r.x_world, r.y_world));
        assert!(path.len() <= MAX_POINTS + 1);
        let last = rows[rows.len() - 1];
        assert_eq!(path.last(), Some(&(last.x_world, last.y_world)));
    }
}
