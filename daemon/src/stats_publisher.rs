//! The statistics part of the daemon: the loop's timing and counters, read from the wait-free
//! hand-off the control thread writes every period, published on the loop-statistics service
//! every `ipc.stats_interval_ms`, and summed up in the log line the daemon ends with.

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use ipc_types::{LoopStatsSample, Svc};

use crate::ipc::stats_sample;
use crate::loop_stats::{DurationStats, LoopStats, SnapshotReader};

/// The reading end of the loop's statistics.
pub type StatsReader = SnapshotReader<LoopStats, { LoopStats::WORDS }>;

/// The periodic publisher of the loop's statistics.
pub struct StatsPublisher {
    publisher: Publisher<Svc, LoopStatsSample, ()>,
    reader: StatsReader,
    every: Duration,
    last: Instant,
    seq: u64,
}

impl StatsPublisher {
    /// Starts the interval now: the first sample goes out `every` from here.
    pub fn start(
        publisher: Publisher<Svc, LoopStatsSample, ()>,
        reader: StatsReader,
        every: Duration,
    ) -> Self {
        Self {
            publisher,
            reader,
            every,
            last: Instant::now(),
            seq: 0,
        }
    }

    /// Publishes a sample stamped `now_ns` (the loop's clock) when one is due; returns the
    /// statistics as they are now.
    pub fn tick(&mut self, now_ns: u64) -> LoopStats {
        let stats = self.reader.read();
        if self.last.elapsed() >= self.every {
            self.last = Instant::now();
            let _ = self
                .publisher
                .send_copy(stats_sample(self.seq, now_ns, &stats));
            self.seq += 1;
        }
        stats
    }

    /// The daemon's last log line: the whole run's cycles, counters and latencies, and whether
    /// the drives were ever commanded (a daemon that never armed, or only heard another
    /// controller, sent them nothing).
    pub fn stop(self) {
        let stats = self.reader.read();
        let us = |ns: Option<u64>| ns.map_or(f64::NAN, |ns| ns as f64 * 1e-3);
        let summary = |d: &DurationStats| {
            format!(
                "min {:.1} / mean {:.1} / p99 <= {:.1} / p99.9 <= {:.1} / max {:.1} us",
                us(d.min()),
                d.mean_ns().map_or(f64::NAN, |m| m * 1e-3),
                us(d.quantile_ns(0.99)),
                us(d.quantile_ns(0.999)),
                us(d.max())
            )
        };
        let drives = if stats.counters.frames_out > 0 {
            "drives commanded idle"
        } else {
            "nothing was sent to the drives"
        };
        tracing::info!(
            cycles = stats.cycles,
            overruns = stats.overruns,
            late_periods = stats.counters.late_periods,
            clamped_steps = stats.counters.clamped_steps,
            repeated_stamps = stats.counters.repeated_stamps,
            frames_in = stats.counters.frames_in,
            frames_out = stats.counters.frames_out,
            decode_errors = stats.counters.decode_errors,
            enobufs = stats.counters.enobufs,
            wakeup = %summary(&stats.wake_latency),
            compute = %summary(&stats.compute),
            sensor_to_actuation = %summary(&stats.sensor_to_actuation),
            "stopped: {drives}"
        );
    }
}
