//! Rendering the figures of synthetic runs: sizes, legibility, errors, decimation.

use std::path::PathBuf;

use crate::draw::{decimate, encode_png, path_points};
use crate::*;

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

/// 20 minutes at 50 Hz of a battery running down and a right drive warming until derated, the
/// levels rising to Warn, Limp and Stop; the left drive's telemetry missing for the first second.
fn health_rows(n: usize) -> Vec<HealthRow> {
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.02;
            let f = i as f64 / n as f64;
            let level = (f * 4.0).floor().min(3.0) as u8;
            let hot = 40.0 + 60.0 * f;
            let derate = if hot > 80.0 {
                100.0 - 2.5 * (hot - 80.0)
            } else {
                100.0
            };
            let missing = t < 1.0;
            let left = |v: f64| if missing { f64::NAN } else { v };
            let command = 0.2 * (0.5 * t).sin() + 0.02 * noise(i);
            HealthRow {
                t,
                battery_v: 25.2 - 3.0 * f + 0.05 * noise(i + n),
                battery_current_a: 2.0 + 1.5 * noise(i + 2 * n).abs(),
                soc_pct: 100.0 * (1.0 - 0.8 * f),
                battery_level: level,
                thermal_level: level.saturating_sub(1),
                level,
                fet_temp_c: [hot, left(35.0)],
                motor_temp_c: [hot + 8.0, left(38.0)],
                derate_pct: [derate, 100.0],
                torque_command_nm: [command, -command],
                torque_estimate_nm: [0.9 * command, left(-0.95 * command)],
            }
        })
        .collect()
}

#[test]
fn writes_three_legible_health_pngs() {
    let dir = temp_dir("health");
    let paths = write_health_figures(&health_rows(60_000), &dir, "battery run").expect("figures");
    let names: Vec<_> = paths
        .iter()
        .map(|p| p.file_name().and_then(|n| n.to_str()).unwrap_or(""))
        .collect();
    assert_eq!(names, HEALTH_FIGURES);
    for path in &paths {
        let bytes = std::fs::read(path).expect("read figure");
        assert_eq!(png_size(&bytes), (WIDTH, HEIGHT), "{}", path.display());
        let colours = colour_count(&bytes);
        assert!(colours > 50, "{}: {colours} colours", path.display());
    }
    // One sample, and no rows at all.
    write_health_figures(&health_rows(1), &dir, "one").expect("one row");
    let err = write_health_figures(&[], &dir, "none").expect_err("must fail");
    assert!(matches!(err, FiguresError::Empty));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn health_levels_are_shaded() {
    // The same run twice, once at Ok throughout: the shading adds its tints.
    let dir = temp_dir("shade");
    let rows = health_rows(2000);
    let calm: Vec<HealthRow> = rows
        .iter()
        .map(|r| HealthRow {
            battery_level: 0,
            thermal_level: 0,
            level: 0,
            ..*r
        })
        .collect();
    let a = dir.join("a");
    let b = dir.join("b");
    std::fs::create_dir_all(&a).expect("dir");
    std::fs::create_dir_all(&b).expect("dir");
    write_health_figures(&rows, &a, "x").expect("shaded");
    write_health_figures(&calm, &b, "x").expect("calm");
    for file in HEALTH_FIGURES {
        let shaded = std::fs::read(a.join(file)).expect("read");
        let plain = std::fs::read(b.join(file)).expect("read");
        assert!(
            colour_count(&shaded) > colour_count(&plain) + 3,
            "{file}: no shading"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
