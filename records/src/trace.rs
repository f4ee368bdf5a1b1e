//! The row of a trace, one per control period (the columns of an offline run's `trace.csv`, what
//! the figures plot), and a recording read back into such rows, so that the figures of a
//! run on the robot are drawn by the same code as those of an offline run.

use serde::Serialize;

use crate::{ObserverRecord, StateRecord, TruthRecord};

/// One control period of a run; the columns of `trace.csv`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TraceRow {
    pub t: f64,
    /// True state; the pose errors are those of the true pose, not of what the controller saw.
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
    pub v_c: f64,
    pub omega_c: f64,
    pub c_theta: f64,
    pub c_delta: f64,
    pub tau_right: f64,
    pub tau_left: f64,
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
    pub d1_hat: f64,
    pub d2_hat: f64,
    pub d3_hat: f64,
}

/// Trace rows for the figures: one per state sample, with the observer estimate of the same
/// control period (or the newest before it) and the newest true disturbance not later than the
/// state sample (NaN without a simulator, which the figures leave out). Only the samples in
/// Running are plotted when there are any (before and after, the reference is not tracked and
/// the torques are zero); `t` counts seconds from the first plotted sample.
pub fn trace_rows(
    states: &[StateRecord],
    observers: &[ObserverRecord],
    truths: &[TruthRecord],
) -> Vec<TraceRow> {
    let running = ipc_types::Mode::Running.code();
    let any_running = states.iter().any(|s| s.mode == running);
    let mut states: Vec<&StateRecord> = states
        .iter()
        .filter(|s| !any_running || s.mode == running)
        .collect();
    states.sort_by_key(|s| s.seq);
    let mut observers: Vec<&ObserverRecord> = observers.iter().collect();
    observers.sort_by_key(|o| o.seq);
    let mut truths: Vec<&TruthRecord> = truths.iter().collect();
    truths.sort_by_key(|t| t.t_ns);

    let t0 = states.first().map(|s| s.t_ns).unwrap_or(0);
    let mut oi = 0;
    let mut ti = 0;
    let mut rows = Vec::with_capacity(states.len());
    for s in states {
        while oi + 1 < observers.len() && observers[oi + 1].seq <= s.seq {
            oi += 1;
        }
        let d_hat = observers
            .get(oi)
            .filter(|o| o.seq <= s.seq)
            .map(|o| o.d_hat)
            .unwrap_or([f64::NAN; 3]);
        while ti + 1 < truths.len() && truths[ti + 1].t_ns <= s.t_ns {
            ti += 1;
        }
        let d = truths
            .get(ti)
            .filter(|t| t.t_ns <= s.t_ns)
            .map(|t| t.d)
            .unwrap_or([f64::NAN; 3]);
        rows.push(TraceRow {
            t: s.t_ns.saturating_sub(t0) as f64 * 1e-9,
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
            v_c: s.v_c,
            omega_c: s.omega_c,
            c_theta: s.c_theta,
            c_delta: s.c_delta,
            tau_right: s.tau_right,
            tau_left: s.tau_left,
            d1: d[0],
            d2: d[1],
            d3: d[2],
            d1_hat: d_hat[0],
            d2_hat: d_hat[1],
            d3_hat: d_hat[2],
        });
    }
    rows
}
