//! `balanced-sim offline` as a user runs it: files, header, metrics keys, exit codes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const HEADER: &str = "t,x_world,y_world,delta,x_ref,y_ref,delta_ref,x_e,y_e,delta_e,v,theta,theta_dot,omega,v_c,omega_c,c_theta,c_delta,tau_right,tau_left,d1,d2,d3,d1_hat,d2_hat,d3_hat";

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-offline-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn offline(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balanced-sim"))
        .arg("offline")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("balanced-sim runs")
}

fn metrics(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
}

#[test]
fn circle_writes_trace_metrics_and_figures() {
    let dir = out_dir("circle");
    let out = offline(&["--case", "circle", "--duration", "12"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    assert_eq!(lines.next(), Some(HEADER));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 12_000, "one row per 1 kHz period");
    assert!(rows[1].starts_with("0.001,"), "{}", rows[1]);
    assert_eq!(rows[5000].split(',').count(), 26);

    let m = metrics(&dir);
    for key in [
        "surface",
        "fell",
        "fell_at_s",
        "max_abs_theta",
        "x_e_rms_last10",
        "y_e_rms_last10",
        "delta_e_rms_last10",
        "x_e_final",
        "y_e_final",
        "delta_e_final",
        "d_err_max_last10",
        "c_theta_max",
        "c_delta_max",
        "chattering_index",
    ] {
        assert!(m.get(key).is_some(), "metrics.json lacks {key}: {m}");
    }
    assert_eq!(m["fell"], false);
    assert_eq!(m["surface"], "paper");
    assert!(m["fell_at_s"].is_null());
    assert_eq!(m["d_err_max_last10"].as_array().map(Vec::len), Some(3));
    let theta = m["max_abs_theta"].as_f64().unwrap();
    assert!(theta > 0.05 && theta < 0.2, "max |θ| {theta}");
    for png in [
        "path.png",
        "pitch_yaw.png",
        "pose_errors.png",
        "disturbance_errors.png",
    ] {
        let bytes = std::fs::read(dir.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is not a PNG");
    }
}

#[test]
fn rate_and_profile_are_honoured() {
    let dir = out_dir("profile");
    std::fs::create_dir_all(&dir).unwrap();
    let profile = dir.join("profile.csv");
    std::fs::write(&profile, "t,v,omega\n0,0,0\n5,0.3,0\n10,0.3,0.2\n").unwrap();
    let out = offline(
        &[
            "--case",
            "line",
            "--rate",
            "500",
            "--duration",
            "10",
            "--no-figures",
            "--profile",
        ],
        &dir,
    );
    // --profile needs its value; clap refuses the command line with exit code 2.
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(env!("CARGO_BIN_EXE_balanced-sim"))
        .args([
            "offline",
            "--case",
            "line",
            "--rate",
            "500",
            "--duration",
            "10",
            "--no-figures",
        ])
        .arg("--profile")
        .arg(&profile)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 1 + 5000, "500 Hz for 10 s");
    let last: Vec<f64> = trace
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    // Reference heading after ω ramps 0 → 0.2 over the last 5 s: ∫ = 0.5 rad.
    assert!((last[6] - 0.5).abs() < 0.01, "delta_ref = {}", last[6]);
    assert_eq!(metrics(&dir)["fell"], false);
}

#[test]
fn bad_input_exits_2_with_a_reason() {
    let dir = out_dir("bad");
    for (args, needle) in [
        (vec!["--case", "line", "--duration", "-1"], "--duration"),
        (vec!["--case", "line", "--rate", "nan"], "--rate"),
        (vec!["--case", "spiral"], "spiral"),
        (
            vec!["--case", "line", "--config", "/nonexistent.toml"],
            "/nonexistent.toml",
        ),
        (
            vec!["--case", "line", "--profile", "/nonexistent.csv"],
            "/nonexistent.csv",
        ),
        // The overrides go through the file's validation: the GPI observer's 10 rad/s does not
        // fit a 100 Hz Euler step.
        (
            vec![
                "--case",
                "line",
                "--surface",
                "compensated",
                "--rate",
                "100",
            ],
            "controller.gpi_bandwidth_rad_s must be at most 0.05 × rate_hz = 5 rad/s at 100 Hz",
        ),
    ] {
        let out = offline(&args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

#[test]
fn failing_gains_are_refused_unless_bypassed_and_then_fall() {
    let dir = out_dir("lambda3");
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config");
    let cfg = std::fs::read_to_string(root.join("paper.toml"))
        .unwrap()
        .replace("lambda3 = 0.85", "lambda3 = 0.1");
    std::fs::write(dir.join("c.toml"), cfg).unwrap();
    std::fs::copy(root.join("robot.toml"), dir.join("robot.toml")).unwrap();
    let config = dir.join("c.toml");
    let config = config.to_str().unwrap();
    let out = offline(
        &["--case", "line", "--config", config, "--no-figures"],
        &dir,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.lambda3"));
    let out = offline(
        &[
            "--case",
            "line",
            "--config",
            config,
            "--no-figures",
            "--skip-gain-check",
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = metrics(&dir);
    assert_eq!(m["fell"], true);
    assert!(m["fell_at_s"].as_f64().unwrap() < 40.0);
}

#[test]
fn surface_flag_overrides_the_configuration_and_is_recorded() {
    let dir = out_dir("surface");
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config");
    let text = std::fs::read_to_string(root.join("paper.toml")).unwrap();
    assert!(text.contains("surface = \"paper\""));
    std::fs::write(
        dir.join("c.toml"),
        text.replace("surface = \"paper\"", "surface = \"compensated\""),
    )
    .unwrap();
    std::fs::copy(root.join("robot.toml"), dir.join("robot.toml")).unwrap();
    let config = dir.join("c.toml");
    let config = config.to_str().unwrap();

    let x_e_rms = |args: &[&str], expected: &str| {
        let mut all = vec!["--case", "line", "--duration", "25", "--no-figures"];
        all.extend_from_slice(args);
        let out = offline(&all, &dir);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            stdout.contains(&format!("({expected} surface)")),
            "{stdout}"
        );
        let m = metrics(&dir);
        assert_eq!(m["surface"], expected, "{args:?}: {m}");
        m["x_e_rms_last10"].as_f64().unwrap()
    };
    let paper = x_e_rms(&[], "paper");
    let compensated = x_e_rms(&["--surface", "compensated"], "compensated");
    assert!(compensated < paper / 3.0, "{compensated} vs {paper}");
    assert_eq!(x_e_rms(&["--config", config], "compensated"), compensated);
    assert_eq!(
        x_e_rms(&["--config", config, "--surface", "paper"], "paper"),
        paper
    );

    let out = offline(&["--case", "line", "--surface", "flat"], &dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("flat"));
}

/// `--timing`: a preset changes the run and stamps its rows at the loop's real wake-ups; a
/// timing file is read and validated, its faults named; the nominal step is worse.
#[test]
fn timing_presets_and_files_are_honoured_and_checked() {
    let run = |name: &str, extra: &[&str]| {
        let dir = out_dir(name);
        let mut args = vec![
            "--case",
            "circle",
            "--surface",
            "compensated",
            "--duration",
            "20",
            "--no-figures",
        ];
        args.extend_from_slice(extra);
        let out = offline(&args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        (out, stderr, dir)
    };
    let x_e = |dir: &Path| metrics(dir)["x_e_rms_last10"].as_f64().unwrap();

    let (out, stderr, quiet) = run("timing-quiet", &["--timing", "quiet"]);
    assert!(out.status.success(), "{stderr}");
    let (out, stderr, vm) = run("timing-vm", &["--timing", "vm"]);
    assert!(out.status.success(), "{stderr}");
    let trace = std::fs::read_to_string(vm.join("trace.csv")).unwrap();
    let times: Vec<f64> = trace
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let gaps = times.windows(2).filter(|w| w[1] - w[0] > 1.5e-3).count();
    assert!(
        gaps > times.len() / 20 && times.len() < 19_000,
        "{} rows, {gaps} late: the vm preset misses periods",
        times.len()
    );
    let (out, stderr, nominal) = run("timing-nominal", &["--timing", "vm", "--nominal-step"]);
    assert!(out.status.success(), "{stderr}");
    assert!(
        x_e(&vm) < 2.0 * x_e(&quiet) && x_e(&nominal) > 2.0 * x_e(&vm),
        "x_e quiet {}, vm {}, vm with the nominal step {}",
        x_e(&quiet),
        x_e(&vm),
        x_e(&nominal)
    );

    let file = std::env::temp_dir().join(format!("balanced-timing-{}.toml", std::process::id()));
    std::fs::write(
        &file,
        "latency_us = [[0.5, 10.0], [0.99, 800.0], [1.0, 3000.0]]\nseed = 3\n",
    )
    .unwrap();
    let (out, stderr, _) = run("timing-file", &["--timing", file.to_str().unwrap()]);
    assert!(out.status.success(), "{stderr}");
    for (text, needle) in [
        (
            "latency_us = [[0.5, 10.0], [0.4, 20.0], [1.0, 30.0]]\n",
            "latency point 1: probability 0.4",
        ),
        ("latency_us = [[0.5, 10.0], [0.9, 20.0]]\n", "probability 1"),
        ("latency_us = [[1.0, 10.0]]\nsede = 1\n", "sede"),
    ] {
        std::fs::write(&file, text).unwrap();
        let (out, stderr, _) = run("timing-bad", &["--timing", file.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{text}: {stderr}");
        assert!(
            stderr.contains(needle) && stderr.contains(file.to_str().unwrap()),
            "{text}: {stderr}"
        );
    }
    let (out, stderr, _) = run("timing-none", &["--timing", "/nonexistent-timing.toml"]);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("/nonexistent-timing.toml"), "{stderr}");
    let _ = std::fs::remove_file(&file);
}
