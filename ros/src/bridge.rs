//! One bridge for both middlewares: the daemon's samples in, ROS messages out at their rates
//! through [`Outputs`], `/cmd_vel` through the [`Gate`] to the daemon. Time is injected (a
//! monotonic `Instant` and the real-time clock) so tests drive it.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use ipc_types::payloads::{EventSample, HealthSample, LoopStatsSample, StateSample};

use crate::cmd_vel::{Bounds, Forward, Gate, GateCounts, Refusal};
use crate::config::BridgeConfig;
use crate::convert::{self, Geometry, Latest, Stamper, WheelAngles};
use crate::daemon::{Answer, Polled};
use crate::msg::{Time, Twist};
use crate::Outputs;

/// A sample older than this is not republished: the topic goes quiet and the diagnostics say
/// STALE (a frozen pose must not look like a robot at rest).
const FRESH: Duration = Duration::from_millis(500);

/// Something worth one log line.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// The first refusal of a cause (later ones are counted, not logged).
    Refused { why: Refusal, detail: String },
    /// The daemon refused a forwarded command, with a reason other than the last one logged.
    DaemonRefused { mode: String, reason: String },
    /// A forwarded command got no answer, or could not be sent.
    NotForwarded(String),
    /// `/cmd_vel` went quiet: a zero was sent.
    TimedOut,
    /// A message could not be published.
    PublishFailed { topic: &'static str, detail: String },
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicCounts {
    pub odom: u64,
    pub tf: u64,
    pub imu: u64,
    pub joint_states: u64,
    pub battery: u64,
    pub diagnostics: u64,
}

/// What the bridge did, for its log and the tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub published: TopicCounts,
    pub cmd_vel: GateCounts,
    pub daemon_accepted: u64,
    pub daemon_refused: u64,
    pub not_forwarded: u64,
}

struct Schedule {
    period: Duration,
    next: Instant,
}

impl Schedule {
    fn new(hz: f64, now: Instant) -> Self {
        Self {
            period: Duration::from_secs_f64(1.0 / hz),
            next: now,
        }
    }

    fn due(&mut self, now: Instant) -> bool {
        if now < self.next {
            return false;
        }
        let following = self.next + self.period;
        self.next = if following > now {
            following
        } else {
            now + self.period
        };
        true
    }
}

pub struct Bridge {
    config: BridgeConfig,
    gate: Gate,
    geometry: Option<Geometry>,
    wheels: WheelAngles,
    state: Option<(StateSample, Instant)>,
    loop_stats: Option<(LoopStatsSample, Instant)>,
    health: Option<(HealthSample, Instant)>,
    last_fault: Option<EventSample>,
    odom: Schedule,
    imu: Schedule,
    joints: Schedule,
    battery: Schedule,
    diagnostics: Schedule,
    counts: Counts,
    logged_refusals: BTreeSet<Refusal>,
    last_daemon_reason: Option<String>,
    last_not_forwarded: Option<String>,
}

impl Bridge {
    pub fn new(config: BridgeConfig, now: Instant) -> Self {
        let r = &config.rates;
        Self {
            gate: Gate::new(&config.cmd_vel, Bounds::default()),
            geometry: None,
            wheels: WheelAngles::default(),
            state: None,
            loop_stats: None,
            health: None,
            last_fault: None,
            odom: Schedule::new(r.odom_hz, now),
            imu: Schedule::new(r.imu_hz, now),
            joints: Schedule::new(r.joint_states_hz, now),
            battery: Schedule::new(r.battery_hz, now),
            diagnostics: Schedule::new(r.diagnostics_hz, now),
            counts: Counts::default(),
            logged_refusals: BTreeSet::new(),
            last_daemon_reason: None,
            last_not_forwarded: None,
            config,
        }
    }

    pub fn counts(&self) -> Counts {
        Counts {
            cmd_vel: self.gate.counts(),
            ..self.counts
        }
    }

    /// The wheel geometry is known (from the daemon's configuration): `/joint_states` runs.
    pub fn geometry(&self) -> Option<Geometry> {
        self.geometry
    }

    /// Takes what the daemon side read; answers to forwarded commands become notes.
    pub fn take(&mut self, polled: Polled, now: Instant, notes: &mut Vec<Note>) {
        if let Some(facts) = polled.facts {
            self.gate.set_bounds(facts.bounds);
            self.geometry = facts.geometry;
        }
        for st in &polled.states {
            if let Some(g) = &self.geometry {
                self.wheels.update(st, g);
            }
        }
        if let Some(st) = polled.states.last() {
            self.state = Some((*st, now));
        }
        if let Some(ls) = polled.loop_stats {
            self.loop_stats = Some((ls, now));
        }
        if let Some(h) = polled.health {
            self.health = Some((h, now));
        }
        if let Some(f) = polled.faults.last() {
            self.last_fault = Some(*f);
        }
        for answer in polled.answers {
            match answer {
                Answer::Accepted => {
                    self.counts.daemon_accepted += 1;
                    self.last_not_forwarded = None;
                }
                Answer::Refused { mode, reason } => {
                    self.counts.daemon_refused += 1;
                    if self.last_daemon_reason.as_deref() != Some(reason.as_str()) {
                        self.last_daemon_reason = Some(reason.clone());
                        notes.push(Note::DaemonRefused { mode, reason });
                    }
                }
                Answer::Unanswered(why) => self.not_sent(why, notes),
            }
        }
    }

    /// One `/cmd_vel` message (`Err`: it did not decode).
    pub fn cmd_vel(
        &mut self,
        message: Result<(Twist, Option<Time>), String>,
        now: Instant,
        real_now: Time,
        notes: &mut Vec<Note>,
    ) {
        let (why, detail) = match message {
            Ok((twist, stamp)) => match self.gate.offer(&twist, stamp, now, real_now) {
                Ok(()) => return,
                Err(why) => (
                    why,
                    format!(
                        "linear.x {} angular.z {}{}",
                        twist.linear.x,
                        twist.angular.z,
                        stamp.map_or(String::new(), |s| format!(
                            ", stamp {:.3} s from now",
                            (s.ns() - real_now.ns()) as f64 * 1e-9
                        ))
                    ),
                ),
            },
            Err(e) => (self.gate.malformed(), e),
        };
        if self.logged_refusals.insert(why) {
            notes.push(Note::Refused { why, detail });
        }
    }

    /// The velocity to send the daemon now, if any (a time-out is a zero).
    pub fn forward(&mut self, now: Instant, notes: &mut Vec<Note>) -> Option<(f64, f64)> {
        match self.gate.due(now)? {
            Forward::Velocity { v, omega } => Some((v, omega)),
            Forward::TimedOut => {
                notes.push(Note::TimedOut);
                Some((0.0, 0.0))
            }
        }
    }

    /// A command the daemon side could not send.
    pub fn not_sent(&mut self, why: String, notes: &mut Vec<Note>) {
        self.counts.not_forwarded += 1;
        if self.last_not_forwarded.as_deref() != Some(why.as_str()) {
            self.last_not_forwarded = Some(why.clone());
            notes.push(Note::NotForwarded(why));
        }
    }

    /// Publishes what is due at `now`.
    pub fn publish(
        &mut self,
        out: &mut impl Outputs,
        now: Instant,
        stamper: &Stamper,
        notes: &mut Vec<Note>,
    ) {
        let fresh = |t: Instant| now.saturating_duration_since(t) <= FRESH;
        let state = self.state.filter(|(_, t)| fresh(*t)).map(|(s, _)| s);
        let mut failed = |topic: &'static str, r: Result<(), String>, count: &mut u64| match r {
            Ok(()) => *count += 1,
            Err(detail) => notes.push(Note::PublishFailed { topic, detail }),
        };
        let c = &mut self.counts.published;
        if let Some(st) = &state {
            let stamp = stamper.stamp(st.t_ns);
            if self.odom.due(now) {
                failed(
                    "odom",
                    out.odometry(convert::odometry(st, &self.config, stamp)),
                    &mut c.odom,
                );
                if self.config.rates.publish_tf {
                    failed(
                        "tf",
                        out.transform(convert::transform(st, &self.config, stamp)),
                        &mut c.tf,
                    );
                }
            }
            if self.imu.due(now) {
                failed(
                    "imu",
                    out.imu(convert::imu(st, &self.config, stamp)),
                    &mut c.imu,
                );
            }
            if self.geometry.is_some() && self.joints.due(now) {
                failed(
                    "joint_states",
                    out.joint_state(self.wheels.joint_state(&self.config, stamp)),
                    &mut c.joint_states,
                );
            }
        }
        if let Some((h, _)) = self.health.filter(|(_, t)| fresh(*t)) {
            if self.battery.due(now) {
                failed(
                    "battery_state",
                    out.battery(convert::battery(&h, stamper.stamp(h.t_ns))),
                    &mut c.battery,
                );
            }
        }
        if self.diagnostics.due(now) {
            let loop_stats = self.loop_stats.filter(|(_, t)| fresh(*t)).map(|(s, _)| s);
            let health = self.health.filter(|(_, t)| fresh(*t)).map(|(s, _)| s);
            let latest = Latest {
                state: state.as_ref(),
                loop_stats: loop_stats.as_ref(),
                health: health.as_ref(),
                last_fault: self.last_fault.as_ref(),
            };
            let stamp = stamper.stamp(stamper.mono_now_ns);
            failed(
                "diagnostics",
                out.diagnostics(convert::diagnostics(
                    &latest,
                    &self.config.bridge.node_name,
                    stamp,
                )),
                &mut c.diagnostics,
            );
        }
    }

    /// When something is next due, for the caller's sleep (at most `max` away).
    pub fn next_deadline(&self, now: Instant, max: Duration) -> Instant {
        let mut next = now + max;
        for s in [
            &self.odom,
            &self.imu,
            &self.joints,
            &self.battery,
            &self.diagnostics,
        ] {
            next = next.min(s.next.max(now));
        }
        if let Some(g) = self.gate.next_deadline() {
            next = next.min(g.max(now));
        }
        next
    }
}
