//! `balanced replay` end to end: recordings made by the real processes (the demo's simulator,
//! daemon and logger over the shm bus) fed again through the control loop; a kept golden
//! recording that the current controller must reproduce bit for bit.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use e2e::{binary, repo, scratch, Collector, Proc, System};
use ipc_types::Mode;

/// `balanced-replay ARGS --json`: its exit code, its JSON answer and its stderr.
fn replay(args: &[&Path]) -> (i32, serde_json::Value, String) {
    let out: Output = Command::new(binary("balanced-replay"))
        .args(args)
        .arg("--json")
        .output()
        .expect("starting balanced-replay");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let json = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), json, stderr)
}

/// Runs the demo of `case` for `seconds` into `dir`; the recording's path.
fn demo(case: &str, seconds: &str, dir: &Path) -> PathBuf {
    let out = Command::new(binary("balanced-demo"))
        .args(["--case", case, "--seconds", seconds, "--out"])
        .arg(dir)
        .current_dir(repo())
        .output()
        .expect("starting balanced-demo");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join(format!("demo-{case}.mcap"))
}

fn first_running_period(mcap: &Path) -> u64 {
    let rec = monitor::readback::read(mcap).expect("the recording reads back");
    rec.states
        .iter()
        .find(|s| s.mode == Mode::Running.code())
        .expect("the recording reached Running")
        .seq
}

#[test]
fn each_paper_case_replays_bit_for_bit_and_a_changed_gain_shows_where_it_acts() {
    for case in ["line", "circle"] {
        let dir = scratch(&format!("replay-{case}"));
        let mcap = demo(case, "3", &dir);
        let (code, json, stderr) = replay(&[&mcap]);
        assert_eq!(code, 0, "{case}: {stderr}");
        assert!(json["first_difference"].is_null(), "{case}: {json}");
        let periods = json["periods"].as_u64().unwrap();
        assert!(periods > 3000, "{case}: {periods} periods: {stderr}");
        assert!(stderr.contains("bit for bit"), "{stderr}");

        // The recording's own file named with --config is recognised by its hash.
        let own = dir.join("paper.toml");
        let (code, json, stderr) = replay(&[&mcap, Path::new("--config"), &own]);
        assert_eq!(code, 0, "{case}: {stderr}");
        assert!(json["first_difference"].is_null(), "{case}: {json}");

        // Another k1: the first torque frames of the first controlled period differ.
        let text = std::fs::read_to_string(&own).unwrap();
        assert!(text.contains("k1 = 10.0"));
        let changed = dir.join("changed.toml");
        std::fs::write(&changed, text.replace("k1 = 10.0", "k1 = 11.0")).unwrap();
        let (out, figure) = (dir.join("changed.mcap"), dir.join("changed.png"));
        let (code, json, stderr) = replay(&[
            &mcap,
            Path::new("--config"),
            &changed,
            Path::new("--out"),
            &out,
            Path::new("--figure"),
            &figure,
        ]);
        assert_eq!(code, 0, "{case}: {stderr}");
        let d = &json["first_difference"];
        assert_eq!(
            d["period"].as_u64(),
            Some(first_running_period(&mcap)),
            "{d}"
        );
        assert!(d["record"].as_str().unwrap().starts_with("frame"), "{d}");
        let change = json["max_torque_change_nm"][0].as_f64().unwrap();
        assert!(change > 0.0, "{json}");
        let written = monitor::readback::read(&out).expect("the counterfactual reads back");
        assert_eq!(written.states.len() as u64, periods, "{case}");
        assert!(written.config.is_some());
        assert!(figure.is_file());

        // An IMU mounted the other way round: the loop reads the recorded frames negated, so
        // the replay parts from the recording before the robot is even armed.
        if case == "line" {
            assert!(text.contains("pitch_sign = 1"));
            let flipped = dir.join("flipped.toml");
            std::fs::write(&flipped, text.replace("pitch_sign = 1", "pitch_sign = -1")).unwrap();
            let (code, json, stderr) = replay(&[&mcap, Path::new("--config"), &flipped]);
            assert_eq!(code, 0, "{stderr}");
            let d = &json["first_difference"];
            let period = d["period"].as_u64().unwrap_or(u64::MAX);
            assert!(period <= first_running_period(&mcap), "{json}");
        }
    }
}

#[test]
fn balanced_replay_runs_the_replay_program() {
    let golden = repo().join("tests/golden/replay-line.mcap");
    let out = Command::new(binary("balanced"))
        .arg("replay")
        .arg(&golden)
        .output()
        .expect("starting balanced");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("bit for bit"), "{stderr}");
}

/// The golden recording (deploy/golden-log.sh writes it): the controller of this tree must
/// command exactly what it recorded. A change to the controller's arithmetic fails here with
/// the period and field; regenerate the recording when the change is meant.
#[test]
fn the_golden_recording_replays_bit_for_bit() {
    let golden = repo().join("tests/golden/replay-line.mcap");
    let size = std::fs::metadata(&golden)
        .expect("tests/golden/replay-line.mcap")
        .len();
    assert!(size < 1 << 20, "the golden recording is {size} bytes");
    let (code, json, stderr) = replay(&[&golden]);
    assert_eq!(
        code, 0,
        "{stderr}\nif the controller changed on purpose, run deploy/golden-log.sh"
    );
    assert!(json["periods"].as_u64().unwrap() > 1000, "{json}");
}

#[test]
fn a_recording_cut_short_by_a_killed_logger_replays_up_to_its_end() {
    let wait = (
        "stats_interval_ms = 200.0",
        "stats_interval_ms = 200.0\nrecorder_wait_ms = 10000.0".to_string(),
    );
    let sys = System::start("replay-cut", None, "line", &[wait], &[]);
    let mcap = sys.dir.join("cut.mcap");
    let mut logger = Proc::spawn(
        "balanced-log",
        &binary("balanced-log"),
        &["--out", mcap.to_str().unwrap(), "--prefix", &sys.name],
        sys.dir.join("log.log"),
    );
    let collector = Collector::start(&sys.name, Duration::from_secs(15));
    assert!(
        collector.wait_for_mode(Mode::Running, Duration::from_secs(15)),
        "{}",
        sys.logs()
    );
    std::thread::sleep(Duration::from_secs(4));
    logger.signal(libc::SIGKILL);
    let _ = logger.wait(Duration::from_secs(5));
    drop(collector);

    assert!(
        monitor::readback::read(&mcap).is_err(),
        "a killed logger leaves no summary"
    );
    let (code, json, stderr) = replay(&[&mcap]);
    assert_eq!(code, 0, "{stderr}\n{}", logger.log());
    assert!(json["first_difference"].is_null(), "{json}");
    assert!(stderr.contains("ends early"), "{stderr}");
    assert!(json["periods"].as_u64().unwrap() > 500, "{json}: {stderr}");
    drop(sys);
}
