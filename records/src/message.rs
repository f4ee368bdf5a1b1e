//! The JSON form of every payload, as it is written to MCAP, served live, printed by
//! `balanced-monitor --once --json` and read back by `balanced-log plot`, with the conversion
//! from its payload beside each record.
//!
//! Each record mirrors its `#[repr(C)]` payload field for field; enumerations are given both as
//! their wire code and their name (`mode` and `mode_name`), so plots use the code and humans the
//! name. Non-finite floats are written as `null` (JSON has no NaN) and read back as NaN. Each
//! record derives its JSON schema ([`schemars::JsonSchema`]) from the same definition, field
//! docs included; see [`crate::schema`].

use ipc_types::{
    Cause, EventSample, LatencySummary, LeaseState, LoopInput, LoopStatsSample, Mode,
    ObserverSample, StateSample, TruthSample, HISTOGRAM_BUCKETS, NO_VELOCITY_COMMAND,
};
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

/// Deserialisation that reads `null` back as NaN where a float is expected (serde_json writes
/// non-finite floats as `null`).
pub(crate) trait Lenient: Sized {
    fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

impl Lenient for f64 {
    fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Option::<f64>::deserialize(d).map(|v| v.unwrap_or(f64::NAN))
    }
}

impl Lenient for f32 {
    fn lenient<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Option::<f32>::deserialize(d).map(|v| v.unwrap_or(f32::NAN))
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

pub(crate) fn lenient<'de, D: Deserializer<'de>, T: Lenient>(d: D) -> Result<T, D::Error> {
    T::lenient(d)
}

/// `StateSample` as JSON: robot state and controller internals, every control period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.StateSample.v3")]
pub struct StateRecord {
    /// Control period counter since the daemon started
    pub seq: u64,
    /// CLOCK_MONOTONIC at the start of the period, ns
    pub t_ns: u64,
    /// Safety mode code (0 Init, 1 Arming, 2 Running, 3 Fault, 4 Disarmed, 5 Stopping)
    pub mode: u8,
    /// Safety mode name
    pub mode_name: String,
    /// Cause code of the last transition
    pub cause: u8,
    /// Cause name of the last transition
    pub cause_name: String,
    /// A wheel torque hit its limit this period
    pub saturated: bool,
    /// Loop input code of this period (0 None, 1 Arm, 2 Disarm, 3 EStop, 4 SetVelocity, 5 Stop)
    pub input: u8,
    /// Loop input name
    pub input_name: String,
    /// The CAN controller was bus-off this period
    pub bus_off: bool,
    /// Bus errors counted since the previous period (saturating)
    pub bus_errors: u16,
    /// Time since the reference started, s
    #[serde(deserialize_with = "lenient")]
    pub t_ref: f64,
    /// Odometry X, m
    #[serde(deserialize_with = "lenient")]
    pub x_world: f64,
    /// Odometry Y, m
    #[serde(deserialize_with = "lenient")]
    pub y_world: f64,
    /// Yaw δ, rad
    #[serde(deserialize_with = "lenient")]
    pub delta: f64,
    /// Forward speed v, m/s
    #[serde(deserialize_with = "lenient")]
    pub v: f64,
    /// Pitch θ, rad (positive leaning forward)
    #[serde(deserialize_with = "lenient")]
    pub theta: f64,
    /// Pitch rate, rad/s
    #[serde(deserialize_with = "lenient")]
    pub theta_dot: f64,
    /// Yaw rate ω, rad/s
    #[serde(deserialize_with = "lenient")]
    pub omega: f64,
    /// Reference X, m
    #[serde(deserialize_with = "lenient")]
    pub x_ref: f64,
    /// Reference Y, m
    #[serde(deserialize_with = "lenient")]
    pub y_ref: f64,
    /// Reference yaw, rad
    #[serde(deserialize_with = "lenient")]
    pub delta_ref: f64,
    /// Reference speed v_r, m/s
    #[serde(deserialize_with = "lenient")]
    pub v_ref: f64,
    /// Reference yaw rate ω_r, rad/s
    #[serde(deserialize_with = "lenient")]
    pub omega_ref: f64,
    /// Pose error x_e, m
    #[serde(deserialize_with = "lenient")]
    pub x_e: f64,
    /// Pose error y_e, m
    #[serde(deserialize_with = "lenient")]
    pub y_e: f64,
    /// Pose error δ_e, rad
    #[serde(deserialize_with = "lenient")]
    pub delta_e: f64,
    /// Commanded speed v_c, m/s
    #[serde(deserialize_with = "lenient")]
    pub v_c: f64,
    /// Commanded yaw rate ω_c, rad/s
    #[serde(deserialize_with = "lenient")]
    pub omega_c: f64,
    /// dv_c/dt, m/s²
    #[serde(deserialize_with = "lenient")]
    pub vc_dot: f64,
    /// dω_c/dt, rad/s²
    #[serde(deserialize_with = "lenient")]
    pub omega_c_dot: f64,
    /// Sliding surface σ (31)
    #[serde(deserialize_with = "lenient")]
    pub sigma: f64,
    /// Sliding surface s (37)
    #[serde(deserialize_with = "lenient")]
    pub s: f64,
    /// Applied Cθ, N·m
    #[serde(deserialize_with = "lenient")]
    pub c_theta: f64,
    /// Applied Cδ, N·m
    #[serde(deserialize_with = "lenient")]
    pub c_delta: f64,
    /// Right wheel torque sent, N·m
    #[serde(deserialize_with = "lenient")]
    pub tau_right: f64,
    /// Left wheel torque sent, N·m
    #[serde(deserialize_with = "lenient")]
    pub tau_left: f64,
    /// This period's wake-up latency, ns
    #[schemars(range(max = u32::MAX))]
    pub wake_latency_ns: u32,
    /// This period's compute time (wake-up to torque frames written), ns
    #[schemars(range(max = u32::MAX))]
    pub compute_ns: u32,
    /// Newest sensor frame to torque write, ns (4294967295: no sensor frame this period)
    #[schemars(range(max = u32::MAX))]
    pub sense_to_act_ns: u32,
    /// Deadlines skipped before this period
    #[schemars(range(max = u32::MAX))]
    pub missed_periods: u32,
    /// Speed of a SetVelocity input this period, m/s (0 otherwise)
    #[serde(deserialize_with = "lenient")]
    pub input_v: f64,
    /// Yaw rate of a SetVelocity input this period, rad/s (0 otherwise)
    #[serde(deserialize_with = "lenient")]
    pub input_omega: f64,
    /// Velocity lease code after this period (0 None, 1 Held, 2 Expired); 0 in recordings
    /// from before the lease
    #[serde(default)]
    pub lease: u8,
    /// Velocity lease name
    #[serde(default = "lease_none")]
    pub lease_name: String,
    /// Time since the last accepted velocity command, µs (4294967295: none since arming)
    #[serde(default = "no_velocity_command")]
    #[schemars(range(max = u32::MAX))]
    pub lease_age_us: u32,
    /// The configured velocity lease, ms (0 in recordings from before the lease)
    #[serde(default)]
    #[schemars(range(max = u32::MAX))]
    pub lease_ms: u32,
}

fn lease_none() -> String {
    LeaseState::None.name().to_string()
}

fn no_velocity_command() -> u32 {
    NO_VELOCITY_COMMAND
}

/// `ObserverSample` as JSON: disturbance observer estimates, every control period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.ObserverSample.v1")]
pub struct ObserverRecord {
    /// Control period counter (same as the state sample of that period)
    pub seq: u64,
    /// CLOCK_MONOTONIC, ns
    pub t_ns: u64,
    /// Estimated disturbance (d̂1 m/s², d̂2 rad/s², d̂3 rad/s²)
    #[serde(deserialize_with = "lenient")]
    pub d_hat: [f64; 3],
    /// Estimated disturbance derivative
    #[serde(deserialize_with = "lenient")]
    pub d_dot_hat: [f64; 3],
}

/// `LatencySummary` as JSON, with its percentiles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.LatencySummary.v1")]
pub struct LatencyRecord {
    /// Number of measurements
    pub count: u64,
    /// Smallest, ns
    pub min_ns: u64,
    /// Mean, ns
    pub mean_ns: u64,
    /// Largest, ns
    pub max_ns: u64,
    /// Upper edge of the histogram bucket holding the median (capped at max_ns), ns
    pub p50_ns: u64,
    /// Upper edge of the histogram bucket holding the 99th percentile (capped at max_ns), ns
    pub p99_ns: u64,
    /// Upper edge of the histogram bucket holding the 99.9th percentile (capped at max_ns), ns
    pub p999_ns: u64,
    /// Counts per bucket, log-linear with 8 per octave: bucket 0 below 1024 ns, bucket 1 + 8·o + s from (8 + s)·2^(7 + o) ns, the last from 2^27 ns
    #[schemars(length(equal = HISTOGRAM_BUCKETS))]
    pub histogram: Vec<u64>,
}

/// `LoopStatsSample` as JSON: control loop statistics, a few times a second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.LoopStatsSample.v1")]
pub struct LoopStatsRecord {
    /// Publication counter
    pub seq: u64,
    /// CLOCK_MONOTONIC, ns
    pub t_ns: u64,
    /// Control period, ns
    pub period_ns: u64,
    /// Cycles run
    pub cycles: u64,
    /// Periods missed
    pub overruns: u64,
    /// Wake-up latency (actual wake-up minus deadline)
    pub wakeup: LatencyRecord,
    /// Compute time (frames in to torques out)
    pub compute: LatencyRecord,
    /// Last sensor frame received to torque frames written
    pub sense_to_act: LatencyRecord,
    /// CAN frames received
    pub frames_in: u64,
    /// CAN frames sent
    pub frames_out: u64,
    /// Bus errors
    pub bus_errors: u64,
    /// Frames dropped
    pub drops: u64,
    /// Writes refused with ENOBUFS
    pub enobufs: u64,
    /// Frames that did not decode
    pub decode_errors: u64,
    /// Sensor staleness events
    pub stale_events: u64,
}

/// `EventSample` as JSON: a safety state transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.EventSample.v1")]
pub struct EventRecord {
    /// Event counter
    pub seq: u64,
    /// CLOCK_MONOTONIC, ns
    pub t_ns: u64,
    /// Mode code before
    pub from: u8,
    /// Mode name before
    pub from_name: String,
    /// Mode code after
    pub to: u8,
    /// Mode name after
    pub to_name: String,
    /// Cause code
    pub cause: u8,
    /// Cause name
    pub cause_name: String,
    /// The cause in words
    pub detail: String,
}

/// `TruthSample` as JSON: the simulator's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "balanced.TruthSample.v1")]
pub struct TruthRecord {
    /// Simulator publication counter
    pub seq: u64,
    /// CLOCK_MONOTONIC, ns
    pub t_ns: u64,
    /// Simulated time, s
    #[serde(deserialize_with = "lenient")]
    pub t_sim: f64,
    /// True displacement, m
    #[serde(deserialize_with = "lenient")]
    pub x: f64,
    /// True speed, m/s
    #[serde(deserialize_with = "lenient")]
    pub v: f64,
    /// True pitch, rad
    #[serde(deserialize_with = "lenient")]
    pub theta: f64,
    /// True pitch rate, rad/s
    #[serde(deserialize_with = "lenient")]
    pub theta_dot: f64,
    /// True yaw, rad
    #[serde(deserialize_with = "lenient")]
    pub delta: f64,
    /// True yaw rate, rad/s
    #[serde(deserialize_with = "lenient")]
    pub omega: f64,
    /// True X, m
    #[serde(deserialize_with = "lenient")]
    pub x_world: f64,
    /// True Y, m
    #[serde(deserialize_with = "lenient")]
    pub y_world: f64,
    /// True disturbance (d1, d2, d3)
    #[serde(deserialize_with = "lenient")]
    pub d: [f64; 3],
    /// Right wheel torque the plant applies, N·m
    #[serde(deserialize_with = "lenient")]
    pub tau_right: f64,
    /// Left wheel torque the plant applies, N·m
    #[serde(deserialize_with = "lenient")]
    pub tau_left: f64,
}

/// The name of a mode code, or `unknown(N)`.
pub fn mode_name(code: u8) -> String {
    Mode::try_from(code)
        .map(|m| m.name().to_string())
        .unwrap_or_else(|_| format!("unknown({code})"))
}

/// The name of a loop input code, or `unknown(N)`.
pub fn input_name(code: u8) -> String {
    LoopInput::try_from(code)
        .map(|c| c.name().to_string())
        .unwrap_or_else(|_| format!("unknown({code})"))
}

/// The name of a lease state code, or `unknown(N)`.
pub fn lease_name(code: u8) -> String {
    LeaseState::try_from(code)
        .map(|c| c.name().to_string())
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
            input: s.input,
            input_name: input_name(s.input),
            bus_off: s.bus_off != 0,
            bus_errors: s.bus_errors,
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
            input_v: s.input_v,
            input_omega: s.input_omega,
            lease: s.lease,
            lease_name: lease_name(s.lease),
            lease_age_us: s.lease_age_us,
            lease_ms: s.lease_ms,
        }
    }
}

/// A recorded state read back into its payload (the names are dropped: the codes carry them).
impl From<&StateRecord> for StateSample {
    fn from(r: &StateRecord) -> Self {
        Self {
            seq: r.seq,
            t_ns: r.t_ns,
            mode: r.mode,
            cause: r.cause,
            saturated: u8::from(r.saturated),
            input: r.input,
            bus_off: u8::from(r.bus_off),
            lease: r.lease,
            bus_errors: r.bus_errors,
            t_ref: r.t_ref,
            x_world: r.x_world,
            y_world: r.y_world,
            delta: r.delta,
            v: r.v,
            theta: r.theta,
            theta_dot: r.theta_dot,
            omega: r.omega,
            x_ref: r.x_ref,
            y_ref: r.y_ref,
            delta_ref: r.delta_ref,
            v_ref: r.v_ref,
            omega_ref: r.omega_ref,
            x_e: r.x_e,
            y_e: r.y_e,
            delta_e: r.delta_e,
            v_c: r.v_c,
            omega_c: r.omega_c,
            vc_dot: r.vc_dot,
            omega_c_dot: r.omega_c_dot,
            sigma: r.sigma,
            s: r.s,
            c_theta: r.c_theta,
            c_delta: r.c_delta,
            tau_right: r.tau_right,
            tau_left: r.tau_left,
            wake_latency_ns: r.wake_latency_ns,
            compute_ns: r.compute_ns,
            sense_to_act_ns: r.sense_to_act_ns,
            missed_periods: r.missed_periods,
            input_v: r.input_v,
            input_omega: r.input_omega,
            lease_age_us: r.lease_age_us,
            lease_ms: r.lease_ms,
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
