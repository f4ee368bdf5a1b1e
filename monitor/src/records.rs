//! The JSON form of every payload, as it is written to MCAP, served live, printed by
//! `balanced-monitor --once --json` and read back by `balanced-log plot`.
//!
//! Each record mirrors its `#[repr(C)]` payload field for field; enumerations are given both as
//! their wire code and their name (`mode` and `mode_name`), so plots use the code and humans the
//! name. Non-finite floats are written as `null` (JSON has no NaN). Each record type also
//! describes itself as a JSON schema ([`JsonSchema`]), which is stored in the MCAP file with
//! `schemaEncoding = "jsonschema"`.

use ipc_types::{
    Cause, EventSample, LatencySummary, LoopStatsSample, Mode, ObserverSample, StateSample, Topic,
    TruthSample, HISTOGRAM_BUCKETS,
};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{json, Value};

/// A type that can describe itself as a JSON schema (draft 2020-12 subset: objects, numbers,
/// integers, booleans, strings, fixed-length arrays).
pub trait JsonSchema {
    fn json_schema() -> Value;
}

impl JsonSchema for f64 {
    fn json_schema() -> Value {
        json!({ "type": "number" })
    }
}

impl JsonSchema for u64 {
    fn json_schema() -> Value {
        json!({ "type": "integer", "minimum": 0 })
    }
}

impl JsonSchema for u8 {
    fn json_schema() -> Value {
        json!({ "type": "integer", "minimum": 0, "maximum": 255 })
    }
}

impl JsonSchema for bool {
    fn json_schema() -> Value {
        json!({ "type": "boolean" })
    }
}

impl JsonSchema for String {
    fn json_schema() -> Value {
        json!({ "type": "string" })
    }
}

impl JsonSchema for u32 {
    fn json_schema() -> Value {
        json!({ "type": "integer", "minimum": 0, "maximum": u32::MAX })
    }
}

/// A histogram: one count per bucket of [`ipc_types::HISTOGRAM_UPPER_NS`].
impl JsonSchema for Vec<u64> {
    fn json_schema() -> Value {
        json!({
            "type": "array",
            "items": u64::json_schema(),
            "minItems": HISTOGRAM_BUCKETS,
            "maxItems": HISTOGRAM_BUCKETS
        })
    }
}

impl<T: JsonSchema, const N: usize> JsonSchema for [T; N] {
    fn json_schema() -> Value {
        json!({ "type": "array", "items": T::json_schema(), "minItems": N, "maxItems": N })
    }
}

/// Deserialisation that reads `null` back as NaN where a float is expected (serde_json writes
/// non-finite floats as `null`).
pub trait Lenient: Sized {
    fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

impl Lenient for f64 {
    fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Option::<f64>::deserialize(d).map(|v| v.unwrap_or(f64::NAN))
    }
}

impl<const N: usize> Lenient for [f64; N]
where
    [Option<f64>; N]: for<'a> Deserialize<'a>,
{
    fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        <[Option<f64>; N]>::deserialize(d).map(|a| a.map(|v| v.unwrap_or(f64::NAN)))
    }
}

macro_rules! plain_lenient {
    ($($t:ty),*) => {$(
        impl Lenient for $t {
            fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                <$t>::deserialize(d)
            }
        }
    )*};
}

plain_lenient!(u64, u32, u8, bool, String, Vec<u64>, LatencyRecord);

fn lenient<'de, D: Deserializer<'de>, T: Lenient>(d: D) -> Result<T, D::Error> {
    T::lenient(d)
}

/// Defines a record struct whose JSON schema lists its fields with their doc comments.
macro_rules! record {
    (
        $(#[$m:meta])*
        $name:ident = $title:literal {
            $( #[doc = $doc:literal] $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$m])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub struct $name {
            $(
                #[doc = $doc]
                #[serde(deserialize_with = "lenient")]
                pub $field: $ty,
            )*
        }

        impl JsonSchema for $name {
            fn json_schema() -> Value {
                let mut properties = serde_json::Map::new();
                $(
                    let mut schema = <$ty as JsonSchema>::json_schema();
                    if let Some(obj) = schema.as_object_mut() {
                        obj.insert("description".into(), Value::String($doc.trim().to_string()));
                    }
                    properties.insert(stringify!($field).into(), schema);
                )*
                json!({
                    "title": $title,
                    "type": "object",
                    "properties": Value::Object(properties),
                    "required": [ $( stringify!($field) ),* ],
                })
            }
        }
    };
}

record! {
    /// [`StateSample`]: robot state and controller internals, every control period.
    StateRecord = "balanced.StateSample.v2" {
        /// Control period counter since the daemon started
        seq: u64,
        /// CLOCK_MONOTONIC at the start of the period, ns
        t_ns: u64,
        /// Safety mode code (0 Init, 1 Arming, 2 Running, 3 Fault, 4 Disarmed, 5 Stopping)
        mode: u8,
        /// Safety mode name
        mode_name: String,
        /// Cause code of the last transition
        cause: u8,
        /// Cause name of the last transition
        cause_name: String,
        /// A wheel torque hit its limit this period
        saturated: bool,
        /// Time since the reference started, s
        t_ref: f64,
        /// Odometry X, m
        x_world: f64,
        /// Odometry Y, m
        y_world: f64,
        /// Yaw δ, rad
        delta: f64,
        /// Forward speed v, m/s
        v: f64,
        /// Pitch θ, rad (positive leaning forward)
        theta: f64,
        /// Pitch rate, rad/s
        theta_dot: f64,
        /// Yaw rate ω, rad/s
        omega: f64,
        /// Reference X, m
        x_ref: f64,
        /// Reference Y, m
        y_ref: f64,
        /// Reference yaw, rad
        delta_ref: f64,
        /// Reference speed v_r, m/s
        v_ref: f64,
        /// Reference yaw rate ω_r, rad/s
        omega_ref: f64,
        /// Pose error x_e, m
        x_e: f64,
        /// Pose error y_e, m
        y_e: f64,
        /// Pose error δ_e, rad
        delta_e: f64,
        /// Commanded speed v_c, m/s
        v_c: f64,
        /// Commanded yaw rate ω_c, rad/s
        omega_c: f64,
        /// dv_c/dt, m/s²
        vc_dot: f64,
        /// dω_c/dt, rad/s²
        omega_c_dot: f64,
        /// Sliding surface σ (31)
        sigma: f64,
        /// Sliding surface s (37)
        s: f64,
        /// Applied Cθ, N·m
        c_theta: f64,
        /// Applied Cδ, N·m
        c_delta: f64,
        /// Right wheel torque sent, N·m
        tau_right: f64,
        /// Left wheel torque sent, N·m
        tau_left: f64,
        /// This period's wake-up latency, ns
        wake_latency_ns: u32,
        /// This period's compute time (wake-up to torque frames written), ns
        compute_ns: u32,
        /// Newest sensor frame to torque write, ns (4294967295: no sensor frame this period)
        sense_to_act_ns: u32,
        /// Deadlines skipped before this period
        missed_periods: u32,
    }
}

record! {
    /// [`ObserverSample`]: disturbance observer estimates, every control period.
    ObserverRecord = "balanced.ObserverSample.v1" {
        /// Control period counter (same as the state sample of that period)
        seq: u64,
        /// CLOCK_MONOTONIC, ns
        t_ns: u64,
        /// Estimated disturbance (d̂1 m/s², d̂2 rad/s², d̂3 rad/s²)
        d_hat: [f64; 3],
        /// Estimated disturbance derivative
        d_dot_hat: [f64; 3],
    }
}

record! {
    /// [`LatencySummary`] with an approximate 99th percentile.
    LatencyRecord = "balanced.LatencySummary.v1" {
        /// Number of measurements
        count: u64,
        /// Smallest, ns
        min_ns: u64,
        /// Mean, ns
        mean_ns: u64,
        /// Largest, ns
        max_ns: u64,
        /// Upper edge of the histogram bucket holding the median (capped at max_ns), ns
        p50_ns: u64,
        /// Upper edge of the histogram bucket holding the 99th percentile (capped at max_ns), ns
        p99_ns: u64,
        /// Upper edge of the histogram bucket holding the 99.9th percentile (capped at max_ns), ns
        p999_ns: u64,
        /// Counts per bucket, log-linear with 8 per octave: bucket 0 below 1024 ns, bucket 1 + 8·o + s from (8 + s)·2^(7 + o) ns, the last from 2^27 ns
        histogram: Vec<u64>,
    }
}

record! {
    /// [`LoopStatsSample`]: control loop statistics, a few times a second.
    LoopStatsRecord = "balanced.LoopStatsSample.v1" {
        /// Publication counter
        seq: u64,
        /// CLOCK_MONOTONIC, ns
        t_ns: u64,
        /// Control period, ns
        period_ns: u64,
        /// Cycles run
        cycles: u64,
        /// Periods missed
        overruns: u64,
        /// Wake-up latency (actual wake-up minus deadline)
        wakeup: LatencyRecord,
        /// Compute time (frames in to torques out)
        compute: LatencyRecord,
        /// Last sensor frame received to torque frames written
        sense_to_act: LatencyRecord,
        /// CAN frames received
        frames_in: u64,
        /// CAN frames sent
        frames_out: u64,
        /// Bus errors
        bus_errors: u64,
        /// Frames dropped
        drops: u64,
        /// Writes refused with ENOBUFS
        enobufs: u64,
        /// Frames that did not decode
        decode_errors: u64,
        /// Sensor staleness events
        stale_events: u64,
    }
}

record! {
    /// [`EventSample`]: a safety state transition.
    EventRecord = "balanced.EventSample.v1" {
        /// Event counter
        seq: u64,
        /// CLOCK_MONOTONIC, ns
        t_ns: u64,
        /// Mode code before
        from: u8,
        /// Mode name before
        from_name: String,
        /// Mode code after
        to: u8,
        /// Mode name after
        to_name: String,
        /// Cause code
        cause: u8,
        /// Cause name
        cause_name: String,
        /// The cause in words
        detail: String,
    }
}

record! {
    /// [`TruthSample`]: the simulator's ground truth.
    TruthRecord = "balanced.TruthSample.v1" {
        /// Simulator publication counter
        seq: u64,
        /// CLOCK_MONOTONIC, ns
        t_ns: u64,
        /// Simulated time, s
        t_sim: f64,
        /// True displacement, m
        x: f64,
        /// True speed, m/s
        v: f64,
        /// True pitch, rad
        theta: f64,
        /// True pitch rate, rad/s
        theta_dot: f64,
        /// True yaw, rad
        delta: f64,
        /// True yaw rate, rad/s
        omega: f64,
        /// True X, m
        x_world: f64,
        /// True Y, m
        y_world: f64,
        /// True disturbance (d1, d2, d3)
        d: [f64; 3],
        /// Right wheel torque the plant applies, N·m
        tau_right: f64,
        /// Left wheel torque the plant applies, N·m
        tau_left: f64,
    }
}

/// The name of a mode code, or `unknown(N)`.
pub fn mode_name(code: u8) -> String {
    Mode::try_from(code)
        .map(|m| m.name().to_string())
        .unwrap_or_else(|_| format!("unknown({code})"))
}

/// The name of a cause code, or `unknown(N)`.
pub fn cause_name(code: u8) -> String {
    Cause::try_from(code)
        .map(|c| c.name().to_string())
        .unwrap_or_else(|_| format!("unknown({code})"))
}

impl From<&LatencySummary> for LatencyRecord {
    fn from(s: &LatencySummary) -> Self {
        Self {
            count: s.count,
            min_ns: s.min_ns,
            mean_ns: s.mean_ns,
            max_ns: s.max_ns,
            p50_ns: s.quantile_ns(0.5).unwrap_or(0),
            p99_ns: s.quantile_ns(0.99).unwrap_or(0),
            p999_ns: s.quantile_ns(0.999).unwrap_or(0),
            histogram: s.histogram.to_vec(),
        }
    }
}

impl From<&StateSample> for StateRecord {
    fn from(s: &StateSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            mode: s.mode,
            mode_name: mode_name(s.mode),
            cause: s.cause,
            cause_name: cause_name(s.cause),
            saturated: s.saturated != 0,
            t_ref: s.t_ref,
            x_world: s.x_world,
            y_world: s.y_world,
            delta: s.delta,
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
            x_ref: s.x_ref,
            y_ref: s.y_ref,
            delta_ref: s.delta_ref,
            v_ref: s.v_ref,
            omega_ref: s.omega_ref,
            x_e: s.x_e,
            y_e: s.y_e,
            delta_e: s.delta_e,
            v_c: s.v_c,
            omega_c: s.omega_c,
            vc_dot: s.vc_dot,
            omega_c_dot: s.omega_c_dot,
            sigma: s.sigma,
            s: s.s,
            c_theta: s.c_theta,
            c_delta: s.c_delta,
            tau_right: s.tau_right,
            tau_left: s.tau_left,
            wake_latency_ns: s.wake_latency_ns,
            compute_ns: s.compute_ns,
            sense_to_act_ns: s.sense_to_act_ns,
            missed_periods: s.missed_periods,
        }
    }
}

impl From<&ObserverSample> for ObserverRecord {
    fn from(s: &ObserverSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            d_hat: s.d_hat,
            d_dot_hat: s.d_dot_hat,
        }
    }
}

impl From<&LoopStatsSample> for LoopStatsRecord {
    fn from(s: &LoopStatsSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            period_ns: s.period_ns,
            cycles: s.cycles,
            overruns: s.overruns,
            wakeup: (&s.wakeup).into(),
            compute: (&s.compute).into(),
            sense_to_act: (&s.sense_to_act).into(),
            frames_in: s.frames_in,
            frames_out: s.frames_out,
            bus_errors: s.bus_errors,
            drops: s.drops,
            enobufs: s.enobufs,
            decode_errors: s.decode_errors,
            stale_events: s.stale_events,
        }
    }
}

impl From<&EventSample> for EventRecord {
    fn from(s: &EventSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            from: s.from,
            from_name: mode_name(s.from),
            to: s.to,
            to_name: mode_name(s.to),
            cause: s.cause,
            cause_name: cause_name(s.cause),
            detail: s.detail.as_str().to_string(),
        }
    }
}

impl From<&TruthSample> for TruthRecord {
    fn from(s: &TruthSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            t_sim: s.t_sim,
            x: s.x,
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            delta: s.delta,
            omega: s.omega,
            x_world: s.x_world,
            y_world: s.y_world,
            d: s.d,
            tau_right: s.tau_right,
            tau_left: s.tau_left,
        }
    }
}

/// A payload that is recorded: its JSON record, its sequence number and its timestamp.
pub trait Recorded: Topic {
    type Record: Serialize + JsonSchema + for<'de> Deserialize<'de> + for<'a> From<&'a Self>;
    /// The short name of the service (`state`, `sim/truth`, …), also the last part of the topic.
    const SERVICE: &'static str;
    /// The JSON-schema title, also the MCAP schema name.
    const SCHEMA_NAME: &'static str;
    fn seq(&self) -> u64;
    fn t_ns(&self) -> u64;
    fn record(&self) -> Self::Record {
        Self::Record::from(self)
    }
}

macro_rules! recorded {
    ($t:ty, $r:ty, $service:literal, $schema:literal) => {
        impl Recorded for $t {
            type Record = $r;
            const SERVICE: &'static str = $service;
            const SCHEMA_NAME: &'static str = $schema;
            fn seq(&self) -> u64 {
                self.seq
            }
            fn t_ns(&self) -> u64 {
                self.t_ns
            }
        }
    };
}

recorded!(StateSample, StateRecord, "state", "balanced.StateSample.v1");
recorded!(
    ObserverSample,
    ObserverRecord,
    "observer",
    "balanced.ObserverSample.v1"
);
recorded!(
    LoopStatsSample,
    LoopStatsRecord,
    "loop_stats",
    "balanced.LoopStatsSample.v1"
);
recorded!(
    EventSample,
    EventRecord,
    "events",
    "balanced.EventSample.v1"
);
recorded!(
    TruthSample,
    TruthRecord,
    "sim/truth",
    "balanced.TruthSample.v1"
);

/// The MCAP / live topic of a service: `/{prefix}/{service}`, e.g. `/balanced/state`.
pub fn topic_name(prefix: &str, service: &str) -> String {
    format!("/{prefix}/{service}")
}

/// The schema of `R` as the bytes stored in MCAP.
pub fn schema_bytes<R: JsonSchema>() -> Vec<u8> {
    // A `Value` always serialises.
    serde_json::to_vec(&R::json_schema()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    use ipc_types::HISTOGRAM_UPPER_NS;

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
        let schema = StateRecord::json_schema();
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
        let stats = LoopStatsRecord::json_schema();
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
}
