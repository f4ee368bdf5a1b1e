//! The summary of an offline run, computed from its rows.

use serde::Serialize;

use records::TraceRow;

/// Summary of a run; the contents of `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub fell: bool,
    pub fell_at_s: Option<f64>,
    pub max_abs_theta: f64,
    pub x_e_rms_last10: f64,
    pub y_e_rms_last10: f64,
    pub delta_e_rms_last10: f64,
    pub x_e_final: f64,
    pub y_e_final: f64,
    pub delta_e_final: f64,
    pub d_err_max_last10: [f64; 3],
    pub c_theta_max: f64,
    pub c_delta_max: f64,
    pub chattering_index: f64,
    /// Largest |τ| either wheel was sent, N·m.
    pub tau_wheel_max: f64,
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

impl Metrics {
    /// Metrics of a run from its rows; "last 10 s" is the last 10 s that were run.
    pub fn from_rows(rows: &[TraceRow], fell_at: Option<f64>) -> Self {
        let t_end = rows.last().map_or(0.0, |r| r.t);
        let last10 = || rows.iter().filter(move |r| r.t >= t_end - 10.0);
        let max_abs =
            |f: fn(&TraceRow) -> f64| rows.iter().map(f).map(f64::abs).fold(0.0, f64::max);
        let mut d_err = [0.0f64; 3];
        for r in last10() {
            d_err[0] = d_err[0].max((r.d1 - r.d1_hat).abs());
            d_err[1] = d_err[1].max((r.d2 - r.d2_hat).abs());
            d_err[2] = d_err[2].max((r.d3 - r.d3_hat).abs());
        }
        let chattering_index = if rows.len() > 1 {
            rows.windows(2)
                .map(|w| (w[1].c_theta - w[0].c_theta).abs())
                .sum::<f64>()
                / (rows.len() - 1) as f64
        } else {
            0.0
        };
        let last = rows.last().copied().unwrap_or_default();
        Self {
            fell: fell_at.is_some(),
            fell_at_s: fell_at,
            max_abs_theta: max_abs(|r| r.theta),
            x_e_rms_last10: rms(last10().map(|r| r.x_e)),
            y_e_rms_last10: rms(last10().map(|r| r.y_e)),
            delta_e_rms_last10: rms(last10().map(|r| r.delta_e)),
            x_e_final: last.x_e,
            y_e_final: last.y_e,
            delta_e_final: last.delta_e,
            d_err_max_last10: d_err,
            c_theta_max: max_abs(|r| r.c_theta),
            c_delta_max: max_abs(|r| r.c_delta),
            chattering_index,
            tau_wheel_max: max_abs(|r| r.tau_right).max(max_abs(|r| r.tau_left)),
        }
    }
}
