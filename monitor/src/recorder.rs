//! `balanced-log`'s recorder: every service of one instance prefix to MCAP (one channel per
//! service, the bus frames and the health included; CDR with `ros2msg` schemas, or JSON with
//! JSON schemas), optionally to CSV ([`CsvJoin`]) and to the Foxglove WebSocket server.
//!
//! Memory is bounded: the MCAP writer streams zstd-compressed chunks to the file, the CSV writer
//! streams rows, and the only queue (state rows waiting for their observer sample) is capped.

use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::{Context, McapWriterHandle, PartialMetadata, RawChannel, Schema};
use iceoryx2::prelude::*;
use ipc_types::services::Svc;
use ipc_types::{
    EventSample, FrameSample, HealthSample, LoopStatsSample, ObserverSample, ServiceNames,
    StateSample, TruthSample,
};
use serde::Serialize;

use crate::config_tap::ConfigTap;
pub use crate::csv_join::{Attached, CsvJoin};
use crate::decoded::{DecodedFrameRecord, DECODED_SCHEMA, DECODED_SERVICE};
use crate::tap::{client_node, Slot};
use crate::MonitorError;
use records::{schema_bytes, topic_name, Encoding, Recorded};

/// How often missing services are looked for again and dead nodes cleaned up.
pub const RETRY_EVERY: Duration = Duration::from_secs(1);

/// What to record and where.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub prefix: String,
    pub out: PathBuf,
    pub csv: Option<PathBuf>,
    pub live: Option<SocketAddr>,
    pub duration: Option<Duration>,
    /// Sleep between two drains of the subscribers. The subscriber buffers hold 256 samples, so
    /// at 1 kHz this must stay well below 256 ms.
    pub poll: Duration,
    /// How the messages are encoded.
    pub encoding: Encoding,
    /// Also write each frame decoded (`/P/frames/decoded`, JSON), beside the raw frames.
    pub decoded_frames: bool,
}

/// Why recording ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum StopReason {
    /// SIGINT or SIGTERM (or the caller's stop flag).
    Signal,
    /// `--duration` elapsed.
    Duration,
    /// The daemon's services lost their publishers.
    DaemonGone,
}

/// Per-service counts of a recording.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct ChannelSummary {
    pub topic: String,
    pub messages: u64,
    /// Samples missing between consecutive sequence numbers (lost to a full subscriber buffer).
    pub gaps: u64,
    pub first_seq: Option<u64>,
    pub last_seq: Option<u64>,
}

/// What was recorded.
#[derive(Debug, Clone, Serialize)]
pub struct RecordSummary {
    pub out: PathBuf,
    pub reason: StopReason,
    pub channels: Vec<ChannelSummary>,
    pub csv_rows: u64,
    /// The SHA-256 of the daemon's configuration, when it was recorded.
    pub config_sha256: Option<String>,
}

/// One service being recorded: its subscriber (once it exists) and its MCAP/live channel.
struct Recorder<T: Recorded> {
    slot: Slot<T>,
    channel: Option<Arc<RawChannel>>,
    summary: ChannelSummary,
    encoding: Encoding,
    buf: Vec<u8>,
    /// Samples of the batch being gathered ([`records::batch_in`]).
    pending: Vec<T>,
}

impl<T: Recorded + Copy> Recorder<T> {
    fn new(prefix: &str, encoding: Encoding) -> Self {
        Self {
            encoding,
            slot: Slot::default(),
            channel: None,
            summary: ChannelSummary {
                topic: topic_name(prefix, T::SERVICE),
                ..Default::default()
            },
            buf: Vec::with_capacity(1024),
            pending: Vec::with_capacity(if records::batch_in::<T>(encoding) {
                64
            } else {
                0
            }),
        }
    }

    /// Attaches to the service if it exists now; creates the channel on first attach.
    fn retry(
        &mut self,
        node: &Node<Svc>,
        names: &ServiceNames,
        ctx: &Arc<Context>,
    ) -> Result<bool, MonitorError> {
        if !self.slot.retry(node, names)? {
            return Ok(false);
        }
        if self.channel.is_none() {
            self.channel = Some(record_channel::<T>(
                ctx,
                &self.summary.topic,
                &T::service_name(names),
                self.encoding,
            )?);
        }
        Ok(true)
    }

    /// Writes every waiting sample; `also` sees each one (the CSV join).
    fn drain(&mut self, mut also: impl FnMut(&T)) -> Result<usize, MonitorError> {
        let (Some(tap), Some(channel)) = (&self.slot.tap, &self.channel) else {
            return Ok(0);
        };
        let summary = &mut self.summary;
        let buf = &mut self.buf;
        let encoding = self.encoding;
        let batched = records::batch_in::<T>(encoding);
        let pending = &mut self.pending;
        let n = tap.drain(|sample| {
            let seq = sample.seq();
            if let Some(last) = summary.last_seq {
                if seq > last + 1 {
                    summary.gaps += seq - last - 1;
                }
            }
            summary.first_seq.get_or_insert(seq);
            summary.last_seq = Some(seq);
            summary.messages += 1;
            if batched {
                if pending
                    .first()
                    .is_some_and(|first| first.batch_key() != sample.batch_key())
                {
                    log_batch(channel, pending, buf);
                    pending.clear();
                }
                pending.push(*sample);
            } else {
                records::encode(sample, encoding, buf);
                channel.log_with_meta(
                    buf,
                    PartialMetadata {
                        log_time: Some(sample.t_ns()),
                    },
                );
            }
            also(sample);
        })?;
        // Nothing waits for the next drain: a period split between two drains is two batches.
        log_batch(channel, pending, buf);
        pending.clear();
        if n > 0 {
            // A sample proves a publisher, however briefly it lived.
            self.slot.seen_publisher = true;
        }
        Ok(n)
    }
}

/// Logs `samples` as one batch message at the first one's time; nothing when there are none.
pub(crate) fn log_batch<T: Recorded>(channel: &RawChannel, samples: &[T], buf: &mut Vec<u8>) {
    let Some(first) = samples.first() else {
        return;
    };
    records::cdr::batch_to_cdr(samples, buf);
    channel.log_with_meta(
        buf,
        PartialMetadata {
            log_time: Some(first.t_ns()),
        },
    );
}

/// The MCAP / live channel of payload `T` on `topic` in `encoding`, with the iceoryx2 service
/// its messages came from as channel metadata.
pub fn record_channel<T: Recorded>(
    ctx: &Arc<Context>,
    topic: &str,
    service: &str,
    encoding: Encoding,
) -> Result<Arc<RawChannel>, MonitorError> {
    let (name, schema_encoding, data) = records::schema_of::<T>(encoding);
    channel(
        ctx,
        topic,
        Schema::new(name, schema_encoding, data),
        encoding.message_encoding(),
        ("service", service),
    )
}

/// A channel of `message_encoding` messages with `schema` and one metadata entry.
fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema: Schema,
    message_encoding: &str,
    (key, value): (&str, &str),
) -> Result<Arc<RawChannel>, MonitorError> {
    ctx.channel_builder(topic.to_string())
        .schema(schema)
        .message_encoding(message_encoding)
        .add_metadata(key, value)
        .build_raw()
        .map_err(|e| MonitorError::Mcap {
            detail: format!("channel {topic}: {e}"),
        })
}

/// The address the live server listens on when `--live` names none.
pub const DEFAULT_LIVE: &str = "127.0.0.1:8765";

/// A running recording. [`Recording::run`] drives it until a stop condition.
pub struct Recording {
    opts: RecordOptions,
    names: ServiceNames,
    node: Node<Svc>,
    ctx: Arc<Context>,
    mcap: Option<McapWriterHandle<BufWriter<File>>>,
    live: Option<foxglove::WebSocketServerHandle>,
    csv: Option<CsvJoin>,
    state: Recorder<StateSample>,
    observer: Recorder<ObserverSample>,
    loop_stats: Recorder<LoopStatsSample>,
    events: Recorder<EventSample>,
    truth: Recorder<TruthSample>,
    /// Optional like the truth: a daemon without the health service is recorded without it.
    health: Recorder<HealthSample>,
    frames: Recorder<FrameSample>,
    /// The frames decoded, written beside them (`/P/frames/decoded`).
    decoded: Option<Arc<RawChannel>>,
    decoded_buf: Vec<u8>,
    config: ConfigTap,
}

impl Recording {
    /// Opens the output files and, with `live`, starts the WebSocket server.
    pub fn start(opts: RecordOptions) -> Result<Self, MonitorError> {
        let names = ServiceNames::new(&opts.prefix)?;
        let node = client_node("balanced-log")?;
        let ctx = Context::new();
        let file = File::create(&opts.out).map_err(|source| MonitorError::Io {
            path: opts.out.clone(),
            source,
        })?;
        let mcap = ctx
            .mcap_writer()
            .create(BufWriter::new(file))
            .map_err(|e| MonitorError::Mcap {
                detail: format!("{}: {e}", opts.out.display()),
            })?;
        let csv = match &opts.csv {
            Some(path) => Some(CsvJoin::create(path)?),
            None => None,
        };
        let live = match opts.live {
            Some(addr) => Some(
                ctx.websocket_server()
                    .name("balanced-log")
                    .bind(addr.ip().to_string(), addr.port())
                    .start_blocking()
                    .map_err(|e| MonitorError::Live {
                        addr,
                        detail: e.to_string(),
                    })?,
            ),
            None => None,
        };
        let (prefix, encoding) = (opts.prefix.clone(), opts.encoding);
        Ok(Self {
            opts,
            names,
            node,
            ctx,
            mcap: Some(mcap),
            live,
            csv,
            state: Recorder::new(&prefix, encoding),
            observer: Recorder::new(&prefix, encoding),
            loop_stats: Recorder::new(&prefix, encoding),
            events: Recorder::new(&prefix, encoding),
            truth: Recorder::new(&prefix, encoding),
            health: Recorder::new(&prefix, encoding),
            frames: Recorder::new(&prefix, encoding),
            decoded: None,
            decoded_buf: Vec::with_capacity(512),
            config: ConfigTap::default(),
        })
    }

    /// The port the live server listens on (useful with port 0).
    pub fn live_port(&self) -> Option<u16> {
        self.live.as_ref().map(|h| h.port())
    }

    /// Attaches to services that appeared; returns the topics attached now.
    pub fn retry_missing(&mut self) -> Result<Vec<String>, MonitorError> {
        let mut attached = Vec::new();
        let (node, names, ctx) = (&self.node, &self.names, &self.ctx);
        if self.state.retry(node, names, ctx)? {
            attached.push(self.state.summary.topic.clone());
        }
        if self.observer.retry(node, names, ctx)? {
            attached.push(self.observer.summary.topic.clone());
        }
        if self.loop_stats.retry(node, names, ctx)? {
            attached.push(self.loop_stats.summary.topic.clone());
        }
        if self.events.retry(node, names, ctx)? {
            attached.push(self.events.summary.topic.clone());
        }
        if self.truth.retry(node, names, ctx)? {
            attached.push(self.truth.summary.topic.clone());
        }
        if self.health.retry(node, names, ctx)? {
            attached.push(self.health.summary.topic.clone());
        }
        if self.frames.retry(node, names, ctx)? {
            attached.push(self.frames.summary.topic.clone());
            if self.decoded.is_none() && self.opts.decoded_frames {
                self.decoded = Some(channel(
                    ctx,
                    &topic_name(names.prefix(), DECODED_SERVICE),
                    Schema::new(
                        DECODED_SCHEMA,
                        "jsonschema",
                        schema_bytes::<DecodedFrameRecord>(),
                    ),
                    "json",
                    ("decoded_from", &names.frames()),
                )?);
            }
        }
        if self.config.retry(node, names)? {
            attached.push(topic_name(names.prefix(), "config"));
        }
        Ok(attached)
    }

    /// Drains every subscriber once; returns the number of samples written.
    pub fn drain(&mut self) -> Result<usize, MonitorError> {
        let mut n = 0;
        let csv = &mut self.csv;
        // Truth first, so a state row is joined with the newest truth that preceded it.
        n += self.truth.drain(|t| {
            if let Some(c) = csv.as_mut() {
                c.truth(t)
            }
        })?;
        n += self.state.drain(|s| {
            if let Some(c) = csv.as_mut() {
                c.state(s)
            }
        })?;
        n += self.observer.drain(|o| {
            if let Some(c) = csv.as_mut() {
                c.observer(o)
            }
        })?;
        n += self.loop_stats.drain(|_| {})?;
        n += self.events.drain(|_| {})?;
        n += self.health.drain(|_| {})?;
        let (decoded, buf) = (&self.decoded, &mut self.decoded_buf);
        n += self.frames.drain(|f| {
            if let Some(channel) = decoded {
                buf.clear();
                if serde_json::to_writer(&mut *buf, &DecodedFrameRecord::from(f)).is_ok() {
                    channel.log_with_meta(
                        buf,
                        PartialMetadata {
                            log_time: Some(f.t_ns),
                        },
                    );
                }
            }
        })?;
        if let Some(mcap) = &self.mcap {
            n += usize::from(
                self.config
                    .drain(mcap, os::clock::monotonic_ns())?
                    .is_some(),
            );
        }
        let attached = self.attached();
        if let Some(c) = self.csv.as_mut() {
            c.flush(false, attached)?;
        }
        Ok(n)
    }

    /// True once the daemon's services (state, observer, loop statistics, events) have had
    /// publishers and none of them has one any more.
    pub fn daemon_gone(&mut self) -> bool {
        let slots = [
            (
                self.state.slot.tap.is_some(),
                self.state.slot.publisher_gone(),
            ),
            (
                self.observer.slot.tap.is_some(),
                self.observer.slot.publisher_gone(),
            ),
            (
                self.loop_stats.slot.tap.is_some(),
                self.loop_stats.slot.publisher_gone(),
            ),
            (
                self.events.slot.tap.is_some(),
                self.events.slot.publisher_gone(),
            ),
        ];
        slots.iter().any(|(open, _)| *open) && slots.iter().all(|(open, gone)| !open || *gone)
    }

    /// Records until `stop` is set, `--duration` elapses or the daemon goes away; then finishes
    /// the files. `on_attach` is told each topic as it is attached.
    pub fn run(
        mut self,
        stop: &AtomicBool,
        mut on_attach: impl FnMut(&str),
    ) -> Result<RecordSummary, MonitorError> {
        let started = Instant::now();
        let mut last_retry: Option<Instant> = None;
        let reason = loop {
            if stop.load(Ordering::Relaxed) {
                break StopReason::Signal;
            }
            if self.opts.duration.is_some_and(|d| started.elapsed() >= d) {
                break StopReason::Duration;
            }
            if last_retry.is_none_or(|t| t.elapsed() >= RETRY_EVERY) {
                last_retry = Some(Instant::now());
                // A daemon killed without cleaning up leaves its publishers registered until
                // someone removes the dead node; what it sent is taken before that.
                self.drain()?;
                self.node.try_cleanup_dead_nodes();
                for topic in self.retry_missing()? {
                    on_attach(&topic);
                }
                if self.daemon_gone() {
                    break StopReason::DaemonGone;
                }
            }
            if self.drain()? == 0 {
                std::thread::sleep(self.opts.poll);
            }
        };
        // What arrived before the stop is still in the buffers.
        while self.drain()? > 0 {}
        self.finish(reason)
    }

    fn attached(&self) -> Attached {
        Attached {
            observer: self.observer.slot.tap.is_some(),
            truth: self.truth.slot.tap.is_some(),
        }
    }

    fn finish(mut self, reason: StopReason) -> Result<RecordSummary, MonitorError> {
        let attached = self.attached();
        let csv_rows = match self.csv.take() {
            Some(c) => c.finish(attached)?,
            None => 0,
        };
        if let Some(live) = self.live.take() {
            live.stop().detach_all();
        }
        if let Some(mcap) = self.mcap.take() {
            mcap.close().map_err(|e| MonitorError::Mcap {
                detail: format!("finishing {}: {e}", self.opts.out.display()),
            })?;
        }
        Ok(RecordSummary {
            out: self.opts.out.clone(),
            reason,
            channels: vec![
                self.state.summary.clone(),
                self.observer.summary.clone(),
                self.loop_stats.summary.clone(),
                self.events.summary.clone(),
                self.truth.summary.clone(),
                self.health.summary.clone(),
                self.frames.summary.clone(),
            ],
            csv_rows,
            config_sha256: self.config.stored.clone(),
        })
    }
}
