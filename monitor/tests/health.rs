//! The health service through the clients: recorded from a real iceoryx2 publisher (attached
//! once it appears), read back, shown by the monitor, and plotted only when a log has it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use ipc_types::services::{create_topic, node};
use ipc_types::{Cause, DriveHealth, HealthLevel, HealthSample, Mode, ServiceNames, StateSample};
use monitor::mcap_out::McapOut;
use monitor::readback;
use monitor::recorder::{RecordOptions, Recording};
use records::HealthRecord;

const PATIENCE: Duration = Duration::from_secs(30);
const LOG: &str = env!("CARGO_BIN_EXE_balanced-log");

fn prefix(test: &str) -> String {
    format!("mh{}_{test}", std::process::id())
}

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("balanced-health-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Health sample `k`, 25 ms apart: the battery running down, the right drive warming and
/// derated, the levels rising to Warn from the 20th sample, the left drive's firmware unknown.
fn health(k: u64) -> HealthSample {
    let x = k as f32;
    let warn = k >= 20;
    let level = if warn {
        HealthLevel::Warn
    } else {
        HealthLevel::Ok
    }
    .code();
    HealthSample {
        seq: k,
        t_ns: 2_000_000_000 + k * 25_000_000,
        drives: [
            DriveHealth {
                bus_voltage_v: 24.5 - 0.01 * x,
                bus_current_a: 1.5,
                fet_temp_c: 50.0 + x,
                motor_temp_c: 60.0 + 0.5 * x,
                iq_setpoint_a: 2.0,
                iq_measured_a: 1.9,
                torque_target_nm: 0.1,
                torque_estimate_nm: 0.095,
                torque_command_nm: 0.1 + 0.001 * x,
                derate: if warn { 0.75 } else { 1.0 },
                oldest_ms: 10 + k as u32 % 5,
                fw: [0, 6, 10, 0],
            },
            DriveHealth {
                bus_voltage_v: 24.4,
                fet_temp_c: 40.0,
                motor_temp_c: 45.0,
                torque_command_nm: -0.1,
                torque_estimate_nm: -0.09,
                derate: 1.0,
                oldest_ms: 12,
                ..Default::default()
            },
        ],
        battery_v: 24.45 - 0.01 * x,
        battery_current_a: 1.5,
        soc: 0.9 - 0.005 * x,
        battery_level: level,
        thermal_level: level,
        level,
        reserved: [0; 1],
    }
}

fn state(k: u64) -> StateSample {
    StateSample {
        seq: k,
        t_ns: 2_000_000_000 + k * 1_000_000,
        mode: Mode::Running.code(),
        cause: Cause::Armed.code(),
        x_world: k as f64 * 1e-3,
        theta: 0.01,
        ..Default::default()
    }
}

/// The recorder is started before the health service exists (a daemon not up yet, or one
/// without the service): it records nothing for it, attaches once it appears, and writes every
/// sample published with its values, under its schema.
#[test]
fn the_recorder_attaches_to_health_when_it_appears_and_records_every_sample() {
    let p = prefix("record");
    let dir = scratch("record");
    let out = dir.join("run.mcap");
    let mut recording = Recording::start(RecordOptions {
        prefix: p.clone(),
        out: out.clone(),
        csv: None,
        live: None,
        duration: None,
        poll: Duration::from_millis(1),
        encoding: records::Encoding::Cdr,
        decoded_frames: false,
    })
    .expect("recording starts");
    assert_eq!(
        recording.retry_missing().expect("retry"),
        Vec::<String>::new(),
        "nothing to attach yet"
    );

    let names = ServiceNames::new(&p).expect("prefix");
    let publisher_node = node(&format!("health-publisher-{}", std::process::id())).expect("node");
    let service = create_topic::<HealthSample>(&publisher_node, &names).expect("health service");
    let publisher = service.publisher_builder().create().expect("publisher");
    let topic = format!("/{p}/health");
    assert_eq!(
        recording.retry_missing().expect("retry"),
        vec![topic.clone()]
    );
    assert!(recording.retry_missing().expect("retry").is_empty(), "once");

    // Fewer than a subscriber buffer holds, so none may be lost.
    const N: u64 = 40;
    let mut received = 0;
    let deadline = Instant::now() + PATIENCE;
    for k in 0..N {
        publisher.send_copy(health(k)).expect("send");
        received += recording.drain().expect("drain");
    }
    while received < N as usize {
        assert!(Instant::now() < deadline, "only {received} of {N} samples");
        received += recording.drain().expect("drain");
        std::thread::sleep(Duration::from_millis(1));
    }
    // Stop at once: what is left is drained and the file finished.
    let summary = recording
        .run(&AtomicBool::new(true), |_| {})
        .expect("finished");
    let channel = summary
        .channels
        .iter()
        .find(|c| c.topic == topic)
        .expect("health in the summary");
    assert_eq!(
        (
            channel.messages,
            channel.gaps,
            channel.first_seq,
            channel.last_seq
        ),
        (N, 0, Some(0), Some(N - 1))
    );

    let rec = readback::read(&out).expect("the recording reads back");
    let info = rec
        .channels
        .iter()
        .find(|c| c.topic == topic)
        .expect("health channel");
    assert_eq!(
        info.schema_name.as_deref(),
        Some("balanced_msgs/msg/HealthSample")
    );
    assert_eq!(info.schema_encoding.as_deref(), Some("ros2msg"));
    assert_eq!(info.message_encoding, "cdr");
    assert_eq!(info.messages, N);
    let want: Vec<HealthRecord> = (0..N).map(|k| HealthRecord::from(&health(k))).collect();
    assert_eq!(rec.health, want);
    let h = &rec.health[25];
    assert_eq!(h.level_name, "Warn");
    assert_eq!(h.drives[0].fet_temp_c, 75.0);
    assert_eq!(h.drives[0].derate, 0.75);
    assert_eq!(h.drives[0].firmware().as_deref(), Some("0.6.10"));
    assert_eq!(h.drives[1].firmware(), None);
    assert_eq!(HealthSample::from(h), health(25), "back into the payload");
    std::fs::remove_dir_all(&dir).ok();
}

/// The monitor shows the newest health sample, in its snapshot and as text.
#[test]
fn the_monitor_shows_the_newest_health_sample() {
    let p = prefix("monitor");
    let names = ServiceNames::new(&p).expect("prefix");
    let publisher_node = node(&format!("health-daemon-{}", std::process::id())).expect("node");
    let states = create_topic::<StateSample>(&publisher_node, &names).expect("state service");
    let state_pub = states.publisher_builder().create().expect("publisher");
    let healths = create_topic::<HealthSample>(&publisher_node, &names).expect("health");
    let health_pub = healths.publisher_builder().create().expect("publisher");

    let mut monitor = monitor::live::Monitor::attach(&p).expect("attached");
    assert!(monitor.attached().health);
    let deadline = Instant::now() + PATIENCE;
    let mut k = 0;
    let snapshot = loop {
        state_pub.send_copy(state(k)).expect("send");
        health_pub.send_copy(health(k)).expect("send");
        monitor.refresh().expect("refresh");
        let s = monitor.snapshot();
        if s.health.as_ref().is_some_and(|h| h.seq >= 21) {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "no health sample reached the monitor"
        );
        k += 1;
        std::thread::sleep(Duration::from_millis(2));
    };
    let h = snapshot.health.as_ref().expect("health");
    assert_eq!(*h, HealthRecord::from(&health(h.seq)));
    assert!(snapshot.health_age_ms.is_some());
    let text = monitor::live::render_text(&snapshot);
    for needle in [
        "health     Warn   battery Warn   thermal Warn",
        "SoC",
        "derate  75 %",
        "fw 0.6.10",
        "drive L",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from\n{text}");
    }
    assert!(!text.contains("not attached: health"), "{text}");
}

/// Writes a log the way a recording is written: `states` state samples (1 kHz) and `healths`
/// health samples.
fn write_log(path: &Path, states: u64, healths: u64) -> Vec<HealthRecord> {
    let mut out = McapOut::create(path, "balanced", 0, records::Encoding::Json).expect("create");
    for k in 0..states {
        out.write(&state(k)).expect("state");
    }
    for k in 0..healths {
        out.write(&health(k)).expect("health");
    }
    out.close().expect("close");
    (0..healths)
        .map(|k| HealthRecord::from(&health(k)))
        .collect()
}

fn plot(log: &Path, dir: &Path) -> (Option<i32>, String, String) {
    let out = Command::new(LOG)
        .arg("plot")
        .arg(log)
        .arg("--out")
        .arg(dir)
        .output()
        .expect("plot");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn pngs(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".png"))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

const RUN_FIGURES: [&str; 5] = [
    "disturbance_errors.png",
    "path.png",
    "pitch_yaw.png",
    "pose_errors.png",
    "torques.png",
];

/// `plot` draws the health figures for a log with health samples, beside the run's figures,
/// and for a log of health samples alone; a log without them plots as before, with no health
/// figure. `info` lists the health channel and its sequence numbers.
#[test]
fn plot_draws_health_figures_only_for_a_log_with_health() {
    let dir = scratch("plot");

    let with = dir.join("with.mcap");
    let written = write_log(&with, 200, 60);
    assert_eq!(readback::read(&with).expect("read").health, written);
    let figures = dir.join("with");
    let (code, stdout, stderr) = plot(&with, &figures);
    assert_eq!(code, Some(0), "{stderr}");
    let mut want: Vec<&str> = RUN_FIGURES.to_vec();
    want.extend(figures::HEALTH_FIGURES);
    want.sort();
    assert_eq!(pngs(&figures), want);
    for name in figures::HEALTH_FIGURES {
        assert!(stdout.contains(name), "{name} not printed: {stdout}");
        let bytes = std::fs::read(figures.join(name)).expect("figure");
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{name} is not a PNG"
        );
        assert!(bytes.len() > 10_000, "{name} is suspiciously small");
    }

    let without = dir.join("without.mcap");
    assert!(write_log(&without, 200, 0).is_empty());
    let figures = dir.join("without");
    let (code, _, stderr) = plot(&without, &figures);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(pngs(&figures), RUN_FIGURES);

    let alone = dir.join("alone.mcap");
    write_log(&alone, 0, 60);
    let figures = dir.join("alone");
    let (code, _, stderr) = plot(&alone, &figures);
    assert_eq!(code, Some(0), "{stderr}");
    let mut want = figures::HEALTH_FIGURES.to_vec();
    want.sort();
    assert_eq!(pngs(&figures), want);

    let info = Command::new(LOG)
        .arg("info")
        .arg(&with)
        .output()
        .expect("info");
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        text.lines().any(|l| l.contains("/balanced/health")
            && l.contains("balanced.HealthSample.v1")
            && l.contains("seq 0..=59, 0 missing")),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
