//! What a subscriber sees of a running daemon: the timing every state sample carries (one per
//! period) and the loop statistics it publishes a few times a second, and how the two agree.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ipc_types::services::{node, subscribe};
use ipc_types::{
    histogram_bucket, histogram_rank_bucket, LoopStatsSample, Mode, ServiceNames, StateSample,
    HISTOGRAM_BUCKETS, NO_SENSOR_FRAME,
};
use serde::Serialize;
use thiserror::Error;

use crate::dist::{Distribution, QUANTILES};

/// One period's timing, as its state sample carried it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodTiming {
    pub seq: u64,
    pub mode: u8,
    pub cause: u8,
    pub wake_ns: u64,
    pub compute_ns: u64,
    pub sense_to_act_ns: Option<u64>,
    pub missed: u64,
}

impl From<&StateSample> for PeriodTiming {
    fn from(s: &StateSample) -> Self {
        Self {
            seq: s.seq,
            mode: s.mode,
            cause: s.cause,
            wake_ns: s.wake_latency_ns.into(),
            compute_ns: s.compute_ns.into(),
            sense_to_act_ns: (s.sense_to_act_ns != NO_SENSOR_FRAME)
                .then_some(s.sense_to_act_ns.into()),
            missed: s.missed_periods.into(),
        }
    }
}

#[derive(Debug, Error)]
pub enum WindowError {
    #[error("iceoryx2: {0}")]
    Ipc(#[from] ipc_types::IpcError),
    #[error("the daemon's {0} service did not appear within {1:?}")]
    NoService(&'static str, Duration),
    #[error("no loop-statistics snapshots bracket {0} state samples in Running; was the run too short or the daemon not running?")]
    NoWindow(usize),
    #[error("the daemon left Running during the window: period {seq} is in {mode}, cause {cause}")]
    LeftRunning {
        seq: u64,
        mode: String,
        cause: String,
    },
    #[error("the loop statistics went backwards between snapshots (cycles {start} → {end}): did the daemon restart?")]
    Backwards { start: u64, end: u64 },
}

/// Everything received, kept by a polling thread.
#[derive(Debug, Default, Clone)]
pub struct Received {
    pub periods: Vec<PeriodTiming>,
    pub stats: Vec<LoopStatsSample>,
}

/// Subscribes to a daemon's state and loop statistics and keeps every sample.
pub struct Collector {
    data: Arc<Mutex<Received>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), WindowError>>>,
}

impl Collector {
    /// Waits up to `timeout` for the daemon's services, then collects until [`Collector::finish`].
    pub fn start(prefix: &str, timeout: Duration) -> Result<Self, WindowError> {
        let names = ServiceNames::new(prefix)?;
        let data = Arc::new(Mutex::new(Received::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let (data, stop) = (Arc::clone(&data), Arc::clone(&stop));
            std::thread::spawn(move || -> Result<(), WindowError> {
                let node = node(&format!("balanced-latency-{}", std::process::id()))?;
                let deadline = Instant::now() + timeout;
                // The daemon creates its services once it runs: retry until then.
                let subscribed = retry_until(deadline, || subscribe::<StateSample>(&node, &names))
                    .ok_or(WindowError::NoService("state", timeout))
                    .and_then(|states| {
                        retry_until(deadline, || subscribe::<LoopStatsSample>(&node, &names))
                            .map(|stats| (states, stats))
                            .ok_or(WindowError::NoService("loop statistics", timeout))
                    });
                let (states, stats) = match subscribed {
                    Ok(pair) => pair,
                    Err(e) => {
                        let _ = ready_tx.send(false);
                        return Err(e);
                    }
                };
                let _ = ready_tx.send(true);
                let mut periods = Vec::with_capacity(1 << 16);
                let mut snapshots = Vec::new();
                while !stop.load(Ordering::Acquire) {
                    // The daemon's subscriber buffer holds 64 periods: poll well within that.
                    while let Ok(Some(s)) = states.receive() {
                        periods.push(PeriodTiming::from(&*s));
                    }
                    while let Ok(Some(s)) = stats.receive() {
                        snapshots.push(*s);
                    }
                    if periods.len() >= 4096 || !snapshots.is_empty() {
                        let mut d = data.lock().unwrap_or_else(|e| e.into_inner());
                        d.periods.append(&mut periods);
                        d.stats.append(&mut snapshots);
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
                let mut d = data.lock().unwrap_or_else(|e| e.into_inner());
                d.periods.append(&mut periods);
                d.stats.append(&mut snapshots);
                Ok(())
            })
        };
        let collector = Self {
            data,
            stop,
            thread: Some(thread),
        };
        match ready_rx.recv() {
            Ok(true) => Ok(collector),
            _ => Err(collector.finish().err().unwrap_or(WindowError::NoWindow(0))),
        }
    }

    /// Seconds of Running seen so far.
    pub fn running_periods(&self) -> usize {
        let d = self.data.lock().unwrap_or_else(|e| e.into_inner());
        d.periods
            .iter()
            .filter(|p| p.mode == Mode::Running.code())
            .count()
    }

    /// Stops collecting and returns what arrived.
    pub fn finish(mut self) -> Result<Received, WindowError> {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.join().unwrap_or(Ok(()))?;
        }
        let d = self.data.lock().unwrap_or_else(|e| e.into_inner());
        Ok(d.clone())
    }
}

impl Drop for Collector {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The periods between two loop-statistics snapshots, both taken while Running.
#[derive(Debug, Clone)]
pub struct Window {
    pub start: LoopStatsSample,
    pub end: LoopStatsSample,
    /// Periods `start.cycles ..end.cycles` that arrived, in order.
    pub periods: Vec<PeriodTiming>,
}

impl Window {
    /// The widest window whose snapshots were both taken after the first `skip` Running
    /// periods and whose every period is a Running one that the collector saw or missed.
    pub fn select(received: &Received, skip: usize) -> Result<Window, WindowError> {
        let mut periods: Vec<PeriodTiming> = received.periods.clone();
        periods.sort_by_key(|p| p.seq);
        periods.dedup_by_key(|p| p.seq);
        let running = Mode::Running.code();
        let first_running = periods
            .iter()
            .filter(|p| p.mode == running)
            .nth(skip)
            .map(|p| p.seq)
            .ok_or(WindowError::NoWindow(periods.len()))?;
        let last_seen = periods.last().map_or(0, |p| p.seq);
        let mut snaps: Vec<&LoopStatsSample> = received
            .stats
            .iter()
            .filter(|s| s.cycles > first_running && s.cycles <= last_seen + 1)
            .collect();
        snaps.sort_by_key(|s| s.cycles);
        let (Some(start), Some(end)) = (snaps.first(), snaps.last()) else {
            return Err(WindowError::NoWindow(periods.len()));
        };
        if end.cycles <= start.cycles {
            return Err(WindowError::NoWindow(periods.len()));
        }
        let inside: Vec<PeriodTiming> = periods
            .into_iter()
            .filter(|p| p.seq >= start.cycles && p.seq < end.cycles)
            .collect();
        if let Some(p) = inside.iter().find(|p| p.mode != running) {
            return Err(WindowError::LeftRunning {
                seq: p.seq,
                mode: Mode::try_from(p.mode)
                    .map_or_else(|_| p.mode.to_string(), |m| m.name().into()),
                cause: ipc_types::Cause::try_from(p.cause)
                    .map_or_else(|_| p.cause.to_string(), |c| c.name().into()),
            });
        }
        Ok(Window {
            start: **start,
            end: **end,
            periods: inside,
        })
    }

    /// The widest window of [`Window::select`]'s kind in which every period reached the
    /// collector (a loaded machine can make a subscriber miss some); `None` if there is none.
    pub fn select_gap_free(received: &Received, skip: usize) -> Option<Window> {
        let widest = Window::select(received, skip).ok()?;
        if widest.lost() == 0 {
            return Some(widest);
        }
        let mut snaps: Vec<LoopStatsSample> = received
            .stats
            .iter()
            .filter(|s| s.cycles >= widest.start.cycles && s.cycles <= widest.end.cycles)
            .copied()
            .collect();
        snaps.sort_by_key(|s| s.cycles);
        let seqs: Vec<u64> = widest.periods.iter().map(|p| p.seq).collect();
        // Runs of consecutive periods, as [first, last + 1).
        let mut runs = Vec::new();
        let mut start = 0;
        for i in 1..=seqs.len() {
            if i == seqs.len() || seqs[i] != seqs[i - 1] + 1 {
                runs.push((seqs[start], seqs[i - 1] + 1));
                start = i;
            }
        }
        let mut best: Option<(LoopStatsSample, LoopStatsSample)> = None;
        for (from, to) in runs {
            let first = snaps.iter().find(|s| s.cycles >= from);
            let last = snaps.iter().rev().find(|s| s.cycles <= to);
            if let (Some(a), Some(b)) = (first, last) {
                let width = b.cycles.saturating_sub(a.cycles);
                if width > 0 && best.is_none_or(|(x, y)| width > y.cycles - x.cycles) {
                    best = Some((*a, *b));
                }
            }
        }
        let (start, end) = best?;
        Some(Window {
            periods: widest
                .periods
                .iter()
                .filter(|p| p.seq >= start.cycles && p.seq < end.cycles)
                .copied()
                .collect(),
            start,
            end,
        })
    }

    /// Periods the daemon ran in the window.
    pub fn cycles(&self) -> u64 {
        self.end.cycles - self.start.cycles
    }

    /// Periods of the window that never reached the collector.
    pub fn lost(&self) -> u64 {
        self.cycles() - self.periods.len() as u64
    }

    pub fn wake(&self) -> Distribution {
        Distribution::new(self.periods.iter().map(|p| p.wake_ns).collect())
    }

    pub fn compute(&self) -> Distribution {
        Distribution::new(self.periods.iter().map(|p| p.compute_ns).collect())
    }

    pub fn sense_to_act(&self) -> Distribution {
        Distribution::new(
            self.periods
                .iter()
                .filter_map(|p| p.sense_to_act_ns)
                .collect(),
        )
    }

    /// Deadlines skipped in the window, as the state samples tell.
    pub fn missed(&self) -> u64 {
        self.periods.iter().map(|p| p.missed).sum()
    }

    /// Periods woken later than one period.
    pub fn late_wakeups(&self) -> u64 {
        self.wake().count_above(self.end.period_ns)
    }

    /// The daemon's own statistics over the window against the per-period samples.
    pub fn agreement(&self) -> Result<Agreement, WindowError> {
        if self.end.cycles < self.start.cycles {
            return Err(WindowError::Backwards {
                start: self.start.cycles,
                end: self.end.cycles,
            });
        }
        let metrics = [
            ("wake-up", &self.start.wakeup, &self.end.wakeup, self.wake()),
            (
                "compute",
                &self.start.compute,
                &self.end.compute,
                self.compute(),
            ),
            (
                "sense-to-act",
                &self.start.sense_to_act,
                &self.end.sense_to_act,
                self.sense_to_act(),
            ),
        ];
        let mut out = Agreement {
            cycles: self.cycles(),
            lost: self.lost(),
            overruns_published: self.end.overruns.saturating_sub(self.start.overruns),
            overruns_sampled: self.missed(),
            metrics: Vec::new(),
        };
        for (name, a, b, exact) in metrics {
            let published = b.since(a).ok_or(WindowError::Backwards {
                start: self.start.cycles,
                end: self.end.cycles,
            })?;
            let mut sampled = [0u64; HISTOGRAM_BUCKETS];
            for &ns in exact.samples() {
                sampled[histogram_bucket(ns)] += 1;
            }
            let quantiles = QUANTILES
                .iter()
                .filter_map(|&(label, q)| {
                    let exact_ns = exact.quantile(q)?;
                    let published_ns = published.quantile_ns(q)?;
                    Some(QuantileCheck {
                        label,
                        exact_ns,
                        published_ns,
                        same_bucket: histogram_rank_bucket(&published.histogram, q)
                            == Some(histogram_bucket(exact_ns)),
                    })
                })
                .collect();
            out.metrics.push(MetricAgreement {
                name,
                published_count: published.count,
                sampled_count: exact.len() as u64,
                histograms_identical: published.histogram == sampled,
                published_max_ns: b.max_ns,
                sampled_max_ns: exact.samples().last().copied().unwrap_or(0),
                quantiles,
            });
        }
        Ok(out)
    }
}

fn retry_until<T, E>(deadline: Instant, mut f: impl FnMut() -> Result<T, E>) -> Option<T> {
    loop {
        if let Ok(v) = f() {
            return Some(v);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// How the published statistics of one duration compare with the per-period samples.
#[derive(Debug, Clone, Serialize)]
pub struct MetricAgreement {
    pub name: &'static str,
    pub published_count: u64,
    pub sampled_count: u64,
    pub histograms_identical: bool,
    /// Largest since the daemon started (the snapshots are cumulative).
    pub published_max_ns: u64,
    pub sampled_max_ns: u64,
    pub quantiles: Vec<QuantileCheck>,
}

#[derive(Debug, Clone, Serialize)]
pub struct QuantileCheck {
    pub label: &'static str,
    /// From the per-period samples.
    pub exact_ns: u64,
    /// The published histogram's bound.
    pub published_ns: u64,
    /// The exact value lies in the bucket the published histogram ranks it in.
    pub same_bucket: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Agreement {
    pub cycles: u64,
    pub lost: u64,
    pub overruns_published: u64,
    pub overruns_sampled: u64,
    pub metrics: Vec<MetricAgreement>,
}

impl Agreement {
    /// Every period seen, and every count, histogram, quantile and maximum consistent.
    pub fn holds(&self) -> bool {
        self.lost == 0
            && self.overruns_published == self.overruns_sampled
            && self.metrics.iter().all(|m| {
                m.histograms_identical
                    && m.published_count == m.sampled_count
                    && m.published_max_ns >= m.sampled_max_ns
                    && m.quantiles.iter().all(|q| q.same_bucket)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn period(seq: u64) -> PeriodTiming {
        PeriodTiming {
            seq,
            mode: Mode::Running.code(),
            cause: 0,
            wake_ns: 20_000 + (seq * 7919) % 50_000,
            compute_ns: 5_000 + seq % 3_000,
            sense_to_act_ns: (!seq.is_multiple_of(10)).then_some(3_000 + seq % 1_000),
            missed: u64::from(seq.is_multiple_of(50)),
        }
    }

    /// A snapshot of the loop's statistics after `cycles` periods of [`period`].
    fn snapshot(cycles: u64) -> LoopStatsSample {
        let mut s = LoopStatsSample {
            cycles,
            period_ns: 1_000_000,
            ..Default::default()
        };
        for p in (0..cycles).map(period) {
            s.overruns += p.missed;
            s.wakeup.count += 1;
            s.compute.count += 1;
            s.wakeup.histogram[histogram_bucket(p.wake_ns)] += 1;
            s.wakeup.max_ns = s.wakeup.max_ns.max(p.wake_ns);
            s.compute.histogram[histogram_bucket(p.compute_ns)] += 1;
            s.compute.max_ns = s.compute.max_ns.max(p.compute_ns);
            if let Some(ns) = p.sense_to_act_ns {
                s.sense_to_act.count += 1;
                s.sense_to_act.histogram[histogram_bucket(ns)] += 1;
                s.sense_to_act.max_ns = s.sense_to_act.max_ns.max(ns);
            }
        }
        s
    }

    fn received(seqs: impl Iterator<Item = u64>, snapshots: &[u64]) -> Received {
        Received {
            periods: seqs.map(period).collect(),
            stats: snapshots.iter().map(|&c| snapshot(c)).collect(),
        }
    }

    #[test]
    fn consistent_statistics_agree() {
        let r = received(0..1000, &[100, 300, 600, 900]);
        let w = Window::select(&r, 50).unwrap();
        assert_eq!((w.start.cycles, w.end.cycles), (100, 900));
        let a = w.agreement().unwrap();
        assert!(a.holds(), "{a:#?}");
        assert_eq!(a.cycles, 800);
        assert_eq!(a.overruns_sampled, 16);
    }

    #[test]
    fn a_published_histogram_off_by_one_sample_disagrees() {
        let mut r = received(0..1000, &[100, 900]);
        r.stats[1].compute.histogram[histogram_bucket(4_000_000)] += 1;
        r.stats[1].compute.count += 1;
        let a = Window::select(&r, 50).unwrap().agreement().unwrap();
        assert!(!a.holds());
        let compute = a.metrics.iter().find(|m| m.name == "compute").unwrap();
        assert!(!compute.histograms_identical);
        assert_eq!(compute.published_count, compute.sampled_count + 1);
    }

    #[test]
    fn lost_periods_are_counted_and_avoided_when_asked() {
        let r = received((0..1000).filter(|&s| s != 450), &[100, 300, 600, 900]);
        let widest = Window::select(&r, 50).unwrap();
        assert_eq!(widest.lost(), 1);
        assert!(!widest.agreement().unwrap().holds());
        let clean = Window::select_gap_free(&r, 50).unwrap();
        assert_eq!((clean.start.cycles, clean.end.cycles), (600, 900));
        assert!(clean.agreement().unwrap().holds());
    }

    #[test]
    fn a_fault_inside_the_window_is_an_error_naming_it() {
        let mut r = received(0..1000, &[100, 900]);
        r.periods[500].mode = Mode::Fault.code();
        r.periods[500].cause = ipc_types::Cause::SensorStale.code();
        let err = Window::select(&r, 50).unwrap_err().to_string();
        assert!(err.contains("Fault") && err.contains("period 500"), "{err}");
    }
}
