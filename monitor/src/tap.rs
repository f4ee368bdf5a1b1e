//! Subscribers that attach to a running daemon's services without disturbing it: they only
//! subscribe, never request, and are drained on the client's own schedule (a slow client loses
//! its own oldest samples, never blocks the publisher: the services are created with safe
//! overflow).

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;
use ipc_types::services::{open_topic, subscriber_on, Svc};
use ipc_types::{IpcError, ServiceNames};
/// CLOCK_MONOTONIC now, ns: the clock every payload's `t_ns` is taken on.
pub use os::clock::monotonic_ns;

use crate::MonitorError;
use records::Recorded;

/// A subscriber on one existing service.
pub struct Tap<T: Recorded> {
    factory: PortFactory<Svc, T, ()>,
    subscriber: Subscriber<Svc, T, ()>,
}

impl<T: Recorded> Tap<T> {
    /// Opens the existing service of `T` and subscribes to it (receiving its history).
    pub fn open(node: &Node<Svc>, names: &ServiceNames) -> Result<Self, IpcError> {
        let factory = open_topic::<T>(node, names)?;
        let subscriber = subscriber_on(&factory, names)?;
        Ok(Self {
            factory,
            subscriber,
        })
    }

    /// Hands every sample waiting in the buffer to `f`, oldest first; returns how many.
    pub fn drain(&self, mut f: impl FnMut(&T)) -> Result<usize, MonitorError> {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    f(sample.payload());
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => {
                    return Err(MonitorError::Receive {
                        service: T::SERVICE,
                        detail: format!("{e:?}"),
                    })
                }
            }
        }
    }

    /// The newest waiting sample, discarding older ones.
    pub fn newest(&self) -> Result<Option<T>, MonitorError> {
        let mut last = None;
        self.drain(|s| last = Some(*s))?;
        Ok(last)
    }

    /// Publishers currently attached to the service.
    pub fn publishers(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }
}

/// A tap that may not exist yet: reopened on [`Slot::retry`] until the service appears.
pub struct Slot<T: Recorded> {
    pub tap: Option<Tap<T>>,
    /// The service had a publisher at some point since it was opened.
    pub seen_publisher: bool,
}

impl<T: Recorded> Default for Slot<T> {
    fn default() -> Self {
        Self {
            tap: None,
            seen_publisher: false,
        }
    }
}

impl<T: Recorded> Slot<T> {
    /// Tries to open the service if it is not open yet. Returns true when it was opened now.
    /// A service that does not exist is not an error; anything else is.
    pub fn retry(&mut self, node: &Node<Svc>, names: &ServiceNames) -> Result<bool, IpcError> {
        if self.tap.is_some() {
            return Ok(false);
        }
        match Tap::<T>::open(node, names) {
            Ok(tap) => {
                self.tap = Some(tap);
                Ok(true)
            }
            Err(IpcError::NotRunning { .. }) => Ok(false),
            Err(e) => Err(e),
        }
    }

    /// True once a publisher was seen and none is attached any more.
    pub fn publisher_gone(&mut self) -> bool {
        match &self.tap {
            Some(tap) => {
                let now = tap.publishers();
                if now > 0 {
                    self.seen_publisher = true;
                    false
                } else {
                    self.seen_publisher
                }
            }
            None => false,
        }
    }
}

/// A node for a client process (`balanced-monitor-<pid>`, …).
pub fn client_node(kind: &str) -> Result<Node<Svc>, IpcError> {
    ipc_types::services::node(&format!("{kind}-{}", std::process::id()))
}
