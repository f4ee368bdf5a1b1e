//! The JSON records: their conversions from the payloads, their schemas, their round trip.

use ipc_types::{
    Cause, LatencySummary, LoopInput, Mode, ObserverSample, StateSample, TruthSample,
    HISTOGRAM_BUCKETS, HISTOGRAM_UPPER_NS,
};
use records::{
    mode_name, LatencyRecord, LoopStatsRecord, ObserverRecord, StateRecord, TruthRecord,
};

#[test]
fn latency_records_carry_the_histogram_and_its_percentiles() {
    let mut histogram = [0; HISTOGRAM_BUCKETS];
    histogram[ipc_types::histogram_bucket(7_000)] = 990;
    histogram[ipc_types::histogram_bucket(30_000)] = 9;
    histogram[ipc_types::histogram_bucket(1_500_000)] = 1;
    let s = LatencySummary {
        count: 1000,
        min_ns: 6_500,
        mean_ns: 8_000,
        max_ns: 1_500_000,
        histogram,
    };
    let r = LatencyRecord::from(&s);
    let upper = |ns| HISTOGRAM_UPPER_NS[ipc_types::histogram_bucket(ns)];
    assert_eq!(r.p50_ns, upper(7_000));
    assert_eq!(r.p99_ns, upper(7_000));
    assert_eq!(r.p999_ns, upper(30_000));
    assert_eq!(r.histogram, histogram.to_vec());
    let empty = LatencyRecord::from(&LatencySummary::default());
    assert_eq!((empty.p50_ns, empty.p99_ns, empty.p999_ns), (0, 0, 0));
}

#[test]
fn enums_travel_as_code_and_name() {
    let s = StateSample {
        mode: Mode::Fault.code(),
        cause: Cause::Tilt.code(),
        ..Default::default()
    };
    let r = StateRecord::from(&s);
    assert_eq!((r.mode, r.mode_name.as_str()), (3, "Fault"));
    assert_eq!((r.cause, r.cause_name.as_str()), (2, "Tilt"));
    assert_eq!(mode_name(200), "unknown(200)");
}

#[test]
fn schema_lists_every_serialised_field_with_its_type() {
    let schema = records::schema::<StateRecord>();
    let props = schema["properties"].as_object().expect("properties");
    let value = serde_json::to_value(StateRecord::from(&StateSample::default())).expect("json");
    let fields = value.as_object().expect("object");
    assert_eq!(props.len(), fields.len());
    for key in fields.keys() {
        assert!(props.contains_key(key), "{key} missing from the schema");
    }
    assert_eq!(props["theta"]["type"], "number");
    assert_eq!(props["mode"]["type"], "integer");
    assert_eq!(props["mode_name"]["type"], "string");
    let stats = records::schema::<LoopStatsRecord>();
    assert_eq!(stats["properties"]["wakeup"]["type"], "object");
    assert_eq!(
        stats["properties"]["wakeup"]["properties"]["histogram"]["maxItems"],
        HISTOGRAM_BUCKETS
    );
}

#[test]
fn records_round_trip_through_json() {
    let t = TruthSample {
        seq: 7,
        d: [0.1, -0.2, 0.3],
        ..Default::default()
    };
    let r = TruthRecord::from(&t);
    let back: TruthRecord =
        serde_json::from_slice(&serde_json::to_vec(&r).expect("ser")).expect("de");
    assert_eq!(back, r);
}

#[test]
fn non_finite_floats_read_back_as_nan() {
    let s = StateSample {
        theta: f64::NAN,
        ..Default::default()
    };
    let json = serde_json::to_vec(&StateRecord::from(&s)).expect("ser");
    let back: StateRecord = serde_json::from_slice(&json).expect("de");
    assert!(back.theta.is_nan());
    let o = ObserverSample {
        d_hat: [f64::INFINITY, 1.0, 2.0],
        ..Default::default()
    };
    let json = serde_json::to_vec(&ObserverRecord::from(&o)).expect("ser");
    let back: ObserverRecord = serde_json::from_slice(&json).expect("de");
    assert!(back.d_hat[0].is_nan());
    assert_eq!(back.d_hat[1], 1.0);
}

#[test]
fn a_state_record_reads_back_into_its_payload() {
    let s = StateSample {
        seq: 9,
        input: LoopInput::SetVelocity.code(),
        input_v: 0.3,
        input_omega: -0.2,
        bus_off: 1,
        bus_errors: 7,
        theta: 0.1 + 0.2,
        ..Default::default()
    };
    let record = StateRecord::from(&s);
    assert_eq!(record.input_name, "SetVelocity");
    let json = serde_json::to_vec(&record).expect("ser");
    let back: StateRecord = serde_json::from_slice(&json).expect("de");
    assert_eq!(StateSample::from(&back), s);
}
