//! The daemon's side of the bridge: its iceoryx2 services (state, loop statistics, health,
//! events, configuration) read like the monitor reads them, and its command service for the
//! velocity commands of `/cmd_vel`. Opened when the daemon is there, opened again when it
//! restarts; nothing here blocks.

use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::config_doc::ConfigDocument;
use ipc_types::payloads::{
    Cause, CommandKind, CommandRequest, CommandResponse, EventSample, HealthSample,
    LoopStatsSample, Mode, StateSample,
};
use ipc_types::services::{
    open_command_client, open_config_service, subscribe, CommandClient, Svc, Topic,
};
use ipc_types::{IpcError, ServiceNames};

use crate::cmd_vel::Bounds;
use crate::convert::Geometry;

/// The node name of the bridge in the daemon's iceoryx2 domain.
pub const NODE_NAME: &str = "balanced-ros";

/// No state sample this long: the daemon is gone (or restarting); its services are opened again.
const GONE_AFTER: Duration = Duration::from_secs(2);
/// How often a missing daemon is looked for.
const RETRY: Duration = Duration::from_millis(500);
/// An answer the daemon does not give in this time is counted as unanswered.
const ANSWER_TIMEOUT: Duration = Duration::from_millis(500);

type Pending = PendingResponse<Svc, CommandRequest, (), CommandResponse, ()>;

struct Ports {
    state: Subscriber<Svc, StateSample, ()>,
    loop_stats: Subscriber<Svc, LoopStatsSample, ()>,
    health: Option<Subscriber<Svc, HealthSample, ()>>,
    events: Option<Subscriber<Svc, EventSample, ()>>,
    config: Option<Subscriber<Svc, [u8], ()>>,
    command: Option<(ipc_types::services::CommandFactory, CommandClient)>,
}

/// What the daemon's configuration tells the bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DaemonFacts {
    pub bounds: Bounds,
    pub geometry: Option<Geometry>,
}

/// The daemon's answer to a forwarded command, or why there was none.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    Accepted,
    Refused { mode: String, reason: String },
    Unanswered(String),
}

/// Samples taken in one [`Daemon::poll`].
#[derive(Default)]
pub struct Polled {
    /// Every state sample, in order (the wheel angles integrate them all).
    pub states: Vec<StateSample>,
    pub loop_stats: Option<LoopStatsSample>,
    pub health: Option<HealthSample>,
    pub faults: Vec<EventSample>,
    pub facts: Option<DaemonFacts>,
    pub answers: Vec<Answer>,
}

pub struct Daemon {
    names: ServiceNames,
    node: iceoryx2::node::Node<Svc>,
    ports: Option<Ports>,
    last_state: Option<Instant>,
    next_try: Instant,
    pending: Vec<(Pending, Instant)>,
    /// Why the last open failed, for the caller's log (once per change).
    pub last_error: Option<String>,
}

fn optional<T: Topic>(
    node: &iceoryx2::node::Node<Svc>,
    names: &ServiceNames,
) -> Option<Subscriber<Svc, T, ()>> {
    subscribe::<T>(node, names).ok()
}

impl Daemon {
    pub fn new(names: ServiceNames) -> Result<Self, IpcError> {
        let node = ipc_types::services::node(NODE_NAME)?;
        Ok(Self {
            names,
            node,
            ports: None,
            last_state: None,
            next_try: Instant::now(),
            pending: Vec::new(),
            last_error: None,
        })
    }

    /// The daemon's services are open and its state arrives.
    pub fn attached(&self) -> bool {
        self.ports.is_some()
    }

    fn open(&mut self) -> Result<Ports, IpcError> {
        let state = subscribe::<StateSample>(&self.node, &self.names)?;
        let loop_stats = subscribe::<LoopStatsSample>(&self.node, &self.names)?;
        let config = open_config_service(&self.node, &self.names)
            .ok()
            .and_then(|f| f.subscriber_builder().create().ok());
        Ok(Ports {
            state,
            loop_stats,
            health: optional::<HealthSample>(&self.node, &self.names),
            events: optional::<EventSample>(&self.node, &self.names),
            config,
            command: None,
        })
    }

    /// Takes what arrived; opens the services when the daemon is (again) there.
    pub fn poll(&mut self, now: Instant) -> Polled {
        let mut out = Polled::default();
        if self.ports.is_none() && now >= self.next_try {
            self.next_try = now + RETRY;
            match self.open() {
                Ok(p) => {
                    self.ports = Some(p);
                    self.last_state = Some(now);
                    self.last_error = None;
                }
                Err(e) => self.last_error = Some(e.to_string()),
            }
        }
        let Some(ports) = self.ports.as_mut() else {
            return out;
        };
        while let Ok(Some(s)) = ports.state.receive() {
            out.states.push(*s.payload());
        }
        if !out.states.is_empty() {
            self.last_state = Some(now);
        }
        while let Ok(Some(s)) = ports.loop_stats.receive() {
            out.loop_stats = Some(*s.payload());
        }
        if let Some(h) = ports.health.as_ref() {
            while let Ok(Some(s)) = h.receive() {
                out.health = Some(*s.payload());
            }
        }
        if let Some(e) = ports.events.as_ref() {
            while let Ok(Some(s)) = e.receive() {
                let ev = *s.payload();
                if Mode::try_from(ev.to) == Ok(Mode::Fault) && ev.cause != Cause::None.code() {
                    out.faults.push(ev);
                }
            }
        }
        if let Some(c) = ports.config.as_ref() {
            if let Ok(Some(s)) = c.receive() {
                let text = String::from_utf8_lossy(s.payload()).into_owned();
                if let Ok(doc) = ConfigDocument::parse(&text) {
                    out.facts = Some(DaemonFacts {
                        bounds: Bounds {
                            max_speed: doc.number("reference", "max_speed_m_s"),
                            max_yaw_rate: doc.number("reference", "max_yaw_rate_rad_s"),
                        },
                        geometry: match (
                            doc.robot_number("robot", "r"),
                            doc.robot_number("robot", "d_bar"),
                        ) {
                            (Some(wheel_radius), Some(track)) => Some(Geometry {
                                wheel_radius,
                                track,
                            }),
                            _ => None,
                        },
                    });
                }
                ports.config = None;
            }
        }
        self.pending
            .retain(|(pending, sent)| match pending.receive() {
                Ok(Some(r)) => {
                    let r = r.payload();
                    out.answers.push(if r.accepted == 1 {
                        Answer::Accepted
                    } else {
                        Answer::Refused {
                            mode: Mode::try_from(r.mode)
                                .map_or_else(|e| e.to_string(), |m| m.name().into()),
                            reason: r.reason.as_str().to_string(),
                        }
                    });
                    false
                }
                Ok(None) if now.saturating_duration_since(*sent) < ANSWER_TIMEOUT => true,
                Ok(None) => {
                    out.answers.push(Answer::Unanswered(format!(
                        "no answer within {} ms",
                        ANSWER_TIMEOUT.as_millis()
                    )));
                    false
                }
                Err(e) => {
                    out.answers.push(Answer::Unanswered(format!("{e:?}")));
                    false
                }
            });
        if self
            .last_state
            .is_some_and(|t| now.saturating_duration_since(t) > GONE_AFTER)
        {
            self.ports = None;
            self.pending.clear();
            self.last_error = Some(format!(
                "no state from the daemon for {} s",
                GONE_AFTER.as_secs()
            ));
        }
        out
    }

    /// Sends a velocity command; its answer arrives in a later [`Daemon::poll`]. An error is
    /// why it could not be sent.
    pub fn set_velocity(&mut self, v: f64, omega: f64) -> Result<(), String> {
        let Some(ports) = self.ports.as_mut() else {
            return Err("the daemon is not running".into());
        };
        if ports.command.is_none() {
            ports.command =
                Some(open_command_client(&self.node, &self.names).map_err(|e| e.to_string())?);
        }
        let (_, client) = ports.command.as_ref().expect("opened above");
        let request = CommandRequest {
            kind: CommandKind::SetVelocity.code(),
            v,
            omega,
            ..Default::default()
        };
        match client.send_copy(request) {
            Ok(p) if p.number_of_server_connections() == 0 => {
                ports.command = None;
                Err(format!("{} has no server", self.names.command()))
            }
            Ok(p) => {
                self.pending.push((p, Instant::now()));
                Ok(())
            }
            Err(e) => {
                ports.command = None;
                Err(format!("the daemon's command service: {e:?}"))
            }
        }
    }
}
