//! Service names and how every process opens them.
//!
//! The daemon and the simulator create their services (`open_or_create`, so a restart after a
//! crash reuses what is there once dead nodes are cleaned up); clients only `open`, and what they
//! ask for is a minimum the existing service must offer.

use core::fmt::Debug;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{publish_subscribe, request_response};
use thiserror::Error;

use crate::payloads::{
    CommandRequest, CommandResponse, EventSample, FrameSample, HealthSample, LoopStatsSample,
    ObserverSample, StateSample, TruthSample,
};
use crate::root::{IpcRoot, RootError};

/// The iceoryx2 service flavour of every balanced process: inter-process, ports `Send`.
pub type Svc = ipc_threadsafe::Service;

/// The instance prefix when the configuration names none.
pub const DEFAULT_PREFIX: &str = "balanced";

/// Sizes every created service is given: the daemon, the simulator, a logger and at least 8
/// monitors, with room to spare.
pub const MAX_SUBSCRIBERS: usize = 16;
pub const MAX_NODES: usize = 24;
/// Samples a slow subscriber can hold before it loses the oldest: at 1 kHz, 256 ms of state
/// samples, for a logger that a loaded 2-core machine stalls (64 ms were not always enough with
/// four daemons, simulators and loggers at once).
pub const SUBSCRIBER_BUFFER: usize = 256;
/// Frames a subscriber can hold before it loses the oldest: at 1 kHz and about 6 frames a
/// period (4 sensor frames and 2 heartbeats in, 2 torque frames out, the drives' telemetry,
/// more while arming), 4096 frames are some 600 ms, more than the state service's 256 ms and
/// far more than the longest sleep `balanced-log --poll-ms` allows (20 ms) plus the logger's
/// once-a-second service retry.
pub const FRAME_SUBSCRIBER_BUFFER: usize = 4096;
/// Events a late subscriber still receives.
pub const EVENT_HISTORY: usize = 16;

/// Why a service could not be opened or created.
#[derive(Debug, Error)]
pub enum IpcError {
    #[error("invalid instance prefix {0:?}: use letters, digits, '-' and '_'")]
    InvalidPrefix(String),
    #[error("invalid iceoryx2 name {0:?}")]
    InvalidName(String),
    #[error(transparent)]
    Root(#[from] RootError),
    #[error("cannot create iceoryx2 node under {root}: {failure:?}")]
    Node {
        failure: NodeCreationFailure,
        root: String,
    },
    #[error("service {service:?} does not exist under {root}: is the daemon running with prefix {prefix:?}, as this user?")]
    NotRunning {
        service: String,
        prefix: String,
        root: String,
    },
    #[error("no permission to open service {service:?}: it belongs to another user")]
    PermissionDenied { service: String },
    #[error("cannot open service {service:?}: {detail}")]
    Open { service: String, detail: String },
    #[error("cannot create a port on {service:?}: {detail}")]
    Port { service: String, detail: String },
}

/// The names of one daemon instance's services.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        let ok = !prefix.is_empty()
            && prefix.len() <= 64
            && prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Self {
                prefix: prefix.to_string(),
            })
        } else {
            Err(IpcError::InvalidPrefix(prefix.to_string()))
        }
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Daemon: [`StateSample`] every period.
    pub fn state(&self) -> String {
        format!("{}/state", self.prefix)
    }
    /// Daemon: [`ObserverSample`] every period.
    pub fn observer(&self) -> String {
        format!("{}/observer", self.prefix)
    }
    /// Daemon: [`LoopStatsSample`] a few times a second.
    pub fn loop_stats(&self) -> String {
        format!("{}/loop_stats", self.prefix)
    }
    /// Daemon: [`FrameSample`] for every CAN frame the loop received or sent.
    pub fn frames(&self) -> String {
        format!("{}/frames", self.prefix)
    }
    /// Daemon: [`HealthSample`] a few tens of times a second.
    pub fn health(&self) -> String {
        format!("{}/health", self.prefix)
    }
    /// Daemon: [`EventSample`] on every transition.
    pub fn events(&self) -> String {
        format!("{}/events", self.prefix)
    }
    /// Daemon serves [`CommandRequest`] → [`CommandResponse`].
    pub fn command(&self) -> String {
        format!("{}/command", self.prefix)
    }
    /// Daemon: its configuration's files as read (`settings::Sources` as TOML), once at start,
    /// kept as history for a logger that attaches later.
    pub fn config(&self) -> String {
        format!("{}/config", self.prefix)
    }
    /// Simulator: [`TruthSample`].
    pub fn truth(&self) -> String {
        format!("{}/sim/truth", self.prefix)
    }
}

/// A payload type with the service it travels on.
pub trait Topic: Debug + Copy + ZeroCopySend + 'static {
    /// Samples a subscriber that attaches late receives at once.
    const HISTORY: usize;
    /// Samples a subscriber can hold before it loses the oldest.
    const BUFFER: usize = SUBSCRIBER_BUFFER;
    fn service_name(names: &ServiceNames) -> String;
}

macro_rules! topic {
    ($t:ty, $history:expr, $name:ident) => {
        impl Topic for $t {
            const HISTORY: usize = $history;
            fn service_name(names: &ServiceNames) -> String {
                names.$name()
            }
        }
    };
}

topic!(StateSample, 1, state);
topic!(ObserverSample, 1, observer);
topic!(LoopStatsSample, 1, loop_stats);
topic!(HealthSample, 1, health);
topic!(EventSample, EVENT_HISTORY, events);
topic!(TruthSample, 1, truth);

impl Topic for FrameSample {
    const HISTORY: usize = 1;
    const BUFFER: usize = FRAME_SUBSCRIBER_BUFFER;
    fn service_name(names: &ServiceNames) -> String {
        names.frames()
    }
}

/// A node for a balanced process, under this installation's iceoryx2 root
/// ([`crate::root`]). Signal handling stays with the process; dead nodes' leftovers are removed
/// first so that a crash leaves nothing that blocks this start.
pub fn node(name: &str) -> Result<Node<Svc>, IpcError> {
    let node = node_without_cleanup(name)?;
    node.try_cleanup_dead_nodes();
    Ok(node)
}

/// [`node`] without the cleanup of dead nodes, for a caller that counts what it cleans.
pub fn node_without_cleanup(name: &str) -> Result<Node<Svc>, IpcError> {
    node_of::<Svc>(name)
}

/// [`node_without_cleanup`] for another iceoryx2 service variant (iceoryx2's link tunnel
/// runs on `ipc::Service`): the same root, the same checks.
pub fn node_of<S: iceoryx2::service::Service>(name: &str) -> Result<Node<S>, IpcError> {
    let node_name = NodeName::new(name).map_err(|_| IpcError::InvalidName(name.to_string()))?;
    let root = IpcRoot::get()?;
    root.ensure()?;
    root.refuse_foreign_shm()?;
    NodeBuilder::new()
        .config(root.iceoryx2())
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| IpcError::Node {
            failure: e,
            root: root.describe(),
        })
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|_| IpcError::InvalidName(name.to_string()))
}

fn open_error(service: &str, names: &ServiceNames, detail: String) -> IpcError {
    if detail.contains("DoesNotExist") {
        IpcError::NotRunning {
            service: service.to_string(),
            prefix: names.prefix().to_string(),
            root: crate::root::describe_current(),
        }
    } else if detail.contains("InsufficientPermissions") {
        IpcError::PermissionDenied {
            service: service.to_string(),
        }
    } else {
        IpcError::Open {
            service: service.to_string(),
            detail,
        }
    }
}

/// The port factory of a topic's service.
pub type TopicFactory<T> = publish_subscribe::PortFactory<Svc, T, ()>;

/// The service of topic `T`, created with the full sizes if it does not exist (publishers).
pub fn create_topic<T: Topic>(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<TopicFactory<T>, IpcError> {
    let name = T::service_name(names);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_publishers(2)
        .max_nodes(MAX_NODES)
        .history_size(T::HISTORY)
        .subscriber_max_buffer_size(T::BUFFER)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| open_error(&name, names, format!("{e:?}")))
}

/// The existing service of topic `T` (clients).
pub fn open_topic<T: Topic>(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<Svc, T, ()>, IpcError> {
    let name = T::service_name(names);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .open()
        .map_err(|e| open_error(&name, names, format!("{e:?}")))
}

/// A subscriber to topic `T` that receives the service's history on attaching.
pub fn subscribe<T: Topic>(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<iceoryx2::port::subscriber::Subscriber<Svc, T, ()>, IpcError> {
    subscriber_on(&open_topic::<T>(node, names)?, names)
}

/// A subscriber on an opened service of topic `T`, with the topic's buffer size.
pub fn subscriber_on<T: Topic>(
    factory: &publish_subscribe::PortFactory<Svc, T, ()>,
    names: &ServiceNames,
) -> Result<iceoryx2::port::subscriber::Subscriber<Svc, T, ()>, IpcError> {
    factory
        .subscriber_builder()
        .buffer_size(T::BUFFER)
        .create()
        .map_err(|e| IpcError::Port {
            service: T::service_name(names),
            detail: format!("{e:?}"),
        })
}

/// The command service: one server (the daemon), any client.
pub type CommandFactory =
    request_response::PortFactory<Svc, CommandRequest, (), CommandResponse, ()>;

/// The command service, created if it does not exist (the daemon).
pub fn create_command_service(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<CommandFactory, IpcError> {
    let name = names.command();
    node.service_builder(&service_name(&name)?)
        .request_response::<CommandRequest, CommandResponse>()
        .max_clients(MAX_SUBSCRIBERS)
        .max_servers(1)
        .max_nodes(MAX_NODES)
        .max_active_requests_per_client(4)
        .open_or_create()
        .map_err(|e| open_error(&name, names, format!("{e:?}")))
}

/// The existing command service (clients).
pub fn open_command_service(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<CommandFactory, IpcError> {
    let name = names.command();
    node.service_builder(&service_name(&name)?)
        .request_response::<CommandRequest, CommandResponse>()
        .open()
        .map_err(|e| open_error(&name, names, format!("{e:?}")))
}

/// A client port of the command service.
pub type CommandClient =
    iceoryx2::port::client::Client<Svc, CommandRequest, (), CommandResponse, ()>;

/// The existing command service and a client of it (the monitor's commands, the robot's tunnel).
pub fn open_command_client(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<(CommandFactory, CommandClient), IpcError> {
    let factory = open_command_service(node, names)?;
    let client = factory
        .client_builder()
        .create()
        .map_err(|e| IpcError::Port {
            service: names.command(),
            detail: format!("{e:?}"),
        })?;
    Ok((factory, client))
}

/// The configuration service: a byte slice (UTF-8 TOML), one sample kept as history.
pub type ConfigFactory = publish_subscribe::PortFactory<Svc, [u8], ()>;

/// The configuration service, created if it does not exist (the daemon).
pub fn create_config_service(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<ConfigFactory, IpcError> {
    let name = names.config();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_publishers(1)
        .max_nodes(MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| open_error(&name, names, format!("{e:?}")))
}

/// The existing configuration service (clients).
pub fn open_config_service(
    node: &Node<Svc>,
    names: &ServiceNames,
) -> Result<ConfigFactory, IpcError> {
    let name = names.config();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .open()
        .map_err(|e| open_error(&name, names, format!("{e:?}")))
}
