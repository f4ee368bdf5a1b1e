//! Recorded against replayed, in the records' own terms: two values are the same when their
//! JSON (as the recording stores it, every float written to its shortest exact form) is the
//! same byte for byte, so that 0.0 and −0.0 differ and a NaN equals a NaN. The common case is
//! decided without JSON: frames as payloads (integers only), records by their postcard bytes
//! (every float as its 8 bytes), which are equal only if the JSON is.

use std::fmt;

use ipc_types::FrameSample;
use records::{EventRecord, FrameRecord, ObserverRecord, StateRecord};
use serde::Serialize;
use serde_json::Value;

use crate::engine::PeriodOutput;
use crate::log::Period;

/// The first place where a replay and its recording part.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Difference {
    /// The control period (the state sample's `seq`).
    pub period: u64,
    /// `state`, `observer`, `frame N` (N-th frame of the period), `event N`, or `period`.
    pub record: String,
    /// The field that differs (`count` when one side has more records).
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "period {}: {}.{} recorded {} replayed {}",
            self.period, self.record, self.field, self.recorded, self.replayed
        )
    }
}

fn json(v: &impl Serialize) -> Value {
    // Records always serialise.
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// The first field (in alphabetical order) whose JSON differs.
fn first_field<R: Serialize>(
    period: u64,
    record: String,
    recorded: &R,
    replayed: &R,
) -> Option<Difference> {
    // The common case first: the same bits. NaN payloads aside (JSON writes every NaN as
    // null), equal bits are equal JSON; anything else is looked at in JSON below.
    let (mut buf_a, mut buf_b) = ([0u8; 4096], [0u8; 4096]);
    if let (Ok(a), Ok(b)) = (
        postcard::to_slice(recorded, &mut buf_a),
        postcard::to_slice(replayed, &mut buf_b),
    ) {
        if a == b {
            return None;
        }
    }
    if serde_json::to_vec(recorded).ok()? == serde_json::to_vec(replayed).ok()? {
        return None;
    }
    let (a, b) = (json(recorded), json(replayed));
    let text = |v: &Value| v.to_string();
    match (&a, &b) {
        (Value::Object(ma), Value::Object(mb)) => ma.iter().find_map(|(key, va)| {
            let vb = mb.get(key).unwrap_or(&Value::Null);
            (text(va) != text(vb)).then(|| Difference {
                period,
                record: record.clone(),
                field: key.clone(),
                recorded: text(va),
                replayed: text(vb),
            })
        }),
        _ => (text(&a) != text(&b)).then(|| Difference {
            period,
            record,
            field: String::new(),
            recorded: text(&a),
            replayed: text(&b),
        }),
    }
}

fn records<R: Serialize>(
    period: u64,
    what: &str,
    recorded: &[R],
    replayed: &[R],
) -> Option<Difference> {
    for (k, (a, b)) in recorded.iter().zip(replayed).enumerate() {
        if let Some(d) = first_field(period, format!("{what} {k}"), a, b) {
            return Some(d);
        }
    }
    (recorded.len() != replayed.len()).then(|| Difference {
        period,
        record: format!("{what}s"),
        field: "count".into(),
        recorded: recorded.len().to_string(),
        replayed: replayed.len().to_string(),
    })
}

/// The first difference between a recorded period and its replay: the frames first (the
/// torques on the bus), then the state sample, the observer sample, the events.
pub fn period(recorded: &Period, replayed: &PeriodOutput) -> Option<Difference> {
    let seq = recorded.state.seq;
    let same_frames = recorded.frames.len() == replayed.frames.len()
        && recorded
            .frames
            .iter()
            .zip(&replayed.frames)
            .all(|(a, b)| a == b);
    if !same_frames {
        let as_records = |f: &[FrameSample]| f.iter().map(FrameRecord::from).collect::<Vec<_>>();
        let (recorded_frames, frames) =
            (as_records(&recorded.frames), as_records(&replayed.frames));
        if let Some(d) = records(seq, "frame", &recorded_frames, &frames) {
            return Some(d);
        }
    }
    let Some(mut state) = replayed.states.first().map(StateRecord::from) else {
        return Some(Difference {
            period: seq,
            record: "state".into(),
            field: "count".into(),
            recorded: "1".into(),
            replayed: "0".into(),
        });
    };
    if recorded.state.lease_ms == 0 {
        // A recording from before the velocity lease (no daemon leases for less than 100 ms)
        // has none of its fields: they read back as their defaults, and are compared so.
        state.lease = recorded.state.lease;
        state.lease_name.clone_from(&recorded.state.lease_name);
        state.lease_age_us = recorded.state.lease_age_us;
        state.lease_ms = 0;
    }
    if let Some(d) = first_field(seq, "state".into(), &recorded.state, &state) {
        return Some(d);
    }
    if let (Some(a), Some(b)) = (&recorded.observer, replayed.observers.first()) {
        if let Some(d) = first_field(seq, "observer".into(), a, &ObserverRecord::from(b)) {
            return Some(d);
        }
    }
    let events: Vec<EventRecord> = replayed.events.iter().map(EventRecord::from).collect();
    records(seq, "event", &recorded.events, &events)
}
