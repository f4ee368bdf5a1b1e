//! Reading a `balanced-log` recording back: its channels, its records, and the
//! [`control::TraceRow`]s that the `figures` crate plots.

use std::path::{Path, PathBuf};

use control::TraceRow;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::records::{
    EventRecord, LoopStatsRecord, ObserverRecord, Recorded, StateRecord, TruthRecord,
};
use crate::MonitorError;

/// One channel of the file, from its summary section.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema_name: Option<String>,
    pub schema_encoding: Option<String>,
    pub message_encoding: String,
    /// Message count from the file's statistics record.
    pub messages: u64,
}

/// Everything a recording holds, decoded.
#[derive(Debug, Default)]
pub struct Recording {
    pub channels: Vec<ChannelInfo>,
    pub states: Vec<StateRecord>,
    pub observers: Vec<ObserverRecord>,
    pub loop_stats: Vec<LoopStatsRecord>,
    pub events: Vec<EventRecord>,
    pub truths: Vec<TruthRecord>,
    /// Log time of each state message, ns (equal to its `t_ns`).
    pub state_log_times: Vec<u64>,
}

fn decode<T: DeserializeOwned>(path: &Path, topic: &str, data: &[u8]) -> Result<T, MonitorError> {
    serde_json::from_slice(data).map_err(|e| MonitorError::Decode {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        detail: e.to_string(),
    })
}

fn mcap_err(path: &Path, e: mcap::McapError) -> MonitorError {
    MonitorError::Read {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

/// Reads and decodes the whole file. It must be a finished MCAP (with its summary section):
/// a recording cut short by SIGKILL or a crash is reported as such.
pub fn read(path: &Path) -> Result<Recording, MonitorError> {
    let buf = std::fs::read(path).map_err(|source| MonitorError::Io {
        path: PathBuf::from(path),
        source,
    })?;
    let summary = mcap::Summary::read(&buf)
        .map_err(|e| mcap_err(path, e))?
        .ok_or_else(|| MonitorError::Read {
            path: path.to_path_buf(),
            detail: "no summary section (the recording was not finished)".into(),
        })?;
    let counts = summary
        .stats
        .as_ref()
        .map(|s| s.channel_message_counts.clone())
        .unwrap_or_default();
    let mut channels: Vec<ChannelInfo> = summary
        .channels
        .values()
        .map(|c| ChannelInfo {
            topic: c.topic.clone(),
            schema_name: c.schema.as_ref().map(|s| s.name.clone()),
            schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()),
            message_encoding: c.message_encoding.clone(),
            messages: counts.get(&c.id).copied().unwrap_or(0),
        })
        .collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));

    let mut rec = Recording {
        channels,
        ..Default::default()
    };
    for message in mcap::MessageStream::new(&buf).map_err(|e| mcap_err(path, e))? {
        let m = message.map_err(|e| mcap_err(path, e))?;
        let Some(schema) = &m.channel.schema else {
            continue;
        };
        let topic = &m.channel.topic;
        let data = &m.data;
        match schema.name.as_str() {
            n if n == ipc_types::StateSample::SCHEMA_NAME => {
                rec.states.push(decode(path, topic, data)?);
                rec.state_log_times.push(m.log_time);
            }
            n if n == ipc_types::ObserverSample::SCHEMA_NAME => {
                rec.observers.push(decode(path, topic, data)?)
            }
            n if n == ipc_types::LoopStatsSample::SCHEMA_NAME => {
                rec.loop_stats.push(decode(path, topic, data)?)
            }
            n if n == ipc_types::EventSample::SCHEMA_NAME => {
                rec.events.push(decode(path, topic, data)?)
            }
            n if n == ipc_types::TruthSample::SCHEMA_NAME => {
                rec.truths.push(decode(path, topic, data)?)
            }
            _ => {}
        }
    }
    Ok(rec)
}

/// Trace rows for the figures: one per state sample, with the observer estimate of the same
/// control period (or the newest before it) and the newest true disturbance not later than the
/// state sample (NaN without a simulator, which the figures leave out). Only the samples in
/// Running are plotted when there are any (before and after, the reference is not tracked and
/// the torques are zero); `t` counts seconds from the first plotted sample.
pub fn trace_rows(rec: &Recording) -> Vec<TraceRow> {
    let running = ipc_types::Mode::Running.code();
    let any_running = rec.states.iter().any(|s| s.mode == running);
    let mut states: Vec<&StateRecord> = rec
        .states
        .iter()
        .filter(|s| !any_running || s.mode == running)
        .collect();
    states.sort_by_key(|s| s.seq);
    let mut observers: Vec<&ObserverRecord> = rec.observers.iter().collect();
    observers.sort_by_key(|o| o.seq);
    let mut truths: Vec<&TruthRecord> = rec.truths.iter().collect();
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

/// Reads `mcap` and writes the offline mode's figures into `dir` (created if missing).
pub fn plot(mcap: &Path, dir: &Path, title: &str) -> Result<Vec<PathBuf>, MonitorError> {
    let rec = read(mcap)?;
    let rows = trace_rows(&rec);
    if rows.is_empty() {
        return Err(MonitorError::Read {
            path: mcap.to_path_buf(),
            detail: "no state messages to plot".into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| MonitorError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    Ok(figures::write_figures(&rows, dir, title)?)
}
