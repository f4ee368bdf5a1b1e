//! The binary end to end: a recording written as balanced-log writes it, identified, the robot
//! file and the JSON report written, the robot file read back as the daemon reads it.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use ipc_types::{Mode, StateSample};
use monitor::mcap_out::McapOut;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("identify-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Arming for 0.2 s (zero torque), then the samples in Running.
fn write_recording(path: &Path, samples: &[identify::Sample]) {
    let mut out = McapOut::create(path, "balanced", 0, records::Encoding::Cdr).unwrap();
    let period_ns = 1_000_000u64;
    let arming = 200;
    for k in 0..arming {
        out.write(&StateSample {
            seq: k,
            t_ns: k * period_ns,
            mode: Mode::Arming.code(),
            ..StateSample::default()
        })
        .unwrap();
    }
    for (k, s) in samples.iter().enumerate() {
        let seq = arming + k as u64;
        out.write(&StateSample {
            seq,
            t_ns: seq * period_ns,
            mode: Mode::Running.code(),
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
            tau_right: s.tau_right,
            tau_left: s.tau_left,
            ..StateSample::default()
        })
        .unwrap();
    }
    out.close().unwrap();
}

fn robot_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config/robot.toml")
}

#[test]
fn a_recording_gives_a_robot_file_the_daemon_reads() {
    let dir = scratch("e2e");
    let log = dir.join("excitation.mcap");
    write_recording(&log, &record(excitation(0.3, 0.8, 40.0), 40.0));
    let (out, json) = (dir.join("robot.toml"), dir.join("report.json"));
    let run = Command::new(env!("CARGO_BIN_EXE_balanced-identify"))
        .arg(&log)
        .arg("--robot")
        .arg(robot_file())
        .args([
            "--anchor-value",
            &truth().jr.to_string(),
            "--anchor-sd",
            "0.02",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("j_delta"), "{stdout}");

    let text = std::fs::read_to_string(&out).unwrap();
    let back = settings::parse_robot(&out, &text).unwrap();
    let t = truth();
    assert_eq!(
        (back.mp, back.mr, back.r, back.d_bar, back.g),
        (t.mp, t.mr, t.r, t.d_bar, t.g)
    );
    for (name, got, want) in [
        ("l", back.l, t.l),
        ("jp", back.jp, t.jp),
        ("j_delta", back.j_delta, t.j_delta),
    ] {
        assert!(
            (got / want - 1.0).abs() < 0.03,
            "{name}: {got} vs {want}\n{text}"
        );
    }
    assert!(text.contains("#   k_right = "), "{text}");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["base"].as_array().map(Vec::len), Some(7), "{report}");
    assert_eq!(report["samples"].as_u64(), Some(40_000));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_without_running_exits_non_zero_with_the_cause() {
    let dir = scratch("idle");
    let log = dir.join("idle.mcap");
    write_recording(&log, &[]);
    let run = Command::new(env!("CARGO_BIN_EXE_balanced-identify"))
        .arg(&log)
        .arg("--robot")
        .arg(robot_file())
        .output()
        .unwrap();
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("no samples in Running mode"), "{stderr}");

    let missing = Command::new(env!("CARGO_BIN_EXE_balanced-identify"))
        .arg(dir.join("absent.mcap"))
        .arg("--robot")
        .arg(robot_file())
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("absent.mcap"));
    let _ = std::fs::remove_dir_all(&dir);
}
