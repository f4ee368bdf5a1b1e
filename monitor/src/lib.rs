//! Clients of a running balanced daemon (docs/monitoring.md; the services: docs/daemon.md,
//! "IPC"): `balanced-monitor`, a live terminal view and command client, and `balanced-log`,
//! which records every service to MCAP (and CSV), serves it live over the Foxglove WebSocket
//! protocol and plots recordings.
//!
//! Both only subscribe to the daemon's services and drain their own buffers, so they never slow
//! the daemon's loop.

pub mod command;
pub mod config_tap;
pub mod csv_join;
pub mod decoded;
pub mod drive;
pub mod health_view;
pub mod live;
pub mod mcap_out;
pub mod readback;
pub mod recorder;
pub mod tap;

use std::net::SocketAddr;
use std::path::PathBuf;

use ipc_types::IpcError;

/// Why a client failed.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(
        "no balanced services with prefix {prefix:?} under {}: is the daemon running (with ipc.prefix = {prefix:?}), and as this user?",
        ipc_types::root::describe_current()
    )]
    NotRunning { prefix: String },
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("receiving from {service}: {detail}")]
    Receive {
        service: &'static str,
        detail: String,
    },
    #[error("command: {detail}")]
    Command { detail: String },
    #[error("no answer from the daemon with prefix {prefix:?} within {timeout_ms} ms: is the daemon running?")]
    NoAnswer { prefix: String, timeout_ms: u64 },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("MCAP: {detail}")]
    Mcap { detail: String },
    #[error("CSV: {0}")]
    Csv(String),
    #[error("live server on {addr}: {detail}")]
    Live { addr: SocketAddr, detail: String },
    #[error("reading {path}: {detail}")]
    Read { path: PathBuf, detail: String },
    #[error("decoding a message of {topic} in {path}: {detail}")]
    Decode {
        path: PathBuf,
        topic: String,
        detail: String,
    },
    #[error(transparent)]
    Figures(#[from] figures::FiguresError),
}

impl MonitorError {
    /// True when the failure means no daemon is there to talk to.
    pub fn is_not_running(&self) -> bool {
        matches!(
            self,
            MonitorError::NotRunning { .. }
                | MonitorError::NoAnswer { .. }
                | MonitorError::Ipc(IpcError::NotRunning { .. })
        )
    }
}
