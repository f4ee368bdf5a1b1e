//! The daemon's configuration on `{prefix}/config`: the files it was loaded from, published
//! once at start as TOML (`settings::Sources`) and kept as the service's history, so that a
//! logger that attaches at any time records what the controller runs with, and a replay can
//! load it.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use ipc_types::services::{create_config_service, Svc};
use ipc_types::{IpcError, ServiceNames};
use settings::Sources;

/// The publisher of the configuration; its one sample stays as history while it lives.
pub struct ConfigPublisher {
    publisher: Publisher<Svc, [u8], ()>,
}

impl ConfigPublisher {
    /// Creates the service and publishes `sources`.
    pub fn publish(
        node: &iceoryx2::node::Node<Svc>,
        names: &ServiceNames,
        sources: &Sources,
    ) -> Result<Self, IpcError> {
        let text = sources.to_toml();
        let port = |detail: String| IpcError::Port {
            service: names.config(),
            detail,
        };
        let publisher = create_config_service(node, names)?
            .publisher_builder()
            .initial_max_slice_len(text.len().max(1))
            .create()
            .map_err(|e| port(format!("{e:?}")))?;
        let sample = publisher
            .loan_slice_uninit(text.len())
            .map_err(|e| port(format!("{e:?}")))?;
        sample
            .write_from_slice(text.as_bytes())
            .send()
            .map_err(|e| port(format!("{e:?}")))?;
        Ok(Self { publisher })
    }

    /// Hands the history to subscribers that attached since the last call: iceoryx2 delivers
    /// it when the publisher updates its connections, and this one never sends again.
    pub fn refresh(&self) {
        let _ = self.publisher.update_connections();
    }
}
