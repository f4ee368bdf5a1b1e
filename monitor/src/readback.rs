//! Reading a `balanced-log` recording back: its channels, its records, and the
//! [`TraceRow`]s that the `figures` crate plots.

use std::path::{Path, PathBuf};

use ipc_types::FrameSample;
use serde::Serialize;

use crate::config_tap::CONFIG_ATTACHMENT;
use crate::MonitorError;
use records::{
    Encoding, EventRecord, FrameRecord, HealthRecord, HealthRow, LoopStatsRecord, ObserverRecord,
    Recorded, StateRecord, TraceRow, TruthRecord,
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
    /// The bus frames the daemon received and sent, in the order recorded (as their payloads:
    /// a replay hands them to the loop as they were; [`FrameRecord`] is their readable form).
    pub frames: Vec<FrameSample>,
    /// Log time of each state message, ns (equal to its `t_ns`).
    pub state_log_times: Vec<u64>,
    /// The daemon's configuration (its files as TOML, `settings::Sources`), when recorded.
    pub config: Option<String>,
    /// Why [`read_partial`] stopped before the file's end, and after which period; `None` for
    /// a whole file.
    pub cut_short: Option<String>,
    /// How its payloads are encoded; `None` when it holds none.
    pub encoding: Option<Encoding>,
}

/// The payload and encoding of a channel whose schema is `name` in `encoding` with text `data`:
/// `None` for a schema of no payload (the decoded frames, a foreign channel); an error for one
/// of ours whose CDR definition differs from this build's (a recording of another version).
fn payload_of(
    name: &str,
    encoding: &str,
    data: &[u8],
) -> Result<Option<(Payload, Encoding)>, String> {
    fn is<T: Recorded>(
        name: &str,
        encoding: &str,
        data: &[u8],
    ) -> Result<Option<Encoding>, String> {
        if name == T::SCHEMA_NAME && encoding == Encoding::Json.schema_encoding() {
            return Ok(Some(Encoding::Json));
        }
        let (cdr_name, _, cdr_schema) = records::schema_of::<T>(Encoding::Cdr);
        if name == cdr_name && encoding == Encoding::Cdr.schema_encoding() {
            if data != cdr_schema.as_slice() {
                return Err(format!(
                    "schema {name} is not this version's definition (a recording of another \
                     version of balanced: replay it with that version, or record again)"
                ));
            }
            return Ok(Some(Encoding::Cdr));
        }
        Ok(None)
    }
    use ipc_types::*;
    let found = [
        (Payload::State, is::<StateSample>(name, encoding, data)?),
        (
            Payload::Observer,
            is::<ObserverSample>(name, encoding, data)?,
        ),
        (
            Payload::LoopStats,
            is::<LoopStatsSample>(name, encoding, data)?,
        ),
        (Payload::Event, is::<EventSample>(name, encoding, data)?),
        (Payload::Truth, is::<TruthSample>(name, encoding, data)?),
        (Payload::Health, is::<HealthSample>(name, encoding, data)?),
        (Payload::Frame, is::<FrameSample>(name, encoding, data)?),
    ];
    Ok(found.into_iter().find_map(|(p, e)| e.map(|e| (p, e))))
}

/// The recorded payloads, for [`read_partial_of`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload {
    State,
    Observer,
    LoopStats,
    Event,
    Truth,
    Health,
    Frame,
}

/// When in the recording a message was logged, for errors: seconds from the first message.
fn at(log_time: u64, first: Option<u64>) -> String {
    let t0 = first.unwrap_or(log_time);
    format!("{:.3} s", log_time.saturating_sub(t0) as f64 * 1e-9)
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

/// [`read_partial`], decoding only the messages of `payloads` (the others are counted, not
/// parsed).
pub fn read_partial_of(path: &Path, payloads: &[Payload]) -> Result<Recording, MonitorError> {
    let buf = read_file(path)?;
    decode_stream(path, &buf, true, Some(payloads))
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
    only: Option<&[Payload]>,
) -> Result<Recording, MonitorError> {
    use mcap::records::Record;
    use std::collections::HashMap;
    let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
    let mut channels: HashMap<u16, ChannelInfo> = HashMap::new();
    let mut payloads: HashMap<u16, (Payload, Encoding)> = HashMap::new();
    // The first payload channel's encoding: a recording is written in one.
    let mut encoding_of_file: Option<(Encoding, String)> = None;
    let (mut first_log, mut last_log) = (None, None);
    let mut rec = Recording::default();
    let read_err = |detail: String| MonitorError::Read {
        path: path.to_path_buf(),
        detail,
    };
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
                let last = match (rec.states.last(), last_log) {
                    (Some(s), Some(t)) => {
                        format!(" after {} (period {})", at(t, first_log), s.seq)
                    }
                    (None, Some(t)) => format!(" after {}", at(t, first_log)),
                    _ => " before its first message".to_string(),
                };
                rec.cut_short = Some(format!("{e}{last}"));
                break;
            }
            Err(e) => return Err(mcap_err(path, e)),
        };
        match record {
            Record::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id);
                if let Some((name, encoding, data)) = schema {
                    let found = payload_of(name, encoding, data)
                        .map_err(|e| read_err(format!("channel {}: {e}", c.topic)))?;
                    if let Some((payload, encoding)) = found {
                        if Encoding::from_message_encoding(&c.message_encoding) != Some(encoding) {
                            return Err(read_err(format!(
                                "channel {}: messages in {:?} with a {} schema",
                                c.topic,
                                c.message_encoding,
                                encoding.schema_encoding()
                            )));
                        }
                        match &encoding_of_file {
                            Some((first, topic)) if *first != encoding => {
                                return Err(read_err(format!(
                                    "the recording mixes encodings: {topic} is {first}, {} is \
                                     {encoding} (a recording is written in one; two files \
                                     joined?)",
                                    c.topic
                                )))
                            }
                            Some(_) => {}
                            None => encoding_of_file = Some((encoding, c.topic.clone())),
                        }
                        payloads.insert(c.id, (payload, encoding));
                    }
                }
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
                let text = String::from_utf8(data.into_owned())
                    .map_err(|e| read_err(format!("{CONFIG_ATTACHMENT} is not UTF-8: {e}")))?;
                rec.config = Some(text);
            }
            Record::Message { header, data } => {
                let Some(channel) = channels.get_mut(&header.channel_id) else {
                    continue;
                };
                channel.messages += 1;
                first_log.get_or_insert(header.log_time);
                last_log = Some(header.log_time);
                let Some(&(payload, encoding)) = payloads.get(&header.channel_id) else {
                    continue;
                };
                if only.is_some_and(|only| !only.contains(&payload)) {
                    continue;
                }
                let n = channel.messages;
                let fail = |e: records::DecodeError| MonitorError::Decode {
                    path: path.to_path_buf(),
                    topic: channel.topic.clone(),
                    detail: format!(
                        "message {n} of the channel, logged at {}: {e}",
                        at(header.log_time, first_log)
                    ),
                };
                use ipc_types::*;
                use records::decode;
                match payload {
                    Payload::State => {
                        decode::<StateSample>(encoding, &data, &mut rec.states).map_err(fail)?;
                        rec.state_log_times.push(header.log_time);
                    }
                    Payload::Observer => {
                        decode::<ObserverSample>(encoding, &data, &mut rec.observers)
                            .map_err(fail)?
                    }
                    Payload::LoopStats => {
                        decode::<LoopStatsSample>(encoding, &data, &mut rec.loop_stats)
                            .map_err(fail)?
                    }
                    Payload::Event => {
                        decode::<EventSample>(encoding, &data, &mut rec.events).map_err(fail)?
                    }
                    Payload::Truth => {
                        decode::<TruthSample>(encoding, &data, &mut rec.truths).map_err(fail)?
                    }
                    Payload::Health => {
                        decode::<HealthSample>(encoding, &data, &mut rec.health).map_err(fail)?
                    }
                    Payload::Frame => {
                        records::decode_payloads(encoding, &data, &mut rec.frames).map_err(fail)?
                    }
                }
            }
            _ => {}
        }
    }
    rec.encoding = encoding_of_file.map(|(e, _)| e);
    rec.channels = channels.into_values().collect();
    rec.channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(rec)
}

/// A recording's frames as a `candump -L` log on interface `iface`: one line per frame, each
/// ending in a newline, in time order (frames of the same instant in their recorded order).
pub fn candump(rec: &Recording, iface: &str) -> String {
    let mut frames: Vec<&FrameSample> = rec.frames.iter().collect();
    frames.sort_by_key(|f| (f.t_ns, f.seq));
    let mut out = String::with_capacity(frames.len() * 48);
    for f in frames {
        out.push_str(&FrameRecord::from(f).candump_line(iface));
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
