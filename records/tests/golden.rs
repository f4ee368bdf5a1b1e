//! The bytes of the recorded shapes, pinned: the JSON message of each payload, as MCAP stores it
//! and Foxglove reads it, and the CSV header and rows of a state/observer/truth join. The golden
//! files were written by the code before the records had a crate of their own; a change of a
//! field's name, order, type or float formatting breaks this test.

use ipc_types::{
    histogram_bucket, Cause, DriveHealth, EventSample, HealthLevel, HealthSample, LatencySummary,
    LeaseState, LoopInput, LoopStatsSample, Mode, ObserverSample, StateSample, Text, TruthSample,
    HISTOGRAM_BUCKETS, NO_SENSOR_FRAME, NO_VELOCITY_COMMAND,
};
use records::{CsvRow, HealthRecord, ObserverRecord, Recorded, StateRecord, TruthRecord};

const MESSAGES: &str = include_str!("golden/messages.jsonl");
const CSV: &str = include_str!("golden/join.csv");

/// Three control periods (the second saturated with a NaN pitch, the third a tilt fault), the
/// observer samples of the first and the third, one truth sample between the first two.
fn states() -> Vec<StateSample> {
    (0..3u64)
        .map(|k| {
            let x = k as f64;
            let fault = k == 2;
            StateSample {
                seq: 100 + k,
                t_ns: 5_000_000_000 + k * 1_000_000,
                mode: if fault { Mode::Fault } else { Mode::Running }.code(),
                cause: if fault { Cause::Tilt } else { Cause::Armed }.code(),
                saturated: u8::from(k == 1),
                input: if k == 1 {
                    LoopInput::SetVelocity
                } else {
                    LoopInput::None
                }
                .code(),
                bus_off: 0,
                lease: if k == 1 {
                    LeaseState::Held
                } else {
                    LeaseState::Expired
                }
                .code(),
                bus_errors: k as u16,
                t_ref: 0.001 * x + 0.1,
                x_world: 0.123456789 + x,
                y_world: -1.0 / 3.0,
                delta: 0.5,
                v: 0.2,
                theta: if k == 1 { f64::NAN } else { 0.0125 },
                theta_dot: -0.1,
                omega: 1e-300,
                x_ref: 0.7,
                y_ref: -0.05,
                delta_ref: 0.51,
                v_ref: 0.2,
                omega_ref: 0.1,
                x_e: 0.1,
                y_e: -0.05,
                delta_e: 0.01,
                v_c: 0.21,
                omega_c: 0.11,
                vc_dot: 1.5e-3,
                omega_c_dot: -2.5,
                sigma: 0.003,
                s: -0.004,
                c_theta: 0.2,
                c_delta: 0.1,
                tau_right: 0.3,
                tau_left: f64::INFINITY,
                wake_latency_ns: 12_345,
                compute_ns: 6_789,
                sense_to_act_ns: if k == 0 { NO_SENSOR_FRAME } else { 40_000 },
                missed_periods: k as u32,
                input_v: if k == 1 { 0.25 } else { 0.0 },
                input_omega: if k == 1 { -0.125 } else { 0.0 },
                lease_age_us: if k == 0 { NO_VELOCITY_COMMAND } else { 1_234 },
                lease_ms: 500,
            }
        })
        .collect()
}

fn observers() -> Vec<ObserverSample> {
    vec![
        ObserverSample {
            seq: 100,
            t_ns: 5_000_000_000,
            d_hat: [0.1, -0.2, 0.3],
            d_dot_hat: [1.0, 2.0, f64::NAN],
        },
        ObserverSample {
            seq: 102,
            t_ns: 5_002_000_000,
            d_hat: [0.11, -0.21, 0.31],
            d_dot_hat: [1.1, 2.1, 3.1],
        },
    ]
}

fn truth() -> TruthSample {
    TruthSample {
        seq: 7,
        t_ns: 5_000_500_000,
        t_sim: 1.5,
        x: 0.1,
        v: 0.2,
        theta: 0.01,
        theta_dot: 0.02,
        delta: 0.3,
        omega: 0.4,
        x_world: 0.5,
        y_world: 0.6,
        d: [0.15, -0.25, 0.35],
        tau_right: 0.7,
        tau_left: 0.8,
    }
}

fn loop_stats() -> LoopStatsSample {
    let mut histogram = [0; HISTOGRAM_BUCKETS];
    histogram[histogram_bucket(7_000)] = 990;
    histogram[histogram_bucket(30_000)] = 9;
    histogram[histogram_bucket(1_500_000)] = 1;
    let latency = LatencySummary {
        count: 1000,
        min_ns: 6_500,
        mean_ns: 8_000,
        max_ns: 1_500_000,
        histogram,
    };
    LoopStatsSample {
        seq: 3,
        t_ns: 6_000_000_000,
        period_ns: 1_000_000,
        cycles: 1000,
        overruns: 2,
        wakeup: latency,
        compute: latency,
        sense_to_act: LatencySummary::default(),
        frames_in: 10,
        frames_out: 11,
        bus_errors: 1,
        drops: 2,
        enobufs: 3,
        decode_errors: 4,
        stale_events: 5,
    }
}

fn event() -> EventSample {
    EventSample {
        seq: 1,
        t_ns: 5_002_000_000,
        from: Mode::Running.code(),
        to: Mode::Fault.code(),
        cause: Cause::Tilt.code(),
        reserved: [0; 5],
        detail: Text::new("pitch 0.61 rad beyond 0.6 \"quoted\""),
    }
}

/// Two health samples: just after start (the left drive's telemetry incomplete, no firmware
/// version yet, a NaN current), then warm and derated, the right drive on unreleased firmware.
fn healths() -> Vec<HealthSample> {
    let right = DriveHealth {
        bus_voltage_v: 24.6,
        bus_current_a: 1.25,
        fet_temp_c: 41.5,
        motor_temp_c: 38.0,
        iq_setpoint_a: 2.0,
        iq_measured_a: 1.875,
        torque_target_nm: 0.05,
        torque_estimate_nm: 0.046875,
        torque_command_nm: 0.05,
        derate: 1.0,
        oldest_ms: 12,
        fw: [0, 0, 0, 0],
    };
    let left = DriveHealth {
        oldest_ms: u32::MAX,
        ..Default::default()
    };
    let start = HealthSample {
        seq: 0,
        t_ns: 5_000_000_000,
        drives: [right, left],
        battery_v: 24.6,
        battery_current_a: f32::NAN,
        soc: 0.8125,
        battery_level: HealthLevel::Ok.code(),
        thermal_level: HealthLevel::Ok.code(),
        level: HealthLevel::Limp.code(),
        reserved: [0; 1],
    };
    let warm = HealthSample {
        seq: 1,
        t_ns: 5_040_000_000,
        drives: [
            DriveHealth {
                fet_temp_c: 78.25,
                motor_temp_c: 92.5,
                torque_command_nm: -0.125,
                torque_estimate_nm: -0.1,
                derate: 0.75,
                fw: [0, 6, 10, 1],
                ..right
            },
            DriveHealth {
                fet_temp_c: 40.0,
                motor_temp_c: 35.5,
                oldest_ms: 20,
                fw: [0, 6, 10, 0],
                ..right
            },
        ],
        battery_v: 22.1,
        battery_current_a: 3.5,
        soc: 0.25,
        battery_level: HealthLevel::Warn.code(),
        thermal_level: HealthLevel::Warn.code(),
        level: HealthLevel::Warn.code(),
        reserved: [0; 1],
    };
    vec![start, warm]
}

fn line<T: Recorded>(sample: &T) -> String {
    serde_json::to_string(&sample.record()).expect("a record serialises") + "\n"
}

#[test]
fn json_messages_are_byte_identical() {
    let mut out = String::new();
    for s in &states() {
        out += &line(s);
    }
    for o in &observers() {
        out += &line(o);
    }
    out += &line(&truth());
    out += &line(&loop_stats());
    out += &line(&event());
    for h in &healths() {
        out += &line(h);
    }
    if std::env::var_os("RECORDS_WRITE_GOLDEN").is_some() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/messages.jsonl");
        std::fs::write(path, &out).expect("write the golden messages");
        return;
    }
    assert_eq!(out, MESSAGES);
}

#[test]
fn json_messages_read_back_to_the_same_bytes() {
    let mut lines = MESSAGES.lines();
    for s in &states() {
        let back: StateRecord = serde_json::from_str(lines.next().expect("a line")).expect("de");
        assert_eq!(line(s), serde_json::to_string(&back).expect("ser") + "\n");
    }
    // The health samples are the last lines; read back, they serialise to the same bytes and
    // convert back into their payloads (the NaN current as NaN).
    let lines: Vec<&str> = MESSAGES.lines().collect();
    let healths = healths();
    let tail = &lines[lines.len() - healths.len()..];
    for (h, text) in healths.iter().zip(tail) {
        let back: HealthRecord = serde_json::from_str(text).expect("de");
        assert_eq!(line(h), serde_json::to_string(&back).expect("ser") + "\n");
        let payload = HealthSample::from(&back);
        if h.battery_current_a.is_nan() {
            assert!(payload.battery_current_a.is_nan());
            let h = HealthSample {
                battery_current_a: 0.0,
                ..*h
            };
            let payload = HealthSample {
                battery_current_a: 0.0,
                ..payload
            };
            assert_eq!(payload, h);
        } else {
            assert_eq!(payload, *h);
        }
    }
}

#[test]
fn csv_header_and_rows_are_byte_identical() {
    // The join `balanced-log` makes: each state with the observer sample of its period (else the
    // newest before it) and the newest truth sample not later than it.
    let (states, observers, truth) = (states(), observers(), truth());
    let mut writer = csv::Writer::from_writer(Vec::new());
    let t0 = states[0].t_ns;
    for s in &states {
        let observer = observers
            .iter()
            .rev()
            .find(|o| o.seq <= s.seq)
            .map(ObserverRecord::from);
        let truth = (truth.t_ns <= s.t_ns).then(|| TruthRecord::from(&truth));
        let row = CsvRow::join(t0, StateRecord::from(s), observer.as_ref(), truth.as_ref());
        writer.serialize(&row).expect("a row serialises");
    }
    let bytes = writer.into_inner().expect("flush");
    if std::env::var_os("RECORDS_WRITE_GOLDEN").is_some() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/join.csv");
        std::fs::write(path, &bytes).expect("write the golden rows");
        return;
    }
    assert_eq!(String::from_utf8(bytes).expect("utf-8"), CSV);
}

/// The JSON schemas MCAP stores beside the messages (schemaEncoding "jsonschema"), one a line.
const SCHEMAS: &str = include_str!("golden/schemas.jsonl");

#[test]
fn json_schemas_are_pinned() {
    let schemas = [
        records::schema_bytes::<StateRecord>(),
        records::schema_bytes::<ObserverRecord>(),
        records::schema_bytes::<records::LoopStatsRecord>(),
        records::schema_bytes::<records::EventRecord>(),
        records::schema_bytes::<TruthRecord>(),
        records::schema_bytes::<HealthRecord>(),
    ];
    let mut out = String::new();
    for bytes in schemas {
        out += std::str::from_utf8(&bytes).expect("utf-8");
        out += "\n";
    }
    if std::env::var_os("RECORDS_WRITE_GOLDEN").is_some() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/schemas.jsonl");
        std::fs::write(path, &out).expect("write the golden schemas");
        return;
    }
    assert_eq!(out, SCHEMAS);
}
