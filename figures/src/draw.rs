//! The drawing primitives every figure is made of: the embedded font, the bitmap and its PNG
//! encodings, decimation of long series, axis ranges and tick labels, stacked time panels (with
//! shaded spans of time) and the planar path.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::{FiguresError, HealthRow, TraceRow, HEIGHT, MAX_POINTS, WIDTH};

/// The family every text style here asks for; also plotters' default for mesh labels.
pub(crate) const FONT_FAMILY: &str = "sans-serif";
pub(crate) static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

pub(crate) const TITLE_SIZE: u32 = 28;
pub(crate) const DESC_SIZE: u32 = 20;
pub(crate) const LABEL_SIZE: u32 = 16;
pub(crate) const X_TICKS: usize = 12;
pub(crate) const Y_TICKS: usize = 6;
/// Time series are drawn 1 px wide: plotters joins wider polylines with mitres, which spike far
/// beyond the data where a chattering signal zigzags.
pub(crate) const LINE_WIDTH: u32 = 1;

pub(crate) const ROBOT: RGBColor = RGBColor(0x1f, 0x4e, 0xb4);
pub(crate) const REFERENCE: RGBColor = RGBColor(0xd6, 0x27, 0x28);
pub(crate) const THIRD: RGBColor = RGBColor(0x2c, 0xa0, 0x2c);
pub(crate) const FOURTH: RGBColor = RGBColor(0xff, 0x7f, 0x0e);

/// Registers the embedded font once per process.
pub(crate) fn ensure_font() -> Result<(), FiguresError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok {
        Ok(())
    } else {
        Err(FiguresError::Font)
    }
}

/// One line in a panel.
pub(crate) struct Series {
    pub(crate) label: &'static str,
    pub(crate) color: RGBColor,
    pub(crate) points: Vec<(f64, f64)>,
}

/// One stacked time plot.
pub(crate) struct Panel {
    pub(crate) y_desc: &'static str,
    pub(crate) series: Vec<Series>,
}

/// A span of time shaded behind a panel's lines (a health level reached), named in the legend
/// by its label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Band {
    pub(crate) t0: f64,
    pub(crate) t1: f64,
    pub(crate) label: &'static str,
    pub(crate) color: RGBColor,
}

/// How strongly a [`Band`] tints the background: the lines over it stay legible.
const BAND_ALPHA: f64 = 0.22;

/// Draws with `draw` on a [`WIDTH`]×[`HEIGHT`] bitmap and returns its RGB pixels.
pub(crate) fn rasterise(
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

/// Renders each `(file, figure)` of `jobs` on its own thread (figures are independent and
/// dominated by rasterising and PNG encoding) and writes it into `dir`; the paths in the
/// order of `jobs`.
pub(crate) fn write_in_parallel<F: Copy + Send + Sync>(
    dir: &Path,
    jobs: &[(&'static str, F)],
    render: impl Fn(F, &'static str) -> Result<Vec<u8>, FiguresError> + Sync,
) -> Result<Vec<PathBuf>, FiguresError> {
    let render = &render;
    let results: Vec<Result<PathBuf, FiguresError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|&(file, figure)| {
                let handle = scope.spawn(move || write_png(&dir.join(file), render(figure, file)?));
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

/// Writes PNG bytes to `path`.
pub(crate) fn write_png(path: &Path, png: Vec<u8>) -> Result<PathBuf, FiguresError> {
    std::fs::write(path, png).map_err(|source| FiguresError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(path.to_path_buf())
}

/// Encodes an RGB buffer of [`WIDTH`]×[`HEIGHT`] pixels, quickly.
pub(crate) fn encode_png(file: &'static str, rgb: &[u8]) -> Result<Vec<u8>, FiguresError> {
    // Plots are mostly flat colour: fast deflate compresses them nearly as well as the default
    // level at a fraction of the time.
    encode_png_with(file, rgb, png::Compression::Fast, png::FilterType::Sub)
}

/// Encodes an RGB buffer of [`WIDTH`]×[`HEIGHT`] pixels about three times smaller than
/// [`encode_png`], for figures that are committed with the documentation.
pub(crate) fn encode_png_small(file: &'static str, rgb: &[u8]) -> Result<Vec<u8>, FiguresError> {
    encode_png_with(file, rgb, png::Compression::Best, png::FilterType::Paeth)
}

pub(crate) fn encode_png_with(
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

/// A row of a time series: a trace row, a health row.
pub(crate) trait Timed {
    /// Seconds on the figure's time axis.
    fn t(&self) -> f64;
}

impl Timed for TraceRow {
    fn t(&self) -> f64 {
        self.t
    }
}

impl Timed for HealthRow {
    fn t(&self) -> f64 {
        self.t
    }
}

/// First and last time of the rows, widened if they are a single instant.
pub(crate) fn time_range<R: Timed>(rows: &[R]) -> (f64, f64) {
    let t0 = rows.first().map_or(0.0, Timed::t);
    let t1 = rows.last().map_or(1.0, Timed::t);
    if t0.is_finite() && t1.is_finite() && t1 > t0 {
        (t0, t1)
    } else {
        (t0, t0 + 1.0)
    }
}

/// `(t, y)` of a column, at most [`MAX_POINTS`] points, keeping each bucket's minimum and maximum
/// in time order so a chattering signal keeps its envelope.
pub(crate) fn decimate<R: Timed>(rows: &[R], y: impl Fn(&R) -> f64) -> Vec<(f64, f64)> {
    if rows.len() <= MAX_POINTS {
        return rows
            .iter()
            .map(|r| (r.t(), y(r)))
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
            if !v.is_finite() || !r.t().is_finite() {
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
            out.push((chunk[first].t(), y(&chunk[first])));
            if second != first {
                out.push((chunk[second].t(), y(&chunk[second])));
            }
        }
    }
    out
}

/// A planar path, subsampled evenly to at most [`MAX_POINTS`] points, always keeping the last.
pub(crate) fn path_points(
    rows: &[TraceRow],
    xy: impl Fn(&TraceRow) -> (f64, f64),
) -> Vec<(f64, f64)> {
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
pub(crate) fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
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
pub(crate) fn tick_formatter(lo: f64, hi: f64, ticks: usize) -> impl Fn(&f64) -> String {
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
pub(crate) fn legend_corner(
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

pub(crate) type DrawResult<DB> =
    Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Stacked time plots sharing the time axis, time label on the bottom one only.
pub(crate) fn draw_time_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    heading: &str,
    range: (f64, f64),
    panels: &[Panel],
) -> DrawResult<DB> {
    let none: &[Band] = &[];
    draw_banded_time_panels(root, heading, range, panels.iter().map(|p| (p, none)))
}

/// [`draw_time_panels`] with spans shaded behind each panel's lines, each label named once in
/// the top panel's legend.
pub(crate) fn draw_banded_time_panels<'a, DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    heading: &str,
    (t0, t1): (f64, f64),
    panels: impl ExactSizeIterator<Item = (&'a Panel, &'a [Band])>,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(heading, (FONT_FAMILY, TITLE_SIZE))?;
    let areas = body.split_evenly((panels.len(), 1));
    let last = panels.len().saturating_sub(1);
    for (i, (area, (panel, bands))) in areas.iter().zip(panels).enumerate() {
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
        // Under the lines, clipped to the plot; each label named once, in the top panel.
        let mut named: Vec<&str> = Vec::new();
        for band in bands.iter() {
            let (a, b) = (band.t0.max(t0), band.t1.min(t1));
            if !(a.is_finite() && b.is_finite()) || b <= a {
                continue;
            }
            let fill = band.color.mix(BAND_ALPHA).filled();
            let drawn =
                chart.draw_series(std::iter::once(Rectangle::new([(a, y0), (b, y1)], fill)))?;
            if i == 0 && !named.contains(&band.label) {
                named.push(band.label);
                drawn
                    .label(band.label)
                    .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 24, y + 6)], fill));
            }
        }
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
        if panel.series.len() > 1 || !named.is_empty() {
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
pub(crate) fn draw_path<DB: DrawingBackend>(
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
