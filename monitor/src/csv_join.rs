//! The CSV file `balanced-log --csv` writes: each state sample joined with the observer sample
//! of its control period and the newest truth sample taken no later than it, with a bounded
//! wait for both.

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use ipc_types::{ObserverSample, StateSample, TruthSample};
use records::{CsvRow, ObserverRecord, StateRecord, TruthRecord};

use crate::MonitorError;

/// Which of the joined services are attached.
#[derive(Debug, Clone, Copy)]
pub struct Attached {
    pub observer: bool,
    pub truth: bool,
}

/// State rows wait for their observer sample at most this many control periods.
const MAX_PENDING: usize = 256;
/// Observer samples kept for the join.
const OBSERVER_WINDOW: usize = 512;

/// Joins state with observer (by sequence number) and truth (by time) and writes CSV rows.
pub struct CsvJoin {
    writer: csv::Writer<BufWriter<File>>,
    pending: VecDeque<StateSample>,
    observers: VecDeque<ObserverSample>,
    truths: VecDeque<TruthSample>,
    t0: Option<u64>,
    /// Rows written so far.
    pub rows: u64,
}

impl CsvJoin {
    /// Creates (or truncates) the CSV file at `path`.
    pub fn create(path: &Path) -> Result<Self, MonitorError> {
        let file = File::create(path).map_err(|source| MonitorError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            writer: csv::Writer::from_writer(BufWriter::new(file)),
            pending: VecDeque::with_capacity(MAX_PENDING + 1),
            observers: VecDeque::with_capacity(OBSERVER_WINDOW + 1),
            truths: VecDeque::with_capacity(OBSERVER_WINDOW + 1),
            t0: None,
            rows: 0,
        })
    }

    /// Queues a state sample for its row.
    pub fn state(&mut self, s: &StateSample) {
        self.pending.push_back(*s);
    }

    /// Keeps an observer sample for the join (the newest 512).
    pub fn observer(&mut self, o: &ObserverSample) {
        self.observers.push_back(*o);
        if self.observers.len() > OBSERVER_WINDOW {
            self.observers.pop_front();
        }
    }

    /// Keeps a truth sample for the join (the newest 512).
    pub fn truth(&mut self, t: &TruthSample) {
        self.truths.push_back(*t);
        if self.truths.len() > OBSERVER_WINDOW {
            self.truths.pop_front();
        }
    }

    /// Writes the rows that can be joined now; with `all`, every pending row.
    /// A row waits for the observer sample of its period and for a truth sample at least as
    /// new, unless those services are not attached or it has waited `MAX_PENDING` periods.
    pub fn flush(&mut self, all: bool, attached: Attached) -> Result<(), MonitorError> {
        while let Some(state) = self.pending.front().copied() {
            let exact = self.observers.iter().rev().find(|o| o.seq == state.seq);
            let newest_seq = self.observers.back().map(|o| o.seq);
            let observer_ready =
                exact.is_some() || !attached.observer || newest_seq.is_some_and(|n| n > state.seq);
            let truth_ready =
                !attached.truth || self.truths.back().is_some_and(|t| t.t_ns >= state.t_ns);
            let ready = all || self.pending.len() > MAX_PENDING || (observer_ready && truth_ready);
            if !ready {
                break;
            }
            let observer = exact.copied().or_else(|| {
                self.observers
                    .iter()
                    .rev()
                    .find(|o| o.seq < state.seq)
                    .copied()
            });
            self.pending.pop_front();
            self.write(&state, observer)?;
        }
        Ok(())
    }

    fn write(
        &mut self,
        s: &StateSample,
        observer: Option<ObserverSample>,
    ) -> Result<(), MonitorError> {
        let t0 = *self.t0.get_or_insert(s.t_ns);
        // The newest truth sample taken no later than the state sample.
        let truth = self.truths.iter().rev().find(|t| t.t_ns <= s.t_ns);
        let row = CsvRow::join(
            t0,
            StateRecord::from(s),
            observer.as_ref().map(ObserverRecord::from).as_ref(),
            truth.map(TruthRecord::from).as_ref(),
        );
        self.writer
            .serialize(&row)
            .map_err(|e| MonitorError::Csv(e.to_string()))?;
        self.rows += 1;
        Ok(())
    }

    /// Writes every pending row and flushes the file; returns the rows written.
    pub fn finish(mut self, attached: Attached) -> Result<u64, MonitorError> {
        self.flush(true, attached)?;
        self.writer
            .flush()
            .map_err(|e| MonitorError::Csv(e.to_string()))?;
        Ok(self.rows)
    }
}
