//! A recording in ROS 2 CDR read by a third-party decoder: python `mcap-ros2-support` (the MCAP
//! project's own, which Foxglove's and PlotJuggler's readers follow) decodes every message of a
//! `balanced-log`-style file from the `ros2msg` schemas in it, and every field it finds equals
//! what balanced wrote. deploy/test.sh installs it; without it this test fails, it does not
//! skip.

use std::process::Command;

use e2e::{repo, scratch};
use ipc_types::{
    EventSample, HealthSample, LatencySummary, LoopStatsSample, ObserverSample, StateSample, Text,
    TruthSample,
};
use monitor::mcap_out::McapOut;
use records::{Encoding, Recorded};
use serde_json::Value;

/// Equal as decoded: a `bool` of ours is a `uint8` on the wire, and a frame's data is its
/// `dlc` bytes of the 8 the wire always carries.
fn same(ours: &Value, theirs: &Value) -> bool {
    match (ours, theirs) {
        (Value::Bool(b), Value::Number(n)) => n.as_u64() == Some(u64::from(*b)),
        (Value::Array(a), Value::Array(b)) => {
            a.len() <= b.len()
                && a.iter().zip(b).all(|(x, y)| same(x, y))
                && b[a.len()..].iter().all(|y| y.as_u64() == Some(0))
        }
        (Value::Object(a), Value::Object(b)) => {
            b.iter().all(|(k, y)| a.get(k).is_some_and(|x| same(x, y)))
        }
        (Value::Number(x), Value::Number(y)) => match (x.as_u64(), y.as_u64()) {
            (Some(x), Some(y)) => x == y,
            _ => x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits),
        },
        _ => ours == theirs,
    }
}

fn json<T: Recorded>(sample: &T) -> Value {
    serde_json::to_value(sample.record()).expect("a record is JSON")
}

#[test]
fn mcap_ros2_decodes_every_payload_of_a_cdr_recording_field_for_field() {
    // Real samples: the golden recording's states and frames, and one of every other payload.
    let golden = monitor::readback::read(&repo().join("tests/golden/replay-line.mcap"))
        .expect("the golden recording reads back");
    let states: Vec<StateSample> = golden
        .states
        .iter()
        .take(200)
        .map(StateSample::from)
        .collect();
    let frames: Vec<_> = golden
        .frames
        .iter()
        .filter(|f| f.period < 200)
        .copied()
        .collect();
    assert!(frames.len() > 400, "{} frames", frames.len());
    let f = |i: u64| 0.1 * i as f64 - 1.0 / 3.0;
    let observer = ObserverSample {
        seq: 5,
        t_ns: 5_000_017,
        d_hat: [f(1), f(2), -f(3)],
        d_dot_hat: [1e-300, -0.0, f64::MAX],
    };
    let truth = TruthSample {
        seq: 6,
        t_ns: 6_000_000,
        t_sim: f(1),
        x: f(2),
        v: f(3),
        theta: f(4),
        theta_dot: f(5),
        delta: f(6),
        omega: f(7),
        x_world: f(8),
        y_world: f(9),
        d: [f(10), f(11), f(12)],
        tau_right: f(13),
        tau_left: -f(14),
    };
    let mut latency = LatencySummary {
        count: 1000,
        min_ns: 3,
        mean_ns: 40,
        max_ns: 900_000,
        ..Default::default()
    };
    latency.histogram[7] = 990;
    latency.histogram[40] = 10;
    let stats = LoopStatsSample {
        seq: 1,
        t_ns: 200_000_000,
        period_ns: 1_000_000,
        cycles: 200,
        overruns: 2,
        wakeup: latency,
        compute: latency,
        sense_to_act: latency,
        frames_in: 1200,
        frames_out: 400,
        bus_errors: 1,
        drops: 2,
        enobufs: 3,
        decode_errors: 4,
        stale_events: 5,
    };
    let event = EventSample {
        seq: 0,
        t_ns: 1,
        from: 1,
        to: 2,
        cause: 3,
        reserved: [0; 5],
        detail: Text::new("armed: tilt 0.01 rad ≤ 0.2 rad"),
    };
    let mut health = HealthSample {
        seq: 9,
        t_ns: 9_000_000,
        battery_v: 23.7,
        soc: 0.8,
        ..Default::default()
    };
    health.drives[1].fet_temp_c = 61.5;
    health.drives[0].fw = [0, 6, 9, 1];

    let dir = scratch("mcap-ros2");
    let path = dir.join("cdr.mcap");
    let mut out = McapOut::create(&path, "balanced", 0, Encoding::Cdr).expect("create");
    for s in &states {
        out.write(s).expect("state");
    }
    out.write_all(&frames).expect("frames");
    out.write(&observer).expect("observer");
    out.write(&truth).expect("truth");
    out.write(&stats).expect("loop stats");
    out.write(&event).expect("event");
    out.write(&health).expect("health");
    out.close().expect("close");

    let run = Command::new("python3")
        .arg(repo().join("tests/peers/read_ros2_mcap.py"))
        .arg(&path)
        .output()
        .expect("python3");
    assert!(
        run.status.success(),
        "mcap-ros2-support (PyPI, installed by deploy/test.sh): {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = String::from_utf8(run.stdout).expect("utf-8");
    let mut decoded_frames = Vec::new();
    let (mut seen_states, mut others) = (0, Vec::new());
    for line in text.lines() {
        let line: Value = serde_json::from_str(line).expect("a JSON line");
        let (topic, msg) = (line["topic"].as_str().expect("topic"), &line["msg"]);
        let schema = line["schema"].as_str().expect("schema");
        let ours = match topic {
            "/balanced/state" => {
                let s = &states[seen_states];
                seen_states += 1;
                json(s)
            }
            "/balanced/frames" => {
                assert_eq!(schema, "balanced_msgs/msg/FrameSampleBatch");
                let batch = msg["samples"].as_array().expect("samples");
                let period = batch[0]["period"].as_u64();
                assert!(batch.iter().all(|f| f["period"].as_u64() == period));
                assert_eq!(line["log_time"], batch[0]["t_ns"]);
                decoded_frames.extend(batch.iter().cloned());
                continue;
            }
            "/balanced/observer" => json(&observer),
            "/balanced/sim/truth" => json(&truth),
            "/balanced/loop_stats" => json(&stats),
            "/balanced/events" => json(&event),
            "/balanced/health" => json(&health),
            other => panic!("unexpected topic {other}"),
        };
        assert!(
            same(&ours, msg),
            "{topic} ({schema}): ours {ours}\ntheirs {msg}"
        );
        assert_eq!(line["log_time"], ours["t_ns"], "{topic}: log time");
        others.push(topic.to_string());
    }
    assert_eq!(seen_states, states.len());
    others.retain(|t| t != "/balanced/state");
    others.sort();
    assert_eq!(
        others,
        [
            "/balanced/events",
            "/balanced/health",
            "/balanced/loop_stats",
            "/balanced/observer",
            "/balanced/sim/truth"
        ]
    );
    assert_eq!(decoded_frames.len(), frames.len());
    for (theirs, ours) in decoded_frames.iter().zip(&frames) {
        assert!(
            same(&json(ours), theirs),
            "ours {:?}\ntheirs {theirs}",
            ours
        );
    }
}
