//! The tunnel itself: iceoryx2's link over the Zenoh carrier, restricted to the bridged
//! services, driven on two clocks: samples move every `propagate` period (the latency), the
//! service lists are compared every `discover` period (the cost: it reads the registry).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{ipc, ServiceName};
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use ipc_types::root::IpcRoot;
use ipc_types::IpcError;
use thiserror::Error;
use zenoh::Wait;

/// The link this binary runs.
pub type ZenohLink = Link<ipc::Service, Tunnel<ZenohCarrier>>;

/// The node name of the tunnel in its iceoryx2 domain.
pub const NODE_NAME: &str = "balanced-tunnel";

/// How often samples move, and how often services are looked for.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    pub propagate: Duration,
    pub discover: Duration,
}

/// The tunnel could not be set up, or stopped on an error.
#[derive(Debug, Error)]
pub enum TunnelError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("cannot open the Zenoh session: {0} (the endpoints, certificates and keys of the Zenoh configuration)")]
    Session(String),
}

/// The Zenoh session of a checked configuration ([`crate::policy::load`]): the link and the
/// command path share it, and with it the one listening socket and the access control.
pub fn session(zenoh: zenoh::Config) -> Result<zenoh::Session, TunnelError> {
    zenoh::open(zenoh)
        .wait()
        .map_err(|e| TunnelError::Session(e.to_string()))
}

/// A link on `root`'s iceoryx2 domain over `session` that bridges exactly the services in
/// `allowed`.
pub fn open(
    root: &IpcRoot,
    session: zenoh::Session,
    allowed: Vec<String>,
) -> Result<ZenohLink, TunnelError> {
    let node = ipc_types::services::node_of::<ipc::Service>(NODE_NAME)?;
    let carrier =
        ZenohCarrier::open(session).map_err(|e| TunnelError::Session(format!("{e:?}")))?;
    let link = Link::new(node, Tunnel::new(carrier, root.iceoryx2()));
    // Whole names, compared exactly: no pattern can widen what leaves.
    Ok(link.with_filter(move |name: &ServiceName| allowed.iter().any(|a| a == name.as_str())))
}

/// What one [`run`] saw, for its last log line.
#[derive(Debug, Default, Clone, Copy)]
pub struct RunReport {
    pub discoveries: u64,
    pub failed_discoveries: u64,
    pub failed_propagations: u64,
}

/// Moves samples until `stop` is set. Errors of one round (a service that went away while it
/// was bridged, a peer that dropped) are counted and reported through `on_change`, not fatal:
/// the next discovery opens what can be opened again.
///
/// A plain sleep between rounds, not an iceoryx2 wait set: the wait set's interval wakes on a
/// millisecond timeout (`epoll_wait`), which made every `--propagate-us` below 1000 a 1 ms tick.
pub fn run(
    link: &mut ZenohLink,
    timing: Timing,
    stop: &AtomicBool,
    mut on_change: impl FnMut(Change),
) -> RunReport {
    let mut report = RunReport::default();
    let mut next_discovery = Instant::now();
    let mut bridging = false;
    let mut last_error: Option<String> = None;
    let mut failing_in_a_row: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if now >= next_discovery {
            next_discovery = now + timing.discover;
            report.discoveries += 1;
            match link.discover() {
                Ok(()) => last_error = None,
                Err(e) => {
                    report.failed_discoveries += 1;
                    let text = format!("{e:?}");
                    if last_error.as_deref() != Some(&text) {
                        on_change(Change::DiscoveryFailed(text.clone()));
                        last_error = Some(text);
                    }
                }
            }
            let now_bridging = !link.bridges().empty();
            if now_bridging != bridging {
                bridging = now_bridging;
                on_change(if bridging {
                    Change::Bridging
                } else {
                    Change::Waiting
                });
            }
        }
        match link.propagate() {
            Ok(()) => failing_in_a_row = 0,
            Err(e) => {
                report.failed_propagations += 1;
                failing_in_a_row += 1;
                // The first failure of a run, then 2, 4, 8, … of the same run.
                if failing_in_a_row.is_power_of_two() {
                    on_change(Change::PropagationFailed(
                        format!("{e:?}"),
                        failing_in_a_row,
                    ));
                }
            }
        }
        std::thread::sleep(timing.propagate);
    }
    report
}

/// A change worth a log line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Change {
    /// At least one service is bridged.
    Bridging,
    /// None is: the daemon (or the other side) is not there.
    Waiting,
    DiscoveryFailed(String),
    /// The error and how many rounds in a row failed (reported at 1, 2, 4, 8, …).
    PropagationFailed(String, u64),
}
