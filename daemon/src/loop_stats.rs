//! Statistics of the real-time loop, accumulated on the RT thread without allocation, and a
//! seqlock that hands consistent snapshots of them to any number of non-RT readers without ever
//! making the writer wait.
//!
//! Histograms use the buckets of the IPC payload ([`ipc_types::histogram`]): log-linear, 8 per
//! octave from 1 µs to 134 ms, so a percentile read off them is within 12.5 %.

use std::marker::PhantomData;
use std::sync::atomic::{fence, AtomicU64, Ordering};
use std::sync::Arc;

use control::timing::{PeriodTiming, StepKind};
use ipc_types::HISTOGRAM_BUCKETS;

use crate::rt::Tick;

/// Running min / mean / max and a histogram of one duration, in nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DurationStats {
    pub count: u64,
    pub sum_ns: u64,
    /// `u64::MAX` while empty.
    pub min_ns: u64,
    pub max_ns: u64,
    pub buckets: [u64; HISTOGRAM_BUCKETS],
}

impl Default for DurationStats {
    fn default() -> Self {
        Self {
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            buckets: [0; HISTOGRAM_BUCKETS],
        }
    }
}

impl DurationStats {
    /// Words in the seqlock encoding.
    pub const WORDS: usize = 4 + HISTOGRAM_BUCKETS;

    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
        self.buckets[ipc_types::histogram_bucket(ns)] += 1;
    }

    pub fn min(&self) -> Option<u64> {
        (self.count > 0).then_some(self.min_ns)
    }

    pub fn max(&self) -> Option<u64> {
        (self.count > 0).then_some(self.max_ns)
    }

    pub fn mean_ns(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_ns as f64 / self.count as f64)
    }

    /// An upper bound on the `q`-quantile, see [`ipc_types::histogram_quantile_ns`]; `None`
    /// while empty.
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        ipc_types::histogram_quantile_ns(&self.buckets, self.max_ns, q)
    }

    fn write_words(&self, w: &mut Words<'_>) {
        w.put(self.count);
        w.put(self.sum_ns);
        w.put(self.min_ns);
        w.put(self.max_ns);
        for &b in &self.buckets {
            w.put(b);
        }
    }

    fn read_words(r: &mut Words<'_>) -> Self {
        let mut s = Self {
            count: r.take(),
            sum_ns: r.take(),
            min_ns: r.take(),
            max_ns: r.take(),
            buckets: [0; HISTOGRAM_BUCKETS],
        };
        for b in &mut s.buckets {
            *b = r.take();
        }
        s
    }
}

/// Event counters the loop increments.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub frames_in: u64,
    pub frames_out: u64,
    pub bus_errors: u64,
    /// Frames dropped (received but not used, or not sent).
    pub drops: u64,
    /// Writes refused with ENOBUFS (full transmit queue).
    pub enobufs: u64,
    pub decode_errors: u64,
    pub stale_sensor_events: u64,
    /// Periods that came more than 1.5 nominal periods after the previous one
    /// ([`control::timing`]: a late wake-up or skipped deadlines).
    pub late_periods: u64,
    /// Periods more than [`control::timing::MAX_STEP_PERIODS`] after the previous one.
    pub clamped_steps: u64,
    /// Periods stamped no later than the previous one.
    pub repeated_stamps: u64,
}

impl Counters {
    pub const WORDS: usize = 10;

    fn write_words(&self, w: &mut Words<'_>) {
        for v in [
            self.frames_in,
            self.frames_out,
            self.bus_errors,
            self.drops,
            self.enobufs,
            self.decode_errors,
            self.stale_sensor_events,
            self.late_periods,
            self.clamped_steps,
            self.repeated_stamps,
        ] {
            w.put(v);
        }
    }

    fn read_words(r: &mut Words<'_>) -> Self {
        Self {
            frames_in: r.take(),
            frames_out: r.take(),
            bus_errors: r.take(),
            drops: r.take(),
            enobufs: r.take(),
            decode_errors: r.take(),
            stale_sensor_events: r.take(),
            late_periods: r.take(),
            clamped_steps: r.take(),
            repeated_stamps: r.take(),
        }
    }
}

/// Everything the loop reports about itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopStats {
    pub period_ns: u64,
    /// Ticks served.
    pub cycles: u64,
    /// Periods missed: deadlines the timer skipped.
    pub overruns: u64,
    /// Wake-up time minus deadline.
    pub wake_latency: DurationStats,
    /// Wake-up to the end of the cycle's work.
    pub compute: DurationStats,
    /// Newest sensor frame used in a cycle to the torque write of that cycle.
    pub sensor_to_actuation: DurationStats,
    pub counters: Counters,
}

impl LoopStats {
    /// Words in the seqlock encoding.
    pub const WORDS: usize = 3 + 3 * DurationStats::WORDS + Counters::WORDS;

    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            ..Self::default()
        }
    }

    /// Count a tick: one cycle, its missed periods and its wake-up latency.
    pub fn record_tick(&mut self, tick: &Tick) {
        self.cycles += 1;
        self.overruns += tick.missed;
        self.wake_latency.record(tick.latency_ns);
    }

    /// Count how a period's step was judged (the step from the previous period's stamp).
    pub fn record_timing(&mut self, timing: &PeriodTiming) {
        let c = &mut self.counters;
        match timing.kind {
            StepKind::First | StepKind::Regular => {}
            StepKind::Late => c.late_periods += 1,
            StepKind::Clamped => {
                c.late_periods += 1;
                c.clamped_steps += 1;
            }
            StepKind::Repeated => c.repeated_stamps += 1,
        }
    }

    pub fn record_compute(&mut self, ns: u64) {
        self.compute.record(ns);
    }

    pub fn record_sensor_to_actuation(&mut self, ns: u64) {
        self.sensor_to_actuation.record(ns);
    }
}

impl AsWords<{ LoopStats::WORDS }> for LoopStats {
    fn to_words(&self) -> [u64; LoopStats::WORDS] {
        let mut out = [0; LoopStats::WORDS];
        let mut w = Words::new(&mut out);
        w.put(self.period_ns);
        w.put(self.cycles);
        w.put(self.overruns);
        self.wake_latency.write_words(&mut w);
        self.compute.write_words(&mut w);
        self.sensor_to_actuation.write_words(&mut w);
        self.counters.write_words(&mut w);
        out
    }

    fn from_words(words: &[u64; LoopStats::WORDS]) -> Self {
        let mut copy = *words;
        let mut r = Words::new(&mut copy);
        Self {
            period_ns: r.take(),
            cycles: r.take(),
            overruns: r.take(),
            wake_latency: DurationStats::read_words(&mut r),
            compute: DurationStats::read_words(&mut r),
            sensor_to_actuation: DurationStats::read_words(&mut r),
            counters: Counters::read_words(&mut r),
        }
    }
}

/// A cursor over a word buffer; `put` and `take` stop silently at the end, and the tests check
/// that each type's `WORDS` matches what it writes.
struct Words<'a> {
    buf: &'a mut [u64],
    at: usize,
}

impl<'a> Words<'a> {
    fn new(buf: &'a mut [u64]) -> Self {
        Self { buf, at: 0 }
    }
    fn put(&mut self, v: u64) {
        if let Some(slot) = self.buf.get_mut(self.at) {
            *slot = v;
        }
        self.at += 1;
    }
    fn take(&mut self) -> u64 {
        let v = self.buf.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        v
    }
}

// ---------------------------------------------------------------------------------------------
// Seqlock hand-off
// ---------------------------------------------------------------------------------------------

/// A value that round-trips through `N` words, so the seqlock can copy it with atomic loads and
/// stores only (a racing plain copy of a struct would be a data race).
pub trait AsWords<const N: usize>: Copy {
    fn to_words(&self) -> [u64; N];
    fn from_words(words: &[u64; N]) -> Self;
}

struct SeqLock<const N: usize> {
    /// Odd while a write is in progress; `seq / 2` is the number of completed publications.
    seq: AtomicU64,
    words: [AtomicU64; N],
}

/// Create a single-writer, multi-reader hand-off holding `initial`.
pub fn handoff<T: AsWords<N>, const N: usize>(
    initial: &T,
) -> (SnapshotWriter<T, N>, SnapshotReader<T, N>) {
    let w = initial.to_words();
    let lock = Arc::new(SeqLock {
        seq: AtomicU64::new(0),
        words: std::array::from_fn(|i| AtomicU64::new(w[i])),
    });
    (
        SnapshotWriter {
            lock: Arc::clone(&lock),
            _t: PhantomData,
        },
        SnapshotReader {
            lock,
            _t: PhantomData,
        },
    )
}

/// The hand-off for [`LoopStats`].
pub fn stats_handoff(
    initial: &LoopStats,
) -> (
    SnapshotWriter<LoopStats, { LoopStats::WORDS }>,
    SnapshotReader<LoopStats, { LoopStats::WORDS }>,
) {
    handoff(initial)
}

/// The writing end: one per hand-off (not `Clone`), used from the RT thread.
pub struct SnapshotWriter<T, const N: usize> {
    lock: Arc<SeqLock<N>>,
    _t: PhantomData<fn(T)>,
}

impl<T: AsWords<N>, const N: usize> SnapshotWriter<T, N> {
    /// Publish a snapshot. Wait-free (N relaxed stores and three on the sequence), no allocation.
    pub fn publish(&mut self, value: &T) {
        let words = value.to_words();
        let lock = &*self.lock;
        // Only this writer changes `seq`, so a relaxed read of it is exact.
        let seq = lock.seq.load(Ordering::Relaxed);
        lock.seq.store(seq.wrapping_add(1), Ordering::Relaxed);
        // Orders the odd sequence before the data: a reader that sees any new word also sees an
        // odd or newer sequence on its second read.
        fence(Ordering::Release);
        for (slot, &w) in lock.words.iter().zip(words.iter()) {
            slot.store(w, Ordering::Relaxed);
        }
        lock.seq.store(seq.wrapping_add(2), Ordering::Release);
    }
}

/// A reading end. Clone it for every reader thread; readers never delay the writer.
pub struct SnapshotReader<T, const N: usize> {
    lock: Arc<SeqLock<N>>,
    _t: PhantomData<fn() -> T>,
}

impl<T, const N: usize> Clone for SnapshotReader<T, N> {
    fn clone(&self) -> Self {
        Self {
            lock: Arc::clone(&self.lock),
            _t: PhantomData,
        }
    }
}

impl<T: AsWords<N>, const N: usize> SnapshotReader<T, N> {
    /// One attempt: the snapshot and the number of publications it follows, or `None` when a
    /// write overlapped the read.
    pub fn try_read(&self) -> Option<(u64, T)> {
        let lock = &*self.lock;
        let before = lock.seq.load(Ordering::Acquire);
        if before % 2 == 1 {
            return None;
        }
        let mut words = [0u64; N];
        for (w, slot) in words.iter_mut().zip(lock.words.iter()) {
            *w = slot.load(Ordering::Relaxed);
        }
        // Orders the data loads before the second sequence load.
        fence(Ordering::Acquire);
        let after = lock.seq.load(Ordering::Relaxed);
        (before == after).then(|| (before / 2, T::from_words(&words)))
    }

    /// The latest snapshot, retrying while writes overlap (yielding after a few spins, since the
    /// writer may be preempted mid-write).
    pub fn read_versioned(&self) -> (u64, T) {
        let mut attempts: u32 = 0;
        loop {
            if let Some(v) = self.try_read() {
                return v;
            }
            attempts = attempts.saturating_add(1);
            if attempts < 64 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    pub fn read(&self) -> T {
        self.read_versioned().1
    }

    /// Publications so far (changes whenever a new snapshot is available).
    pub fn version(&self) -> u64 {
        self.lock.seq.load(Ordering::Acquire) / 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_mean_max_and_quantiles() {
        let mut s = DurationStats::default();
        assert_eq!(s.min(), None);
        assert_eq!(s.mean_ns(), None);
        assert_eq!(s.quantile_ns(0.5), None);
        // 98 samples of 30 µs, one of 150 µs, one 8 ms stall.
        for _ in 0..98 {
            s.record(30_000);
        }
        s.record(150_000);
        s.record(8_000_000);
        assert_eq!(s.count, 100);
        assert_eq!(s.min(), Some(30_000));
        assert_eq!(s.max(), Some(8_000_000));
        let mean = s.mean_ns().unwrap();
        assert!((mean - (98.0 * 30e3 + 150e3 + 8e6) / 100.0).abs() < 1e-6);
        let bucket = ipc_types::histogram_bucket;
        assert_eq!(s.buckets[bucket(30_000)], 98);
        assert_eq!(s.buckets[bucket(150_000)], 1);
        assert_eq!(s.buckets[bucket(8_000_000)], 1);
        assert_eq!(s.buckets.iter().sum::<u64>(), 100);
        let upper = |ns| ipc_types::HISTOGRAM_UPPER_NS[bucket(ns)];
        assert_eq!(s.quantile_ns(0.5), Some(upper(30_000)));
        assert_eq!(s.quantile_ns(0.98), Some(upper(30_000)));
        assert_eq!(s.quantile_ns(0.99), Some(upper(150_000)));
        assert_eq!(s.quantile_ns(1.0), Some(8_000_000));
    }

    #[test]
    fn quantile_of_the_unbounded_bucket_is_the_maximum() {
        let mut s = DurationStats::default();
        s.record(3_000_000_000);
        assert_eq!(s.quantile_ns(0.5), Some(3_000_000_000));
    }

    #[test]
    fn ticks_count_cycles_overruns_and_latency() {
        let mut stats = LoopStats::new(2_000_000);
        let tick = |missed, latency_ns| Tick {
            seq: 0,
            deadline_ns: 0,
            woke_ns: latency_ns,
            latency_ns,
            missed,
        };
        stats.record_tick(&tick(0, 20_000));
        stats.record_tick(&tick(3, 9_000));
        assert_eq!(stats.cycles, 2);
        assert_eq!(stats.overruns, 3);
        assert_eq!(stats.wake_latency.max(), Some(20_000));
        assert_eq!(stats.period_ns, 2_000_000);
    }

    #[test]
    fn period_timing_is_counted_by_kind() {
        use control::timing::period_timing;
        let mut stats = LoopStats::new(1_000_000);
        let h = 1e-3;
        let mut prev = None;
        // On time, jittered, a missed period, a 100 ms stall, a repeated stamp, a clock going
        // back, then 50 late periods in a row.
        let mut stamps = vec![0, 1_000_000, 2_050_000, 4_050_000, 104_050_000, 104_050_000];
        stamps.push(104_000_000);
        stamps.extend((1..=50).map(|k| 104_000_000 + k * 1_600_000));
        for now in stamps {
            stats.record_timing(&period_timing(prev, now, 1_000_000, h));
            prev = Some(now);
        }
        let c = stats.counters;
        assert_eq!(
            (c.late_periods, c.clamped_steps, c.repeated_stamps),
            (1 + 1 + 50, 1, 2)
        );
    }

    fn distinct_stats(k: u64) -> LoopStats {
        let w: [u64; LoopStats::WORDS] =
            std::array::from_fn(|i| k.wrapping_mul(0x9E37_79B9).wrapping_add(i as u64 * 7 + 1));
        LoopStats::from_words(&w)
    }

    #[test]
    fn the_word_encoding_round_trips_every_field() {
        let s = distinct_stats(12345);
        let words = s.to_words();
        // Every word is distinct, so a field written twice or not at all would show.
        let mut sorted = words.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), LoopStats::WORDS);
        assert_eq!(LoopStats::from_words(&words), s);
        assert_eq!(LoopStats::from_words(&words).to_words(), words);
    }

    /// Every field of the snapshot is derived from `cycles`, so a torn read shows as a mismatch.
    fn snapshot_for(k: u64) -> LoopStats {
        let mut s = LoopStats::new(1_000_000 + k);
        s.cycles = k;
        s.overruns = k.wrapping_mul(3);
        for (i, d) in [
            &mut s.wake_latency,
            &mut s.compute,
            &mut s.sensor_to_actuation,
        ]
        .into_iter()
        .enumerate()
        {
            d.count = k + i as u64;
            d.sum_ns = k.wrapping_mul(1000 + i as u64);
            d.min_ns = k / 2;
            d.max_ns = k.wrapping_mul(2);
            for (b, v) in d.buckets.iter_mut().enumerate() {
                *v = k ^ (b as u64 + 16 * i as u64);
            }
        }
        let c = &mut s.counters;
        c.frames_in = k.wrapping_mul(4);
        c.frames_out = k.wrapping_mul(2);
        c.bus_errors = k % 7;
        c.drops = k % 11;
        c.enobufs = k % 13;
        c.decode_errors = k % 17;
        c.stale_sensor_events = !k;
        c.late_periods = k % 19;
        c.clamped_steps = k % 23;
        c.repeated_stamps = k % 29;
        s
    }

    #[test]
    fn readers_see_only_whole_snapshots_while_the_writer_hammers() {
        const READERS: usize = 3;
        const MIN_PUBLICATIONS: u64 = 200_000;
        // Each reader must see this many different snapshots, so the test cannot pass vacuously.
        const MIN_DISTINCT: u64 = 1_000;
        let (mut writer, reader) = stats_handoff(&snapshot_for(0));
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let satisfied = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let readers: Vec<_> = (0..READERS)
            .map(|_| {
                let reader = reader.clone();
                let (done, satisfied) = (Arc::clone(&done), Arc::clone(&satisfied));
                std::thread::spawn(move || {
                    let (mut last_version, mut last_cycles, mut distinct) = (0, 0, 0u64);
                    while !done.load(Ordering::Acquire) {
                        let (version, s) = reader.read_versioned();
                        assert_eq!(s, snapshot_for(s.cycles), "torn snapshot at {}", s.cycles);
                        assert!(version >= last_version, "version went backwards");
                        assert!(s.cycles >= last_cycles, "snapshot went backwards");
                        // Publication n carries cycles = n.
                        assert_eq!(s.cycles, version);
                        if s.cycles != last_cycles {
                            distinct += 1;
                            if distinct == MIN_DISTINCT {
                                satisfied.fetch_add(1, Ordering::AcqRel);
                            }
                        }
                        (last_version, last_cycles) = (version, s.cycles);
                    }
                    distinct
                })
            })
            .collect();
        let mut k = 0;
        // A reader that failed stops early; stop writing then, so its panic is reported.
        while (k < MIN_PUBLICATIONS || satisfied.load(Ordering::Acquire) < READERS)
            && !readers.iter().any(|r| r.is_finished())
        {
            k += 1;
            writer.publish(&snapshot_for(k));
        }
        done.store(true, Ordering::Release);
        for r in readers {
            let distinct = r.join().expect("reader thread panicked");
            assert!(distinct >= MIN_DISTINCT);
        }
        assert_eq!(reader.version(), k);
        assert_eq!(reader.read(), snapshot_for(k));
    }

    #[test]
    fn try_read_refuses_during_a_write() {
        let (_writer, reader) = stats_handoff(&LoopStats::new(1));
        // Simulate a writer stopped halfway: odd sequence.
        reader.lock.seq.store(1, Ordering::SeqCst);
        assert!(reader.try_read().is_none());
        reader.lock.seq.store(2, Ordering::SeqCst);
        assert_eq!(reader.try_read().map(|(v, _)| v), Some(1));
    }
}
