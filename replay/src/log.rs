//! A recording as the periods a replay runs: each state sample with the frames, observer
//! sample and events of its period, checked for what a replay needs (the run from its first
//! period, no sample lost on the way).

use std::path::{Path, PathBuf};

use ipc_types::FrameSample;
use monitor::readback::{self, Recording};
use monitor::MonitorError;
use records::{EventRecord, ObserverRecord, StateRecord};
use settings::{ConfigError, Sources};
use thiserror::Error;

/// One control period as recorded.
#[derive(Debug, Clone)]
pub struct Period {
    pub state: StateRecord,
    pub observer: Option<ObserverRecord>,
    /// Every frame the loop took off the bus or wrote in this period, in the order it did.
    pub frames: Vec<FrameSample>,
    /// The transitions of this period.
    pub events: Vec<EventRecord>,
}

/// A recording ready to replay.
#[derive(Debug)]
pub struct Log {
    pub path: PathBuf,
    /// The topic prefix of the recording (`/balanced/state` → `balanced`).
    pub prefix: String,
    /// The daemon's configuration, when the recording holds it.
    pub sources: Option<Sources>,
    /// The periods whose every frame is in the file, from period 0.
    pub periods: Vec<Period>,
    /// Periods at the end left out because their frames may not all be in the file.
    pub incomplete_tail: usize,
    /// Why the file ends early (the logger killed), when it does.
    pub cut_short: Option<String>,
    /// How its messages are encoded (what a counterfactual's output is written in).
    pub encoding: records::Encoding,
}

/// Why a recording cannot be replayed.
#[derive(Debug, Error)]
pub enum LogError {
    #[error(transparent)]
    Read(#[from] MonitorError),
    #[error("{path}: no {what} recorded: nothing to replay (is it a balanced-log recording of the daemon?)")]
    Missing { path: PathBuf, what: &'static str },
    #[error("{path}: the recording starts at period {first}, not at the daemon's first (0): the controller's state before it is unknown; start balanced-log before the daemon")]
    StartsLate { path: PathBuf, first: u64 },
    #[error("{path}: the recording's frames start at frame {first}, not at the daemon's first (0); start balanced-log before the daemon")]
    FramesStartLate { path: PathBuf, first: u64 },
    #[error("{path}: state samples of periods {from} to {to} are missing (the logger fell behind): a replay cannot go past period {from}")]
    StateGap { path: PathBuf, from: u64, to: u64 },
    #[error("{path}: frames {from} to {to} are missing in period {period} (the logger fell behind): a replay cannot go past period {period}")]
    FrameGap {
        path: PathBuf,
        from: u64,
        to: u64,
        period: u64,
    },
    #[error("{path}: frame {seq} belongs to period {period}, which has no state sample")]
    Orphan {
        path: PathBuf,
        seq: u64,
        period: u64,
    },
    #[error("{path}: the recorded configuration: {source}")]
    Config {
        path: PathBuf,
        #[source]
        source: ConfigError,
    },
}

impl Log {
    /// Reads `path` (a finished recording or one cut short) and groups it into periods.
    pub fn read(path: &Path) -> Result<Self, LogError> {
        use readback::Payload;
        let rec = readback::read_partial_of(
            path,
            &[
                Payload::State,
                Payload::Observer,
                Payload::Event,
                Payload::Frame,
            ],
        )?;
        Self::from_recording(path, rec)
    }

    /// Groups a recording read back into periods.
    pub fn from_recording(path: &Path, rec: Recording) -> Result<Self, LogError> {
        let path_buf = path.to_path_buf();
        let missing = |what| LogError::Missing {
            path: path_buf.clone(),
            what,
        };
        let first = rec.states.first().ok_or_else(|| missing("state samples"))?;
        if first.seq != 0 {
            return Err(LogError::StartsLate {
                path: path_buf,
                first: first.seq,
            });
        }
        let last_frame = rec.frames.last().ok_or_else(|| missing("bus frames"))?;
        let sources = match &rec.config {
            Some(text) => {
                Some(
                    Sources::from_toml(path, text).map_err(|source| LogError::Config {
                        path: path_buf.clone(),
                        source,
                    })?,
                )
            }
            None => None,
        };
        let prefix = rec
            .channels
            .iter()
            .find_map(|c| c.topic.strip_suffix("/state"))
            .map_or("balanced", |p| p.trim_start_matches('/'))
            .to_string();

        // A period's frames are all in the file once a frame of a later period is: the logger
        // writes one service's samples in their order, and a file ends only at its tail.
        let complete_below = last_frame.period;
        let mut periods: Vec<Period> = Vec::with_capacity(rec.states.len());
        for state in rec.states {
            let expected = periods.len() as u64;
            if state.seq != expected {
                return Err(LogError::StateGap {
                    path: path_buf,
                    from: expected,
                    to: state.seq - 1,
                });
            }
            periods.push(Period {
                state,
                observer: None,
                frames: Vec::new(),
                events: Vec::new(),
            });
        }
        for (next_frame, frame) in (0u64..).zip(rec.frames) {
            if frame.seq != next_frame {
                if next_frame == 0 {
                    return Err(LogError::FramesStartLate {
                        path: path_buf,
                        first: frame.seq,
                    });
                }
                return Err(LogError::FrameGap {
                    path: path_buf,
                    from: next_frame,
                    to: frame.seq - 1,
                    period: frame.period,
                });
            }
            let Some(period) = periods.get_mut(frame.period as usize) else {
                // Frames of a period whose state sample the file lost at its end.
                if rec.cut_short.is_some() {
                    continue;
                }
                return Err(LogError::Orphan {
                    path: path_buf,
                    seq: frame.seq,
                    period: frame.period,
                });
            };
            period.frames.push(frame);
        }
        for observer in rec.observers {
            if let Some(p) = periods.get_mut(observer.seq as usize) {
                p.observer = Some(observer);
            }
        }
        // An event carries its period's wake-up time.
        let mut k = 0;
        for event in rec.events {
            while k < periods.len() && periods[k].state.t_ns < event.t_ns {
                k += 1;
            }
            if let Some(p) = periods.get_mut(k).filter(|p| p.state.t_ns == event.t_ns) {
                p.events.push(event);
            }
        }
        let keep = (complete_below as usize).min(periods.len());
        let incomplete_tail = periods.len() - keep;
        periods.truncate(keep);
        Ok(Self {
            path: path_buf,
            prefix,
            sources,
            periods,
            incomplete_tail,
            cut_short: rec.cut_short,
            encoding: rec.encoding.unwrap_or_default(),
        })
    }
}
