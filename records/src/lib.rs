//! One definition of every telemetry record and of the shapes that follow from it:
//!
//! - [`cdr`]: the compact form of each payload in a recording (ROS 2 CDR with its `ros2msg`
//!   schema), the default encoding of `balanced-log`;
//! - [`message`]: the JSON record of each iceoryx2 payload (MCAP, the Foxglove live view,
//!   `balanced-monitor --json`), converted from the payload, with its JSON schema derived by
//!   `schemars` from the same definition;
//! - [`csv_row`]: the CSV row `balanced-log --csv` writes, built from those records;
//! - [`frame`]: the JSON record of a bus frame and its `candump -L` line;
//! - [`health`]: the JSON record of the robot's health and the rows its figures plot;
//! - [`trace`]: a recording read back into the [`TraceRow`]s that the figures plot.
//!
//! The payloads themselves (`#[repr(C)]`, zero-copy) are `ipc_types`'; this crate is what a
//! client makes of them.

pub mod cdr;
pub mod csv_row;
pub mod frame;
pub mod health;
pub mod message;
pub mod trace;

use ipc_types::{
    EventSample, FrameSample, HealthSample, LoopStatsSample, ObserverSample, StateSample, Topic,
    TruthSample,
};
use schemars::generate::SchemaSettings;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One control period of a trace: what the offline simulator writes and a recording reads back into.
pub use trace::TraceRow;

pub use cdr::{CdrError, CdrMessage};
pub use csv_row::CsvRow;
pub use frame::{CandumpError, CandumpLine, FrameRecord};
pub use health::{health_level_name, health_rows, DriveHealthRecord, HealthRecord, HealthRow};
pub use message::{
    cause_name, mode_name, EventRecord, LatencyRecord, LoopStatsRecord, ObserverRecord,
    StateRecord, TruthRecord,
};
pub use trace::trace_rows;

/// A payload that is recorded: its JSON record, its CDR message, its sequence number and its
/// timestamp.
pub trait Recorded: Topic + cdr::CdrMessage {
    type Record: Serialize + JsonSchema + for<'de> Deserialize<'de> + for<'a> From<&'a Self>;
    /// The short name of the service (`state`, `sim/truth`, …), also the last part of the topic.
    const SERVICE: &'static str;
    /// The JSON-schema title, also the MCAP schema name.
    const SCHEMA_NAME: &'static str;
    /// In CDR, samples go in batches ([`cdr::batch_schema`]) of equal [`Recorded::batch_key`].
    const BATCHED: bool = false;
    fn seq(&self) -> u64;
    fn t_ns(&self) -> u64;
    /// Samples of one batch share this key (a frame's control period).
    fn batch_key(&self) -> u64 {
        self.seq()
    }
    fn record(&self) -> Self::Record {
        Self::Record::from(self)
    }
}

macro_rules! recorded {
    ($t:ty, $r:ty, $service:literal, $schema:literal $(, batched by $key:ident)?) => {
        impl Recorded for $t {
            type Record = $r;
            const SERVICE: &'static str = $service;
            const SCHEMA_NAME: &'static str = $schema;
            $(
                const BATCHED: bool = true;
                fn batch_key(&self) -> u64 {
                    self.$key
                }
            )?
            fn seq(&self) -> u64 {
                self.seq
            }
            fn t_ns(&self) -> u64 {
                self.t_ns
            }
        }
    };
}

recorded!(StateSample, StateRecord, "state", "balanced.StateSample.v2");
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
recorded!(
    HealthSample,
    HealthRecord,
    "health",
    "balanced.HealthSample.v1"
);

recorded!(
    FrameSample,
    FrameRecord,
    "frames",
    "balanced.FrameSample.v1",
    batched by period
);

/// How a recording's messages are encoded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// ROS 2 CDR with `ros2msg` schemas ([`cdr`]): compact, exact, the default.
    #[default]
    Cdr,
    /// JSON with JSON schemas ([`message`]): readable as text, as recordings were first written.
    Json,
}

impl Encoding {
    /// The MCAP channel's `message_encoding`.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Encoding::Cdr => "cdr",
            Encoding::Json => "json",
        }
    }

    /// The MCAP schema's `encoding`.
    pub fn schema_encoding(self) -> &'static str {
        match self {
            Encoding::Cdr => "ros2msg",
            Encoding::Json => "jsonschema",
        }
    }

    /// The encoding of a channel whose MCAP `message_encoding` is `name`.
    pub fn from_message_encoding(name: &str) -> Option<Self> {
        match name {
            "cdr" => Some(Encoding::Cdr),
            "json" => Some(Encoding::Json),
            _ => None,
        }
    }
}

/// `cdr` or `json`, as command lines name it.
impl std::str::FromStr for Encoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::from_message_encoding(s).ok_or_else(|| format!("{s:?}: cdr or json"))
    }
}

impl std::fmt::Display for Encoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.message_encoding())
    }
}

/// The MCAP schema (name, encoding, data) of payload `T` in `encoding`.
pub fn schema_of<T: Recorded>(encoding: Encoding) -> (String, &'static str, Vec<u8>) {
    match encoding {
        Encoding::Cdr if T::BATCHED => (
            cdr::batch_schema_name::<T>(),
            encoding.schema_encoding(),
            cdr::batch_schema::<T>().into_bytes(),
        ),
        Encoding::Cdr => (
            T::schema_name(),
            encoding.schema_encoding(),
            T::schema().into_bytes(),
        ),
        Encoding::Json => (
            T::SCHEMA_NAME.to_string(),
            encoding.schema_encoding(),
            schema_bytes::<T::Record>(),
        ),
    }
}

/// Encodes one sample as a message in `encoding` into `buf` (cleared first); a
/// [`Recorded::BATCHED`] payload in CDR as a batch of one (see [`batch_in`]). Allocates
/// nothing once `buf` has grown to a message's size in CDR.
pub fn encode<T: Recorded>(sample: &T, encoding: Encoding, buf: &mut Vec<u8>) {
    buf.clear();
    match encoding {
        Encoding::Cdr if T::BATCHED => cdr::batch_to_cdr(std::slice::from_ref(sample), buf),
        Encoding::Cdr => sample.to_cdr(buf),
        // A record of numbers, strings and arrays always serialises.
        Encoding::Json => serde_json::to_writer(&mut *buf, &sample.record()).unwrap_or_default(),
    }
}

/// True when payload `T`'s samples go in batches in `encoding`: then one message holds the
/// samples of one [`Recorded::batch_key`], encoded by [`cdr::batch_to_cdr`].
pub fn batch_in<T: Recorded>(encoding: Encoding) -> bool {
    T::BATCHED && encoding == Encoding::Cdr
}

/// Why a recorded message does not decode.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("CDR: {0}")]
    Cdr(#[from] cdr::CdrError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Decodes one recorded message of payload `T` into its payloads, appended to `out` (a batch
/// holds several).
pub fn decode_payloads<T>(
    encoding: Encoding,
    data: &[u8],
    out: &mut Vec<T>,
) -> Result<(), DecodeError>
where
    T: Recorded + Copy + for<'a> From<&'a T::Record>,
{
    match encoding {
        Encoding::Cdr if T::BATCHED => cdr::batch_from_cdr(data, out)?,
        Encoding::Cdr => out.push(T::from_cdr(data)?),
        Encoding::Json => out.push(T::from(&serde_json::from_slice::<T::Record>(data)?)),
    }
    Ok(())
}

/// Decodes one recorded message of payload `T` into its records, appended to `out` (a batch
/// holds several).
pub fn decode<T: Recorded>(
    encoding: Encoding,
    data: &[u8],
    out: &mut Vec<T::Record>,
) -> Result<(), DecodeError> {
    match encoding {
        Encoding::Cdr if T::BATCHED => {
            let mut samples: Vec<T> = Vec::new();
            cdr::batch_from_cdr(data, &mut samples)?;
            out.extend(samples.iter().map(T::record));
        }
        Encoding::Cdr => out.push(T::from_cdr(data)?.record()),
        Encoding::Json => out.push(serde_json::from_slice(data)?),
    }
    Ok(())
}

/// The MCAP / live topic of a service: `/{prefix}/{service}`, e.g. `/balanced/state`.
pub fn topic_name(prefix: &str, service: &str) -> String {
    format!("/{prefix}/{service}")
}

/// The JSON schema of `R`: draft 2020-12, nested records written out in place (no `$ref`), so
/// each channel's schema stands alone.
pub fn schema<R: JsonSchema>() -> serde_json::Value {
    let generator = SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    generator.into_root_schema_for::<R>().to_value()
}

/// The schema of `R` as the bytes stored in MCAP.
pub fn schema_bytes<R: JsonSchema>() -> Vec<u8> {
    // A `Value` always serialises.
    serde_json::to_vec(&schema::<R>()).unwrap_or_default()
}
