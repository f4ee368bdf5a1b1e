//! The row an offline run writes per control period.

use serde::Serialize;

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
