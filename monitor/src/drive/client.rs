//! The command stream to the daemon: requests sent without waiting, answers collected as they
//! come, so that the send rate never waits on the daemon.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::pending_response::PendingResponse;
use ipc_types::services::Svc;
use ipc_types::{CommandKind, CommandRequest, CommandResponse, Mode};

use super::Twist;
use crate::command::{open_client, request, CommandClient};
use crate::MonitorError;

/// A request without an answer after this long is given up.
pub const ANSWER_TIMEOUT: Duration = Duration::from_millis(1000);
/// The command service's `max_active_requests_per_client`: the oldest request waiting beyond
/// it is given up.
const MAX_PENDING: usize = 4;

/// The daemon's answer to one request.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    pub kind: CommandKind,
    /// The velocity asked for (SetVelocity).
    pub asked: Twist,
    pub accepted: bool,
    /// The daemon's mode when it answered.
    pub mode: Option<Mode>,
    pub reason: String,
    pub at: Instant,
    /// From sending to the answer.
    pub round_trip: Duration,
}

struct Pending {
    response: PendingResponse<Svc, CommandRequest, (), CommandResponse, ()>,
    kind: CommandKind,
    asked: Twist,
    sent_at: Instant,
}

/// Counts of what the stream did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub sent: u64,
    pub accepted: u64,
    pub refused: u64,
    pub unanswered: u64,
}

/// A command client kept open for the whole drive.
pub struct CommandStream {
    _node: Node<Svc>,
    client: CommandClient,
    pending: VecDeque<Pending>,
    pub counts: Counts,
    pub last_answer: Option<Answer>,
    pub last_refusal: Option<Answer>,
    /// A send or receive failed: what it said.
    pub last_error: Option<String>,
}

impl CommandStream {
    pub fn open(prefix: &str) -> Result<Self, MonitorError> {
        let (node, client) = open_client(prefix, "balanced-drive")?;
        Ok(Self {
            _node: node,
            client,
            pending: VecDeque::new(),
            counts: Counts::default(),
            last_answer: None,
            last_refusal: None,
            last_error: None,
        })
    }

    /// Sends `kind` (with `asked` for SetVelocity) without waiting for the answer.
    pub fn send(&mut self, kind: CommandKind, asked: Twist, now: Instant) {
        if self.pending.len() >= MAX_PENDING {
            self.pending.pop_front();
            self.counts.unanswered += 1;
        }
        match self.client.send_copy(request(kind, asked.v, asked.omega)) {
            Ok(response) => {
                self.counts.sent += 1;
                self.pending.push_back(Pending {
                    response,
                    kind,
                    asked,
                    sent_at: now,
                });
            }
            Err(e) => self.last_error = Some(format!("sending {}: {e:?}", kind.name())),
        }
    }

    /// Requests still waiting for their answer.
    pub fn waiting(&self) -> usize {
        self.pending.len()
    }

    /// The answers that arrived, oldest first; requests unanswered for [`ANSWER_TIMEOUT`] are
    /// given up.
    pub fn poll(&mut self, now: Instant) -> Vec<Answer> {
        let mut answers = Vec::new();
        let mut i = 0;
        while i < self.pending.len() {
            let p = &self.pending[i];
            match p.response.receive() {
                Ok(Some(r)) => {
                    let r = *r.payload();
                    let answer = Answer {
                        kind: p.kind,
                        asked: p.asked,
                        accepted: r.accepted == 1,
                        mode: Mode::try_from(r.mode).ok(),
                        reason: r.reason.as_str().to_string(),
                        at: now,
                        round_trip: now.saturating_duration_since(p.sent_at),
                    };
                    self.pending.remove(i);
                    if answer.accepted {
                        self.counts.accepted += 1;
                    } else {
                        self.counts.refused += 1;
                        self.last_refusal = Some(answer.clone());
                    }
                    self.last_answer = Some(answer.clone());
                    answers.push(answer);
                }
                Ok(None) if now.saturating_duration_since(p.sent_at) >= ANSWER_TIMEOUT => {
                    self.pending.remove(i);
                    self.counts.unanswered += 1;
                }
                Ok(None) => i += 1,
                Err(e) => {
                    self.last_error = Some(format!("receiving an answer: {e:?}"));
                    self.pending.remove(i);
                    self.counts.unanswered += 1;
                }
            }
        }
        answers
    }

    /// Waits up to `timeout` for every answer still due; the answers.
    pub fn settle(&mut self, timeout: Duration) -> Vec<Answer> {
        let deadline = Instant::now() + timeout;
        let mut answers = Vec::new();
        while !self.pending.is_empty() && Instant::now() < deadline {
            answers.extend(self.poll(Instant::now()));
            std::thread::sleep(Duration::from_millis(2));
        }
        answers
    }
}
