//! `balanced-sim study` as a user runs it, on a tiny grid: files, their shape, and the comparisons
//! the study exists to make.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const HEADER: &str = "case,condition,controller,disturbance_scale,mp_scale,l_scale,noise,latency_periods,switching,fell,fell_at_s,max_abs_theta,x_e_rms_last10,y_e_rms_last10,delta_e_rms_last10,tau_wheel_max,chattering_index";

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-study-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn study(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balanced-sim"))
        .arg("study")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("balanced-sim runs")
}

/// Rows of study.csv as (name fields, numeric fields by header name).
fn rows(dir: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("study.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(HEADER));
    let names: Vec<&str> = HEADER.split(',').collect();
    lines
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            assert_eq!(fields.len(), names.len(), "{l}");
            names
                .iter()
                .zip(fields)
                .map(|(n, f)| (n.to_string(), f.to_string()))
                .collect()
        })
        .collect()
}

fn num(row: &std::collections::HashMap<String, String>, key: &str) -> f64 {
    let v: f64 = row[key]
        .parse()
        .unwrap_or_else(|_| panic!("{key} = {}", row[key]));
    assert!(v.is_finite(), "{key} = {v}");
    v
}

const TINY: &[&str] = &[
    "--cases",
    "circle",
    "--conditions",
    "dist-x3",
    "--controllers",
    "smc-ndo,smc,smc-comp",
];

#[test]
fn a_tiny_study_writes_its_table_and_figure_and_the_observer_and_surface_show() {
    let dir = out_dir("tiny");
    let out = study(TINY, &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = rows(&dir);
    let cells: Vec<(&str, &str, &str)> = rows
        .iter()
        .map(|r| {
            (
                r["case"].as_str(),
                r["condition"].as_str(),
                r["controller"].as_str(),
            )
        })
        .collect();
    assert_eq!(
        cells,
        [
            ("circle", "dist-x3", "smc-ndo"),
            ("circle", "dist-x3", "smc"),
            ("circle", "dist-x3", "smc-comp"),
        ]
    );
    for r in &rows {
        assert_eq!(r["fell"], "false");
        assert_eq!(r["disturbance_scale"], "3.0");
        assert_eq!(r["switching"], "sign");
        for key in [
            "max_abs_theta",
            "x_e_rms_last10",
            "y_e_rms_last10",
            "delta_e_rms_last10",
            "tau_wheel_max",
            "chattering_index",
        ] {
            assert!(num(r, key) > 0.0, "{key}");
        }
    }
    // At three times the paper's disturbance d1 + λ3·d2 outgrows the switching gain k2 = 1:
    // without D̂ the lateral error grows. Were the observer flag lost in the wiring, the two
    // rows would be identical.
    let (with, without, compensated) = (&rows[0], &rows[1], &rows[2]);
    assert!(
        num(without, "y_e_rms_last10") > 1.05 * num(with, "y_e_rms_last10"),
        "y_e RMS {} without the observer, {} with",
        without["y_e_rms_last10"],
        with["y_e_rms_last10"]
    );

    // The compensated surface slides to the lean that holds the commanded speed against D̂, so
    // the along-track residual of the paper's surface goes; were the surface lost in the
    // wiring, the first and third rows would be identical.
    assert!(
        num(compensated, "x_e_rms_last10") < 0.5 * num(with, "x_e_rms_last10"),
        "x_e RMS {} compensated, {} paper",
        compensated["x_e_rms_last10"],
        with["x_e_rms_last10"]
    );

    let md = std::fs::read_to_string(dir.join("study.md")).unwrap();
    assert!(md.contains("### Case circle — x_e RMS (m)"), "{md}");
    assert!(
        md.contains("| condition | paper SMC+NDO | SMC alone | compensated SMC+GPI |"),
        "{md}"
    );
    let x_e_table = md.split("### Case circle — x_e RMS (m)").nth(1).unwrap();
    let line = x_e_table
        .lines()
        .find(|l| l.starts_with("| dist-x3 |"))
        .unwrap();
    let expected = format!(
        "| dist-x3 | {:.4} | {:.4} | {:.4} |",
        num(with, "x_e_rms_last10"),
        num(without, "x_e_rms_last10"),
        num(compensated, "x_e_rms_last10")
    );
    assert_eq!(line, expected);

    let png = std::fs::read(dir.join("xe_rms_circle.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    // Traces are drawn for the nominal and stressed conditions only.
    assert!(!dir.join("traces_circle_nominal.png").exists());
}

#[test]
fn results_do_not_depend_on_the_number_of_threads() {
    let (one, two) = (out_dir("jobs1"), out_dir("jobs2"));
    for (dir, jobs) in [(&one, "1"), (&two, "2")] {
        let mut args = TINY.to_vec();
        args.extend(["--jobs", jobs, "--no-figures", "--duration", "15"]);
        let out = study(&args, dir);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let read = |d: &Path| std::fs::read_to_string(d.join("study.csv")).unwrap();
    assert_eq!(read(&one), read(&two));
    assert!(!one.join("xe_rms_circle.png").exists(), "--no-figures");
}

#[test]
fn unknown_names_and_empty_selections_exit_2_with_a_reason() {
    let dir = out_dir("bad");
    for (args, needles) in [
        (
            vec!["--controllers", "smc-ndo,mpc"],
            vec![
                "unknown controller `mpc`",
                "smc-ndo, smc-comp, smc-comp-ndo, smc, lqr, pid",
            ],
        ),
        (
            vec!["--conditions", "windy"],
            vec!["unknown condition `windy`", "nominal"],
        ),
        (
            vec!["--conditions", "sat", "--controllers", "lqr,pid"],
            vec!["no cells"],
        ),
        (vec!["--duration", "0"], vec!["--duration"]),
        (vec!["--jobs", "0"], vec!["--jobs"]),
    ] {
        let out = study(&args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        for needle in needles {
            assert!(stderr.contains(needle), "{args:?}: {stderr}");
        }
    }
    assert!(!dir.join("study.csv").exists());
}
