//! The command client: one [`CommandRequest`] to the daemon's command service, one answer.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
pub use ipc_types::services::CommandClient;
use ipc_types::services::{open_command_client, Svc};
use ipc_types::{CommandKind, CommandRequest, CommandResponse, IpcError, ServiceNames};

use crate::tap::client_node;
use crate::MonitorError;

/// A request for `kind`; `v`, `omega` are used by [`CommandKind::SetVelocity`] only.
pub fn request(kind: CommandKind, v: f64, omega: f64) -> CommandRequest {
    CommandRequest {
        kind: kind.code(),
        v,
        omega,
        ..Default::default()
    }
}

/// A node (named `kind-<pid>`) and a client of the command service of the daemon with `prefix`.
pub fn open_client(prefix: &str, kind: &str) -> Result<(Node<Svc>, CommandClient), MonitorError> {
    let names = ServiceNames::new(prefix)?;
    let node = client_node(kind)?;
    let (_service, client) = open_command_client(&node, &names).map_err(|e| match e {
        IpcError::NotRunning { .. } => MonitorError::NotRunning {
            prefix: prefix.to_string(),
        },
        e => e.into(),
    })?;
    Ok((node, client))
}

/// Sends `req` to the daemon with `prefix` and waits up to `timeout` for its answer.
pub fn send(
    prefix: &str,
    req: CommandRequest,
    timeout: Duration,
) -> Result<CommandResponse, MonitorError> {
    let (_node, client) = open_client(prefix, "balanced-ctl")?;
    let pending = client.send_copy(req).map_err(|e| MonitorError::Command {
        detail: format!("sending the request: {e:?}"),
    })?;
    let deadline = Instant::now() + timeout;
    loop {
        match pending.receive() {
            Ok(Some(response)) => return Ok(*response.payload()),
            Ok(None) => {}
            Err(e) => {
                return Err(MonitorError::Command {
                    detail: format!("receiving the answer: {e:?}"),
                })
            }
        }
        if Instant::now() >= deadline {
            return Err(MonitorError::NoAnswer {
                prefix: prefix.to_string(),
                timeout_ms: timeout.as_millis() as u64,
            });
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}
