//! The health record: its conversions, schema and round trip, and the rows its figures plot.

use ipc_types::{DriveHealth, HealthLevel, HealthSample};
use records::{health_level_name, health_rows, HealthRecord, Recorded};

fn drive(temp: f32) -> DriveHealth {
    DriveHealth {
        bus_voltage_v: 24.5,
        bus_current_a: 0.75,
        fet_temp_c: temp,
        motor_temp_c: temp + 10.0,
        iq_setpoint_a: 1.5,
        iq_measured_a: 1.25,
        torque_target_nm: 0.1,
        torque_estimate_nm: 0.09,
        torque_command_nm: 0.1,
        derate: 0.5,
        oldest_ms: 8,
        fw: [0, 6, 11, 0],
    }
}

fn sample(seq: u64) -> HealthSample {
    HealthSample {
        seq,
        t_ns: 1_000_000_000 + seq * 25_000_000,
        drives: [drive(60.0), drive(45.5)],
        battery_v: 23.75,
        battery_current_a: 1.5,
        soc: 0.625,
        battery_level: HealthLevel::Warn.code(),
        thermal_level: HealthLevel::Limp.code(),
        level: HealthLevel::Stop.code(),
        reserved: [0; 1],
    }
}

#[test]
fn levels_travel_as_code_and_name() {
    let r = HealthRecord::from(&sample(1));
    assert_eq!(
        (r.battery_level, r.battery_level_name.as_str()),
        (1, "Warn")
    );
    assert_eq!(
        (r.thermal_level, r.thermal_level_name.as_str()),
        (2, "Limp")
    );
    assert_eq!((r.level, r.level_name.as_str()), (3, "Stop"));
    assert_eq!(health_level_name(9), "unknown(9)");
    assert_eq!(HealthSample::SCHEMA_NAME, "balanced.HealthSample.v1");
    assert_eq!(HealthSample::SERVICE, "health");
    assert_eq!(sample(4).record().seq, 4);
}

#[test]
fn the_schema_lists_every_field_of_the_sample_and_of_each_drive() {
    let schema = records::schema::<HealthRecord>();
    assert_eq!(schema["title"], "balanced.HealthSample.v1");
    let props = schema["properties"].as_object().expect("properties");
    let value = serde_json::to_value(HealthRecord::from(&sample(0))).expect("json");
    let fields = value.as_object().expect("object");
    assert_eq!(props.len(), fields.len());
    for key in fields.keys() {
        assert!(props.contains_key(key), "{key} missing from the schema");
    }
    assert_eq!(props["battery_v"]["type"], "number");
    assert_eq!(props["level"]["type"], "integer");
    assert_eq!(props["level_name"]["type"], "string");
    let drives = &props["drives"];
    assert_eq!(drives["type"], "array");
    assert_eq!(
        (drives["minItems"].as_u64(), drives["maxItems"].as_u64()),
        (Some(2), Some(2))
    );
    let drive_props = drives["items"]["properties"]
        .as_object()
        .expect("drive properties");
    let drive = fields["drives"][0].as_object().expect("drive object");
    assert_eq!(drive_props.len(), drive.len());
    for key in drive.keys() {
        assert!(
            drive_props.contains_key(key),
            "drives[].{key} missing from the schema"
        );
    }
    assert_eq!(drive_props["fw"]["maxItems"], 4);
    assert_eq!(drive_props["oldest_ms"]["type"], "integer");
}

#[test]
fn a_health_record_reads_back_into_its_payload() {
    let s = sample(3);
    let json = serde_json::to_vec(&HealthRecord::from(&s)).expect("ser");
    let back: HealthRecord = serde_json::from_slice(&json).expect("de");
    assert_eq!(back, HealthRecord::from(&s));
    assert_eq!(HealthSample::from(&back), s);
    // The right drive comes first, as in the payload.
    assert_eq!(back.drives[0].fet_temp_c, 60.0);
    assert_eq!(back.drives[1].fet_temp_c, 45.5);
}

#[test]
fn non_finite_health_values_read_back_as_nan() {
    let mut s = sample(0);
    s.battery_v = f32::NAN;
    s.drives[1].motor_temp_c = f32::INFINITY;
    let json = serde_json::to_string(&HealthRecord::from(&s)).expect("ser");
    assert!(json.contains(r#""battery_v":null"#), "{json}");
    let back: HealthRecord = serde_json::from_str(&json).expect("de");
    assert!(back.battery_v.is_nan());
    assert!(back.drives[1].motor_temp_c.is_nan());
    assert_eq!(back.drives[0].motor_temp_c, 70.0);
}

#[test]
fn firmware_is_known_once_the_drive_answered() {
    let mut r = HealthRecord::from(&sample(0));
    assert_eq!(r.drives[0].firmware().as_deref(), Some("0.6.11"));
    r.drives[0].fw = [0, 6, 11, 1];
    assert_eq!(r.drives[0].firmware().as_deref(), Some("0.6.11-dev"));
    r.drives[0].fw = [0; 4];
    assert_eq!(r.drives[0].firmware(), None);
}

#[test]
fn health_rows_are_in_time_order_in_plot_units_without_unknown_telemetry() {
    let mut late = sample(2);
    late.drives[1] = DriveHealth {
        oldest_ms: u32::MAX,
        torque_command_nm: -0.25,
        derate: 1.0,
        ..Default::default()
    };
    let records: Vec<HealthRecord> = [late, sample(0), sample(1)]
        .iter()
        .map(HealthRecord::from)
        .collect();
    let rows = health_rows(&records);
    assert_eq!(rows.len(), 3);
    let t: Vec<f64> = rows.iter().map(|r| r.t).collect();
    assert_eq!(t, [0.0, 0.025, 0.05]);
    let first = rows[0];
    assert_eq!(first.battery_v, 23.75);
    assert_eq!(first.soc_pct, 62.5);
    assert_eq!(first.derate_pct, [50.0, 50.0]);
    assert_eq!(first.fet_temp_c, [60.0, 45.5]);
    assert_eq!(first.motor_temp_c, [70.0, 55.5]);
    assert_eq!(first.torque_estimate_nm[0], f64::from(0.09f32));
    assert_eq!(
        (first.battery_level, first.thermal_level, first.level),
        (1, 2, 3)
    );
    // The left drive's telemetry never arrived in the last sample: left out, not plotted as 0;
    // what the daemon decided is still there, and the battery is judged by the right drive.
    let last = rows[2];
    assert!(last.fet_temp_c[1].is_nan() && last.motor_temp_c[1].is_nan());
    assert!(last.torque_estimate_nm[1].is_nan());
    assert_eq!(last.torque_command_nm[1], -0.25);
    assert_eq!(last.derate_pct[1], 100.0);
    assert_eq!(last.battery_v, 23.75);
    assert_eq!(last.fet_temp_c[0], 60.0);

    // Neither drive's telemetry complete: no battery values either.
    let mut blind = sample(0);
    for d in &mut blind.drives {
        d.oldest_ms = u32::MAX;
    }
    let rows = health_rows(&[HealthRecord::from(&blind)]);
    assert!(rows[0].battery_v.is_nan() && rows[0].soc_pct.is_nan());
    assert!(health_rows(&[]).is_empty());
}
