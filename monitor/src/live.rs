//! `balanced-monitor`'s model: the newest sample of every service, the last transition and the
//! last fault, rendered as text or JSON.

use std::fmt::Write as _;

use iceoryx2::prelude::*;
use ipc_types::services::Svc;
use ipc_types::{
    Cause, EventSample, HealthSample, LoopStatsSample, Mode, ObserverSample, ServiceNames,
    StateSample, TruthSample,
};
use serde::Serialize;

use crate::health_view::render_health;
use crate::tap::{client_node, monotonic_ns, Slot};
use crate::MonitorError;
use records::{
    EventRecord, HealthRecord, LatencyRecord, LoopStatsRecord, ObserverRecord, StateRecord,
    TruthRecord,
};

/// Which services are attached.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Attached {
    pub state: bool,
    pub observer: bool,
    pub loop_stats: bool,
    pub events: bool,
    pub truth: bool,
    pub health: bool,
}

/// One view of the robot, as `--once --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub prefix: String,
    /// CLOCK_MONOTONIC when the snapshot was taken, ns.
    pub t_ns: u64,
    pub attached: Attached,
    /// The daemon's services have lost their publishers (the daemon stopped).
    pub daemon_gone: bool,
    pub state: Option<StateRecord>,
    /// Age of the newest state sample, ms.
    pub state_age_ms: Option<f64>,
    pub observer: Option<ObserverRecord>,
    pub loop_stats: Option<LoopStatsRecord>,
    /// The newest transition.
    pub last_event: Option<EventRecord>,
    /// The newest transition into `Fault`.
    pub last_fault: Option<EventRecord>,
    pub truth: Option<TruthRecord>,
    /// d − d̂ from the newest truth and observer samples.
    pub d_error: Option<[f64; 3]>,
    /// The newest health sample: battery, drive temperatures, derating, torques, telemetry.
    pub health: Option<HealthRecord>,
    /// Age of the newest health sample, ms.
    pub health_age_ms: Option<f64>,
}

/// The velocity lease of a state record: its state, the configured lease and the age of the
/// last velocity command, e.g. `Held 120 ms of 500 ms`.
pub fn lease_line(st: &StateRecord) -> String {
    let age = if st.lease_age_us == ipc_types::NO_VELOCITY_COMMAND {
        "no velocity command since arming".to_string()
    } else {
        format!(
            "last velocity command {:.0} ms ago",
            st.lease_age_us as f64 * 1e-3
        )
    };
    format!("{:<8} of {} ms · {age}", st.lease_name, st.lease_ms)
}

/// The monitor's subscriptions and the newest of everything.
pub struct Monitor {
    names: ServiceNames,
    node: Node<Svc>,
    state: Slot<StateSample>,
    observer: Slot<ObserverSample>,
    loop_stats: Slot<LoopStatsSample>,
    events: Slot<EventSample>,
    truth: Slot<TruthSample>,
    health: Slot<HealthSample>,
    last_state: Option<StateSample>,
    last_observer: Option<ObserverSample>,
    last_stats: Option<LoopStatsSample>,
    last_event: Option<EventSample>,
    last_fault: Option<EventSample>,
    last_truth: Option<TruthSample>,
    last_health: Option<HealthSample>,
}

impl Monitor {
    /// Attaches to the daemon with `prefix`. Fails with [`MonitorError::NotRunning`] when none of
    /// its services exists.
    pub fn attach(prefix: &str) -> Result<Self, MonitorError> {
        let names = ServiceNames::new(prefix)?;
        let node = client_node("balanced-monitor")?;
        let mut m = Self {
            names,
            node,
            state: Slot::default(),
            observer: Slot::default(),
            loop_stats: Slot::default(),
            events: Slot::default(),
            truth: Slot::default(),
            health: Slot::default(),
            last_state: None,
            last_observer: None,
            last_stats: None,
            last_event: None,
            last_fault: None,
            last_truth: None,
            last_health: None,
        };
        m.retry_missing()?;
        let a = m.attached();
        if !(a.state || a.observer || a.loop_stats || a.events) {
            return Err(MonitorError::NotRunning {
                prefix: prefix.to_string(),
            });
        }
        Ok(m)
    }

    /// Opens services that did not exist before (the simulator's truth, a restarted daemon, a
    /// daemon without the health service).
    pub fn retry_missing(&mut self) -> Result<(), MonitorError> {
        self.state.retry(&self.node, &self.names)?;
        self.observer.retry(&self.node, &self.names)?;
        self.loop_stats.retry(&self.node, &self.names)?;
        self.events.retry(&self.node, &self.names)?;
        self.truth.retry(&self.node, &self.names)?;
        self.health.retry(&self.node, &self.names)?;
        Ok(())
    }

    pub fn attached(&self) -> Attached {
        Attached {
            state: self.state.tap.is_some(),
            observer: self.observer.tap.is_some(),
            loop_stats: self.loop_stats.tap.is_some(),
            events: self.events.tap.is_some(),
            truth: self.truth.tap.is_some(),
            health: self.health.tap.is_some(),
        }
    }

    /// Drains every subscriber, keeping the newest sample of each and the last fault.
    pub fn refresh(&mut self) -> Result<(), MonitorError> {
        if let Some(t) = &self.state.tap {
            if let Some(s) = t.newest()? {
                self.last_state = Some(s);
            }
        }
        if let Some(t) = &self.observer.tap {
            if let Some(s) = t.newest()? {
                self.last_observer = Some(s);
            }
        }
        if let Some(t) = &self.loop_stats.tap {
            if let Some(s) = t.newest()? {
                self.last_stats = Some(s);
            }
        }
        if let Some(t) = &self.truth.tap {
            if let Some(s) = t.newest()? {
                self.last_truth = Some(s);
            }
        }
        if let Some(t) = &self.health.tap {
            if let Some(s) = t.newest()? {
                self.last_health = Some(s);
            }
        }
        if let Some(t) = &self.events.tap {
            let (last_event, last_fault) = (&mut self.last_event, &mut self.last_fault);
            t.drain(|e| {
                *last_event = Some(*e);
                if e.to == Mode::Fault.code() {
                    *last_fault = Some(*e);
                }
            })?;
        }
        Ok(())
    }

    /// True when a state and a loop-statistics sample have arrived.
    pub fn has_essentials(&self) -> bool {
        self.last_state.is_some() && self.last_stats.is_some()
    }

    /// True when every attached service that publishes continuously (state, observer, loop
    /// statistics, truth, health) has delivered a sample.
    pub fn has_all_attached(&self) -> bool {
        self.has_essentials()
            && (self.observer.tap.is_none() || self.last_observer.is_some())
            && (self.truth.tap.is_none() || self.last_truth.is_some())
            && (self.health.tap.is_none() || self.last_health.is_some())
    }

    /// True once the events service's history has arrived as far as the newest state sample
    /// shows: the newest event leads to the mode and cause that sample reports. A daemon still
    /// in `Init` with no cause has made no transition, so there is nothing to wait for. The
    /// history reaches a new subscriber only when the daemon's publisher next updates its
    /// connections, some time after the state samples start arriving.
    pub fn has_event_history(&self) -> bool {
        let Some(state) = &self.last_state else {
            return false;
        };
        if state.mode == Mode::Init.code() && state.cause == Cause::None.code() {
            return true;
        }
        self.last_event
            .is_some_and(|e| e.to == state.mode && e.cause == state.cause)
    }

    /// True once the daemon's services have had publishers and now have none.
    pub fn daemon_gone(&mut self) -> bool {
        let slots = [
            (self.state.tap.is_some(), self.state.publisher_gone()),
            (self.observer.tap.is_some(), self.observer.publisher_gone()),
            (
                self.loop_stats.tap.is_some(),
                self.loop_stats.publisher_gone(),
            ),
        ];
        slots.iter().any(|(open, _)| *open) && slots.iter().all(|(open, gone)| !open || *gone)
    }

    /// Cleans up what crashed processes left, so a killed daemon shows as gone.
    pub fn cleanup_dead_nodes(&self) {
        self.node.try_cleanup_dead_nodes();
    }

    pub fn snapshot(&mut self) -> Snapshot {
        let now = monotonic_ns();
        let d_error = match (&self.last_truth, &self.last_observer) {
            (Some(t), Some(o)) => Some([0, 1, 2].map(|i| t.d[i] - o.d_hat[i])),
            _ => None,
        };
        Snapshot {
            prefix: self.names.prefix().to_string(),
            t_ns: now,
            attached: self.attached(),
            daemon_gone: self.daemon_gone(),
            state: self.last_state.as_ref().map(StateRecord::from),
            state_age_ms: self
                .last_state
                .map(|s| now.saturating_sub(s.t_ns) as f64 * 1e-6),
            observer: self.last_observer.as_ref().map(ObserverRecord::from),
            loop_stats: self.last_stats.as_ref().map(LoopStatsRecord::from),
            last_event: self.last_event.as_ref().map(EventRecord::from),
            last_fault: self.last_fault.as_ref().map(EventRecord::from),
            truth: self.last_truth.as_ref().map(TruthRecord::from),
            d_error,
            health: self.last_health.as_ref().map(HealthRecord::from),
            health_age_ms: self
                .last_health
                .map(|h| now.saturating_sub(h.t_ns) as f64 * 1e-6),
        }
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}

fn latency_line(out: &mut String, label: &str, l: &LatencyRecord) {
    let _ = writeln!(
        out,
        "{label:<10} min {:>8.1}  mean {:>8.1}  p99 ≤ {:>8.1}  p99.9 ≤ {:>8.1}  max {:>9.1} µs  (n = {})",
        us(l.min_ns),
        us(l.mean_ns),
        us(l.p99_ns),
        us(l.p999_ns),
        us(l.max_ns),
        l.count
    );
}

fn event_line(e: &EventRecord) -> String {
    format!(
        "{} → {} ({}): {}",
        e.from_name, e.to_name, e.cause_name, e.detail
    )
}

/// The snapshot as plain text, one quantity group a line.
pub fn render_text(s: &Snapshot) -> String {
    let mut o = String::new();
    let _ = write!(o, "balanced-monitor · prefix {:?}", s.prefix);
    if s.daemon_gone {
        let _ = write!(o, " · DAEMON GONE (no publishers)");
    }
    let _ = writeln!(o);
    let missing: Vec<&str> = [
        ("state", s.attached.state),
        ("observer", s.attached.observer),
        ("loop_stats", s.attached.loop_stats),
        ("events", s.attached.events),
        ("sim/truth", s.attached.truth),
        ("health", s.attached.health),
    ]
    .iter()
    .filter(|(_, a)| !a)
    .map(|(n, _)| *n)
    .collect();
    if !missing.is_empty() {
        let _ = writeln!(o, "not attached: {}", missing.join(", "));
    }
    match &s.state {
        Some(st) => {
            let _ = writeln!(
                o,
                "mode       {:<10} cause {:<20} seq {}  age {:.1} ms",
                st.mode_name,
                st.cause_name,
                st.seq,
                s.state_age_ms.unwrap_or(0.0)
            );
        }
        None => {
            let _ = writeln!(o, "mode       (no state sample yet)");
        }
    }
    let _ = writeln!(
        o,
        "last event {}",
        s.last_event.as_ref().map(event_line).unwrap_or("—".into())
    );
    let _ = writeln!(
        o,
        "last fault {}",
        s.last_fault.as_ref().map(event_line).unwrap_or("—".into())
    );
    if let Some(st) = &s.state {
        let _ = writeln!(
            o,
            "pose       x {:>9.4} m   y {:>9.4} m   δ {:>8.4} rad",
            st.x_world, st.y_world, st.delta
        );
        let _ = writeln!(
            o,
            "reference  x {:>9.4} m   y {:>9.4} m   δ {:>8.4} rad   v_r {:.3} m/s  ω_r {:.3} rad/s",
            st.x_ref, st.y_ref, st.delta_ref, st.v_ref, st.omega_ref
        );
        let _ = writeln!(
            o,
            "errors     x_e {:>8.4} m  y_e {:>8.4} m  δ_e {:>8.4} rad",
            st.x_e, st.y_e, st.delta_e
        );
        let _ = writeln!(o, "lease      {}", lease_line(st));
        let _ = writeln!(
            o,
            "pitch      θ {:>8.4} rad  θ̇ {:>8.4} rad/s",
            st.theta, st.theta_dot
        );
        let _ = writeln!(
            o,
            "velocity   v {:>8.4} m/s  ω {:>8.4} rad/s   v_c {:.4}  ω_c {:.4}",
            st.v, st.omega, st.v_c, st.omega_c
        );
        let _ = writeln!(
            o,
            "torques    Cθ {:>8.4}  Cδ {:>8.4}  τ_right {:>8.4}  τ_left {:>8.4} N·m{}",
            st.c_theta,
            st.c_delta,
            st.tau_right,
            st.tau_left,
            if st.saturated { "  SATURATED" } else { "" }
        );
        let _ = writeln!(o, "surfaces   σ {:>9.4}  s {:>9.4}", st.sigma, st.s);
    }
    if let Some(ob) = &s.observer {
        let _ = writeln!(
            o,
            "observer   d̂ = ({:>8.4}, {:>8.4}, {:>8.4})",
            ob.d_hat[0], ob.d_hat[1], ob.d_hat[2]
        );
    }
    if let Some(t) = &s.truth {
        let _ = write!(
            o,
            "truth      d = ({:>8.4}, {:>8.4}, {:>8.4})",
            t.d[0], t.d[1], t.d[2]
        );
        if let Some(e) = s.d_error {
            let _ = write!(
                o,
                "   d − d̂ = ({:>8.4}, {:>8.4}, {:>8.4})",
                e[0], e[1], e[2]
            );
        }
        let _ = writeln!(o);
    }
    match &s.health {
        Some(h) => render_health(&mut o, h, s.health_age_ms),
        None if s.attached.health => {
            let _ = writeln!(o, "health     (no health sample yet)");
        }
        None => {}
    }
    if let Some(ls) = &s.loop_stats {
        let _ = writeln!(
            o,
            "loop       period {:.3} ms  cycles {}  overruns {}",
            ls.period_ns as f64 * 1e-6,
            ls.cycles,
            ls.overruns
        );
        latency_line(&mut o, "wake-up", &ls.wakeup);
        latency_line(&mut o, "compute", &ls.compute);
        latency_line(&mut o, "sense→act", &ls.sense_to_act);
        let _ = writeln!(
            o,
            "frames     in {}  out {}  bus errors {}  drops {}  ENOBUFS {}  decode errors {}  stale {}",
            ls.frames_in,
            ls.frames_out,
            ls.bus_errors,
            ls.drops,
            ls.enobufs,
            ls.decode_errors,
            ls.stale_events
        );
    } else {
        let _ = writeln!(o, "loop       (no loop statistics yet)");
    }
    o
}
