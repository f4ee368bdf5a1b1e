//! The CSV row of `balanced-log --csv`: one state record per row, joined with the observer
//! record of the same control period and the newest ground-truth record taken no later than it.

use serde::Serialize;

use crate::{ObserverRecord, StateRecord, TruthRecord};

/// The CSV columns: a state sample joined with the observer sample of the same control period
/// and the newest ground-truth sample taken no later than it. Empty cells where there is
/// nothing to join.
#[derive(Debug, Serialize)]
pub struct CsvRow {
    /// Seconds since the first recorded state sample.
    pub t: f64,
    pub t_ns: u64,
    pub seq: u64,
    pub mode: u8,
    pub mode_name: String,
    pub cause: u8,
    pub cause_name: String,
    /// 1 when a wheel torque hit its limit this period, else 0.
    pub saturated: u8,
    pub t_ref: f64,
    pub x_world: f64,
    pub y_world: f64,
    pub delta: f64,
    pub x_ref: f64,
    pub y_ref: f64,
    pub delta_ref: f64,
    pub x_e: f64,
    pub y_e: f64,
    pub delta_e: f64,
    pub v: f64,
    pub theta: f64,
    pub theta_dot: f64,
    pub omega: f64,
    pub v_ref: f64,
    pub omega_ref: f64,
    pub v_c: f64,
    pub omega_c: f64,
    pub vc_dot: f64,
    pub omega_c_dot: f64,
    pub sigma: f64,
    pub s: f64,
    pub c_theta: f64,
    pub c_delta: f64,
    pub tau_right: f64,
    pub tau_left: f64,
    pub d1_hat: Option<f64>,
    pub d2_hat: Option<f64>,
    pub d3_hat: Option<f64>,
    pub d1_dot_hat: Option<f64>,
    pub d2_dot_hat: Option<f64>,
    pub d3_dot_hat: Option<f64>,
    /// Sequence number of the joined observer sample (equal to `seq` unless it was lost).
    pub observer_seq: Option<u64>,
    pub d1: Option<f64>,
    pub d2: Option<f64>,
    pub d3: Option<f64>,
    pub d1_err: Option<f64>,
    pub d2_err: Option<f64>,
    pub d3_err: Option<f64>,
    pub theta_true: Option<f64>,
    pub x_world_true: Option<f64>,
    pub y_world_true: Option<f64>,
    pub truth_t_ns: Option<u64>,
    /// The velocity lease after this period (`None`, `Held`, `Expired`) and the time since the
    /// last velocity command, µs (4294967295: none since arming).
    pub lease_name: String,
    pub lease_age_us: u32,
}

impl CsvRow {
    /// The row of `s`, `t` counting from `t0_ns` (the first recorded state sample), with the
    /// observer estimate and the true disturbance where they were joined (empty cells where not).
    pub fn join(
        t0_ns: u64,
        s: StateRecord,
        observer: Option<&ObserverRecord>,
        truth: Option<&TruthRecord>,
    ) -> Self {
        let d_hat = observer.map(|o| o.d_hat);
        let d_dot_hat = observer.map(|o| o.d_dot_hat);
        let d = truth.map(|t| t.d);
        let err = |i: usize| match (d, d_hat) {
            (Some(d), Some(h)) => Some(d[i] - h[i]),
            _ => None,
        };
        Self {
            t: s.t_ns.saturating_sub(t0_ns) as f64 * 1e-9,
            t_ns: s.t_ns,
            seq: s.seq,
            mode: s.mode,
            mode_name: s.mode_name,
            cause: s.cause,
            cause_name: s.cause_name,
            saturated: u8::from(s.saturated),
            t_ref: s.t_ref,
            x_world: s.x_world,
            y_world: s.y_world,
            delta: s.delta,
            x_ref: s.x_ref,
            y_ref: s.y_ref,
            delta_ref: s.delta_ref,
            x_e: s.x_e,
            y_e: s.y_e,
            delta_e: s.delta_e,
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
            v_ref: s.v_ref,
            omega_ref: s.omega_ref,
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
            d1_hat: d_hat.map(|d| d[0]),
            d2_hat: d_hat.map(|d| d[1]),
            d3_hat: d_hat.map(|d| d[2]),
            d1_dot_hat: d_dot_hat.map(|d| d[0]),
            d2_dot_hat: d_dot_hat.map(|d| d[1]),
            d3_dot_hat: d_dot_hat.map(|d| d[2]),
            observer_seq: observer.map(|o| o.seq),
            d1: d.map(|d| d[0]),
            d2: d.map(|d| d[1]),
            d3: d.map(|d| d[2]),
            d1_err: err(0),
            d2_err: err(1),
            d3_err: err(2),
            theta_true: truth.map(|t| t.theta),
            x_world_true: truth.map(|t| t.x_world),
            y_world_true: truth.map(|t| t.y_world),
            truth_t_ns: truth.map(|t| t.t_ns),
            lease_name: s.lease_name,
            lease_age_us: s.lease_age_us,
        }
    }
}
