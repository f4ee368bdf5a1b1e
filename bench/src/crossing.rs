//! How the daemon's state samples cross to another iceoryx2 domain: one subscriber beside the
//! daemon and one in the other domain, polled by one thread that stamps every arrival on
//! CLOCK_MONOTONIC (the clock of the samples' period start), and what the two sets of arrivals
//! tell over a window of periods: latency and loss.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::{NodeBuilder, NodeName, SignalHandlingMode};
use ipc_types::root::{ConfigSource, IpcRoot};
use ipc_types::services::{node, subscribe};
use ipc_types::{IpcError, ServiceNames, StateSample, Svc};
use serde::Serialize;
use thiserror::Error;

use crate::dist::Distribution;

/// How long the polling thread sleeps between two looks at both subscribers.
pub const POLL: Duration = Duration::from_micros(50);

/// One state sample's arrival at a subscriber.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arrival {
    pub seq: u64,
    /// The period start the sample carries.
    pub t_ns: u64,
    /// CLOCK_MONOTONIC when the subscriber took it.
    pub at_ns: u64,
}

/// Every arrival at both subscribers, in arrival order.
#[derive(Debug, Clone, Default)]
pub struct Arrivals {
    /// Beside the daemon, in its domain.
    pub near: Vec<Arrival>,
    /// In the other domain, behind the bridge.
    pub far: Vec<Arrival>,
}

#[derive(Debug, Error)]
pub enum ProbeError {
    #[error("iceoryx2: {0}")]
    Ipc(#[from] IpcError),
    #[error("the daemon's state service did not appear within {0:?}")]
    NoService(Duration),
}

/// Two subscribers to `{prefix}/state`, one per domain, polled until [`Probe::finish`].
pub struct Probe {
    stop: Arc<AtomicBool>,
    far_count: Arc<AtomicU64>,
    thread: Option<JoinHandle<Result<Arrivals, ProbeError>>>,
}

impl Probe {
    /// Subscribes beside the daemon (this process's domain; waits up to `timeout` for the
    /// service) and, as soon as the service appears there, in the domain of the iceoryx2
    /// configuration `far_config`. The polling thread runs on `cpus` when given.
    pub fn start(
        prefix: &str,
        far_config: &Path,
        cpus: Option<Vec<usize>>,
        timeout: Duration,
    ) -> Result<Self, ProbeError> {
        let names = ServiceNames::new(prefix)?;
        let far_root = IpcRoot::from_file(far_config, ConfigSource::Env(far_config.into()))
            .map_err(IpcError::from)?;
        far_root.ensure().map_err(IpcError::from)?;
        let stop = Arc::new(AtomicBool::new(false));
        let far_count = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let (stop, far_count) = (Arc::clone(&stop), Arc::clone(&far_count));
            let far_path = PathBuf::from(far_config);
            std::thread::spawn(move || -> Result<Arrivals, ProbeError> {
                if let Some(cpus) = &cpus {
                    // Best effort: the arrivals are still stamped where it cannot be moved.
                    let _ = os::thread::set_affinity(cpus);
                }
                fine_timer_slack();
                let opened = open_both(&names, &far_root, &far_path, timeout);
                let (_near_node, near, far_node) = match opened {
                    Ok(pair) => pair,
                    Err(e) => {
                        let _ = ready_tx.send(false);
                        return Err(e);
                    }
                };
                let _ = ready_tx.send(true);
                let mut far = None;
                let mut next_try = Instant::now();
                let mut out = Arrivals {
                    near: Vec::with_capacity(1 << 17),
                    far: Vec::with_capacity(1 << 17),
                };
                while !stop.load(Ordering::Acquire) {
                    // The near side first: a sample that reached the far side in this round
                    // reached the near one no later.
                    while let Ok(Some(s)) = near.receive() {
                        out.near.push(arrival(&s));
                    }
                    if far.is_none() && Instant::now() >= next_try {
                        // The bridge creates the far copy of the service once it runs.
                        far = subscribe::<StateSample>(&far_node, &names).ok();
                        next_try = Instant::now() + Duration::from_millis(20);
                    }
                    if let Some(sub) = &far {
                        let before = out.far.len();
                        while let Ok(Some(s)) = sub.receive() {
                            out.far.push(arrival(&s));
                        }
                        if out.far.len() > before {
                            far_count.store(out.far.len() as u64, Ordering::Release);
                        }
                    }
                    std::thread::sleep(POLL);
                }
                Ok(out)
            })
        };
        let probe = Self {
            stop,
            far_count,
            thread: Some(thread),
        };
        match ready_rx.recv() {
            Ok(true) => Ok(probe),
            _ => Err(probe
                .finish()
                .err()
                .unwrap_or(ProbeError::NoService(timeout))),
        }
    }

    /// State samples received in the far domain so far.
    pub fn far_received(&self) -> u64 {
        self.far_count.load(Ordering::Acquire)
    }

    /// Stops polling and returns every arrival.
    pub fn finish(mut self) -> Result<Arrivals, ProbeError> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            _ => Ok(Arrivals::default()),
        }
    }
}

impl Drop for Probe {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

type StateSubscriber = iceoryx2::port::subscriber::Subscriber<Svc, StateSample, ()>;

fn open_both(
    names: &ServiceNames,
    far_root: &IpcRoot,
    far_path: &Path,
    timeout: Duration,
) -> Result<(Node<Svc>, StateSubscriber, Node<Svc>), ProbeError> {
    let pid = std::process::id();
    let near_node = node(&format!("balanced-latency-{pid}-near"))?;
    let far_name = format!("balanced-latency-{pid}-far");
    let far_node = NodeBuilder::new()
        .config(far_root.iceoryx2())
        .name(&NodeName::new(&far_name).map_err(|_| IpcError::InvalidName(far_name.clone()))?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|failure| IpcError::Node {
            failure,
            root: format!("{} (from {})", far_root.dir().display(), far_path.display()),
        })?;
    let deadline = Instant::now() + timeout;
    let near = loop {
        match subscribe::<StateSample>(&near_node, names) {
            Ok(s) => break s,
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            Err(_) => return Err(ProbeError::NoService(timeout)),
        }
    };
    Ok((near_node, near, far_node))
}

fn arrival(s: &StateSample) -> Arrival {
    Arrival {
        seq: s.seq,
        t_ns: s.t_ns,
        at_ns: os::clock::monotonic_ns(),
    }
}

/// Sleeps of [`POLL`] end within a µs of it rather than within the default 50 µs of slack.
fn fine_timer_slack() {
    // Best effort, this thread only; a kernel without the file keeps the default slack.
    let _ = std::fs::write("/proc/thread-self/timerslack_ns", "1000");
}

/// What crossed over a window of periods `[from_seq, to_seq)`.
#[derive(Debug, Clone, Default)]
pub struct Crossing {
    /// Far arrival − near arrival, per period both subscribers received.
    pub near_to_far: Distribution,
    /// Far arrival − period start, per period the far subscriber received.
    pub start_to_far: Distribution,
    pub counts: CrossingCounts,
}

/// The counts of a [`Crossing`], which pool over rounds by adding.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CrossingCounts {
    /// Periods in the window.
    pub periods: u64,
    /// Periods of the window the near subscriber received.
    pub near_seen: u64,
    /// Periods of the window the far subscriber received.
    pub far_received: u64,
    /// Periods the near subscriber received that never reached the far one.
    pub lost: u64,
    /// The window's length, ns (periods × period).
    pub window_ns: u64,
}

impl CrossingCounts {
    pub fn add(&mut self, other: &CrossingCounts) {
        self.periods += other.periods;
        self.near_seen += other.near_seen;
        self.far_received += other.far_received;
        self.lost += other.lost;
        self.window_ns += other.window_ns;
    }

    /// [`CrossingCounts::lost`] as a percentage of [`CrossingCounts::near_seen`].
    pub fn lost_percent(&self) -> f64 {
        100.0 * self.lost as f64 / self.near_seen.max(1) as f64
    }

    /// Samples of the window received on the far side per second.
    pub fn far_rate_hz(&self) -> f64 {
        if self.window_ns == 0 {
            return 0.0;
        }
        self.far_received as f64 * 1e9 / self.window_ns as f64
    }
}

impl Crossing {
    pub fn merged(&self, other: &Crossing) -> Crossing {
        let mut counts = self.counts;
        counts.add(&other.counts);
        Crossing {
            near_to_far: self.near_to_far.merged(&other.near_to_far),
            start_to_far: self.start_to_far.merged(&other.start_to_far),
            counts,
        }
    }
}

/// The first arrival of every seq in `[from, to)`, by seq.
fn firsts(arrivals: &[Arrival], from: u64, to: u64) -> Vec<Arrival> {
    let mut inside: Vec<Arrival> = arrivals
        .iter()
        .filter(|a| a.seq >= from && a.seq < to)
        .copied()
        .collect();
    // Stable: of two arrivals of one seq, the earlier stays first.
    inside.sort_by_key(|a| a.seq);
    inside.dedup_by_key(|a| a.seq);
    inside
}

impl Arrivals {
    /// Latency and loss over the periods `[from_seq, to_seq)` of `period_ns` each.
    pub fn crossing(&self, from_seq: u64, to_seq: u64, period_ns: u64) -> Crossing {
        let near = firsts(&self.near, from_seq, to_seq);
        let far = firsts(&self.far, from_seq, to_seq);
        let mut near_to_far = Vec::with_capacity(far.len());
        let mut lost = 0;
        let mut j = 0;
        for n in &near {
            while j < far.len() && far[j].seq < n.seq {
                j += 1;
            }
            match far.get(j) {
                Some(f) if f.seq == n.seq => near_to_far.push(f.at_ns.saturating_sub(n.at_ns)),
                _ => lost += 1,
            }
        }
        let periods = to_seq.saturating_sub(from_seq);
        Crossing {
            near_to_far: Distribution::new(near_to_far),
            start_to_far: Distribution::new(
                far.iter().map(|f| f.at_ns.saturating_sub(f.t_ns)).collect(),
            ),
            counts: CrossingCounts {
                periods,
                near_seen: near.len() as u64,
                far_received: far.len() as u64,
                lost,
                window_ns: periods * period_ns,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(seq: u64, delay_ns: u64) -> Arrival {
        Arrival {
            seq,
            t_ns: seq * 1_000_000,
            at_ns: seq * 1_000_000 + delay_ns,
        }
    }

    #[test]
    fn latency_and_loss_over_the_window_only() {
        let arrivals = Arrivals {
            near: (0..100).map(|s| at(s, 20_000)).collect(),
            // 10 and 11 never cross; 12 crosses twice, the first arrival counts.
            far: (0..100)
                .filter(|s| *s != 10 && *s != 11)
                .map(|s| at(s, 20_000 + 500_000 + s))
                .chain([at(12, 9_000_000)])
                .collect(),
        };
        let c = arrivals.crossing(5, 95, 1_000_000);
        assert_eq!(
            c.counts,
            CrossingCounts {
                periods: 90,
                near_seen: 90,
                far_received: 88,
                lost: 2,
                window_ns: 90_000_000,
            }
        );
        assert_eq!(c.near_to_far.len(), 88);
        assert_eq!(c.near_to_far.samples()[0], 500_005);
        assert_eq!(*c.near_to_far.samples().last().unwrap(), 500_094);
        assert_eq!(c.start_to_far.samples()[0], 520_005);
        assert!((c.counts.lost_percent() - 100.0 * 2.0 / 90.0).abs() < 1e-9);
        assert!((c.counts.far_rate_hz() - 88.0 / 0.09).abs() < 1e-6);
    }

    #[test]
    fn a_period_only_the_far_side_saw_counts_as_received_not_lost() {
        let arrivals = Arrivals {
            near: vec![at(1, 10), at(3, 10)],
            far: vec![at(1, 100), at(2, 100), at(3, 100)],
        };
        let c = arrivals.crossing(0, 4, 1_000);
        assert_eq!((c.counts.near_seen, c.counts.far_received), (2, 3));
        assert_eq!(c.counts.lost, 0);
        assert_eq!(c.near_to_far.samples(), &[90, 90]);
        assert_eq!(c.start_to_far.len(), 3);
        let pooled = c.merged(&c);
        assert_eq!(pooled.counts.far_received, 6);
        assert_eq!(pooled.near_to_far.len(), 4);
    }
}
