//! Reading a `balanced-log` recording back: its channels, its records, and the
//! [`TraceRow`]s that the `figures` crate plots.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::config_tap::CONFIG_ATTACHMENT;
use crate::MonitorError;
use records::{
    EventRecord, FrameRecord, HealthRecord, HealthRow, LoopStatsRecord, ObserverRecord, Recorded,
    StateRecord, TraceRow, TruthRecord,
};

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
    /// The robot's health (battery, drive temperatures and telemetry), in the order recorded;
    /// empty when the daemon published none.
    pub health: Vec<HealthRecord>,
    /// The bus frames the daemon received and sent, in the order recorded.
    pub frames: Vec<FrameRecord>,
    /// Log time of each state message, ns (equal to its `t_ns`).
    pub state_log_times: Vec<u64>,
    /// The daemon's configuration (its files as TOML, `settings::Sources`), when recorded.
    pub config: Option<String>,
    /// Why [`read_partial`] stopped before the file's end; `None` for a whole file.
    pub cut_short: Option<String>,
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
    let buf = read_file(path)?;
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
    let mut rec = decode_stream(path, &buf, false, None)?;
    rec.channels = summary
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
    rec.channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(rec)
}

/// Reads what a recording holds, finished or not: a file cut short (the logger killed, the
/// disk full) is read up to its last whole chunk, and [`Recording::cut_short`] says where and
/// why it ends. The channel counts are those of the messages read.
pub fn read_partial(path: &Path) -> Result<Recording, MonitorError> {
    let buf = read_file(path)?;
    decode_stream(path, &buf, true, None)
}

/// [`read_partial`], decoding only the messages whose schema is one of `schemas` (the others
/// are counted, not parsed).
pub fn read_partial_of(path: &Path, schemas: &[&str]) -> Result<Recording, MonitorError> {
    let buf = read_file(path)?;
    decode_stream(path, &buf, true, Some(schemas))
}

fn read_file(path: &Path) -> Result<Vec<u8>, MonitorError> {
    std::fs::read(path).map_err(|source| MonitorError::Io {
        path: PathBuf::from(path),
        source,
    })
}

/// Decodes every record from the start (the messages of `only` when given). `lenient`: a
/// damaged or missing end is where the recording ends, not an error.
fn decode_stream(
    path: &Path,
    buf: &[u8],
    lenient: bool,
    only: Option<&[&str]>,
) -> Result<Recording, MonitorError> {
    use mcap::records::Record;
    use std::collections::HashMap;
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels: HashMap<u16, ChannelInfo> = HashMap::new();
    let mut schema_of: HashMap<u16, u16> = HashMap::new();
    let mut rec = Recording::default();
    let records = if lenient {
        mcap::read::ChunkFlattener::new_with_options(
            buf,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
    } else {
        mcap::read::ChunkFlattener::new(buf)
    }
    .map_err(|e| mcap_err(path, e))?;
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) if lenient => {
                rec.cut_short = Some(e.to_string());
                break;
            }
            Err(e) => return Err(mcap_err(path, e)),
        };
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id);
                schema_of.insert(c.id, c.schema_id);
                channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic,
                        schema_name: schema.map(|s| s.0.clone()),
                        schema_encoding: schema.map(|s| s.1.clone()),
                        message_encoding: c.message_encoding,
                        messages: 0,
                    },
                );
            }
            Record::Attachment { header, data, .. } if header.name == CONFIG_ATTACHMENT => {
                let text =
                    String::from_utf8(data.into_owned()).map_err(|e| MonitorError::Read {
                        path: path.to_path_buf(),
                        detail: format!("{CONFIG_ATTACHMENT} is not UTF-8: {e}"),
                    })?;
                rec.config = Some(text);
            }
            Record::Message { header, data } => {
                let Some(channel) = channels.get_mut(&header.channel_id) else {
                    continue;
                };
                channel.messages += 1;
                let Some(schema) = schema_of
                    .get(&header.channel_id)
                    .and_then(|id| schemas.get(id))
                else {
                    continue;
                };
                let topic = channel.topic.as_str();
                if only.is_some_and(|only| !only.contains(&schema.0.as_str())) {
                    continue;
                }
                match schema.0.as_str() {
                    n if n == ipc_types::StateSample::SCHEMA_NAME => {
                        rec.states.push(decode(path, topic, &data)?);
                        rec.state_log_times.push(header.log_time);
                    }
                    n if n == ipc_types::ObserverSample::SCHEMA_NAME => {
                        rec.observers.push(decode(path, topic, &data)?)
                    }
                    n if n == ipc_types::LoopStatsSample::SCHEMA_NAME => {
                        rec.loop_stats.push(decode(path, topic, &data)?)
                    }
                    n if n == ipc_types::EventSample::SCHEMA_NAME => {
                        rec.events.push(decode(path, topic, &data)?)
                    }
                    n if n == ipc_types::TruthSample::SCHEMA_NAME => {
                        rec.truths.push(decode(path, topic, &data)?)
                    }
                    n if n == ipc_types::HealthSample::SCHEMA_NAME => {
                        rec.health.push(decode(path, topic, &data)?)
                    }
                    n if n == ipc_types::FrameSample::SCHEMA_NAME => {
                        rec.frames.push(decode(path, topic, &data)?)
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }
    rec.channels = channels.into_values().collect();
    rec.channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(rec)
}

/// A recording's frames as a `candump -L` log on interface `iface`: one line per frame, each
/// ending in a newline, in time order (frames of the same instant in their recorded order).
pub fn candump(rec: &Recording, iface: &str) -> String {
    let mut frames: Vec<&FrameRecord> = rec.frames.iter().collect();
    frames.sort_by_key(|f| (f.t_ns, f.seq));
    let mut out = String::with_capacity(frames.len() * 48);
    for f in frames {
        out.push_str(&f.candump_line(iface));
        out.push('\n');
    }
    out
}

/// Trace rows for the figures, see [`records::trace_rows`].
pub fn trace_rows(rec: &Recording) -> Vec<TraceRow> {
    records::trace_rows(&rec.states, &rec.observers, &rec.truths)
}

/// Health rows for the figures, see [`records::health_rows`].
pub fn health_rows(rec: &Recording) -> Vec<HealthRow> {
    records::health_rows(&rec.health)
}

/// Reads `mcap` and writes into `dir` (created if missing) the offline mode's figures when it
/// holds state samples and the health figures ([`figures::HEALTH_FIGURES`]) when it holds
/// health samples; a recording with neither is an error.
pub fn plot(mcap: &Path, dir: &Path, title: &str) -> Result<Vec<PathBuf>, MonitorError> {
    let rec = read(mcap)?;
    let rows = trace_rows(&rec);
    let health = health_rows(&rec);
    if rows.is_empty() && health.is_empty() {
        return Err(MonitorError::Read {
            path: mcap.to_path_buf(),
            detail: "no state or health messages to plot".into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| MonitorError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    if !rows.is_empty() {
        written.extend(figures::write_figures(&rows, dir, title)?);
    }
    if !health.is_empty() {
        written.extend(figures::write_health_figures(&health, dir, title)?);
    }
    Ok(written)
}
