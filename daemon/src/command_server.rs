//! The command part of the daemon: answers the command service's requests off the real-time
//! thread. Each request is judged by [`decide`] against the loop's published mode; an accepted
//! one is handed to the loop through a bounded channel, and a full channel is a refusal the
//! client can retry, never a wait.

use std::sync::mpsc::SyncSender;

use iceoryx2::port::server::Server;
use ipc_types::services::create_command_service;
use ipc_types::{
    CommandKind, CommandRequest, CommandResponse, FixedText, IpcError, ServiceNames, Svc, Text,
};
use thiserror::Error;

use crate::config::ReferenceConfig;
use crate::control_loop::Input;
use crate::ipc::{decide, LoopStatus};

/// Why the command service could not be offered.
#[derive(Debug, Error)]
pub enum CommandServerError {
    /// The service itself.
    #[error(transparent)]
    Service(#[from] IpcError),
    /// This daemon's server port on it.
    #[error("command service server: {0}")]
    Server(String),
}

/// The server of the command service.
pub struct CommandServer {
    server: Server<Svc, CommandRequest, (), CommandResponse, ()>,
    inputs: SyncSender<Input>,
    velocity_log: VelocityLog,
}

/// A teleop stream renews the velocity 20 times a second: its commands are logged when the
/// answer changes, and otherwise summed up at most once a second, so that a stream (or a flood)
/// of them does not fill the journal.
#[derive(Default)]
struct VelocityLog {
    last: Option<(bool, Text)>,
    since: Option<std::time::Instant>,
    unlogged: u64,
}

impl VelocityLog {
    fn note(&mut self, accepted: bool, reason: &Text) {
        let same = self
            .last
            .as_ref()
            .is_some_and(|(a, r)| *a == accepted && r == reason);
        let due = self
            .since
            .is_none_or(|t| t.elapsed() >= std::time::Duration::from_secs(1));
        if same && !due {
            self.unlogged += 1;
            return;
        }
        let repeats = std::mem::take(&mut self.unlogged);
        if accepted {
            tracing::debug!(
                reason = reason.as_str(),
                repeats,
                "velocity command accepted"
            );
        } else {
            tracing::warn!(
                reason = reason.as_str(),
                repeats,
                "velocity command rejected"
            );
        }
        self.last = Some((accepted, *reason));
        self.since = Some(std::time::Instant::now());
    }
}

impl CommandServer {
    /// Creates the service (or opens it) and this daemon's server on it; accepted commands go
    /// to `inputs`.
    pub fn start(
        node: &iceoryx2::node::Node<Svc>,
        names: &ServiceNames,
        inputs: SyncSender<Input>,
    ) -> Result<Self, CommandServerError> {
        let server = create_command_service(node, names)?
            .server_builder()
            .create()
            .map_err(|e| CommandServerError::Server(format!("{e:?}")))?;
        Ok(Self {
            server,
            inputs,
            velocity_log: VelocityLog::default(),
        })
    }

    /// Answers every pending request; `now_ns` is the loop's clock, `bounds` the configured
    /// reference limits.
    pub fn serve(&mut self, status: &LoopStatus, now_ns: u64, bounds: &ReferenceConfig) {
        while let Ok(Some(request)) = self.server.receive() {
            let req = request.payload();
            let refusal = status.arm_refusal(now_ns);
            let (answer, input) = decide(
                req,
                status.mode(),
                refusal,
                status.velocity_refusal(req.v, req.omega),
                bounds,
            );
            let forwarded = match input {
                Some(input) => self.inputs.try_send(input).is_ok(),
                None => true,
            };
            let answer = if forwarded {
                answer
            } else {
                CommandResponse {
                    accepted: 0,
                    reason: FixedText::new("the control loop is busy, retry"),
                    ..answer
                }
            };
            if req.kind == CommandKind::SetVelocity.code() {
                self.velocity_log.note(answer.accepted == 1, &answer.reason);
            } else if answer.accepted == 1 {
                tracing::info!(reason = answer.reason.as_str(), "command accepted");
            } else {
                tracing::warn!(reason = answer.reason.as_str(), "command rejected");
            }
            let _ = request.send_copy(answer);
        }
    }
}
