//! What crosses the tunnel, by name, and the viewer's own copies of those services.
//!
//! The list is fixed here, not taken from a command line: the daemon's telemetry and nothing
//! else. Never bridged: `command` (request-response, which the tunnel cannot carry anyway),
//! `config` (one publisher only), `frames` (the CAN traffic, ~6 kHz), `truth` (the simulator's),
//! and the shm CAN bus `bus/<name>` — a pub/sub service too, and every bridge carries both ways.

use iceoryx2::node::Node;
use ipc_types::services::{create_topic, TopicFactory};
use ipc_types::{
    EventSample, HealthSample, IpcError, LoopStatsSample, ObserverSample, ServiceNames,
    StateSample, Svc, Topic,
};

/// The service names of `names` that the tunnel bridges, and only these, exactly.
pub fn bridged(names: &ServiceNames) -> Vec<String> {
    vec![
        StateSample::service_name(names),
        ObserverSample::service_name(names),
        LoopStatsSample::service_name(names),
        HealthSample::service_name(names),
        EventSample::service_name(names),
    ]
}

/// The bridged services of every robot in `prefixes`, for the tunnel's filter.
pub fn allow_list(prefixes: &[ServiceNames]) -> Vec<String> {
    prefixes.iter().flat_map(bridged).collect()
}

/// The viewer's copies of one robot's bridged services, created with the daemon's own sizes
/// (history, subscriber buffers, ports) and held for as long as this lives.
///
/// iceoryx2's tunnel sends a service's name and types, not its settings: a service it creates
/// itself gets the defaults (two samples of buffer, no history), which the monitor and the
/// logger cannot subscribe to. A service that exists locally is opened instead, with its sizes.
pub struct Held {
    _state: TopicFactory<StateSample>,
    _observer: TopicFactory<ObserverSample>,
    _loop_stats: TopicFactory<LoopStatsSample>,
    _health: TopicFactory<HealthSample>,
    _events: TopicFactory<EventSample>,
}

impl Held {
    /// Creates (or opens) the bridged services of `names` on `node`. The node must not be the
    /// tunnel's: the tunnel bridges only services some other node holds.
    pub fn create(node: &Node<Svc>, names: &ServiceNames) -> Result<Self, IpcError> {
        Ok(Self {
            _state: create_topic(node, names)?,
            _observer: create_topic(node, names)?,
            _loop_stats: create_topic(node, names)?,
            _health: create_topic(node, names)?,
            _events: create_topic(node, names)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_telemetry_is_bridged() {
        let names = ServiceNames::new("r1").unwrap();
        let bridged = bridged(&names);
        assert_eq!(
            bridged,
            [
                "r1/state",
                "r1/observer",
                "r1/loop_stats",
                "r1/health",
                "r1/events"
            ]
        );
        for never in [
            names.command(),
            names.config(),
            names.frames(),
            names.truth(),
            "r1/bus/can0".to_string(),
        ] {
            assert!(!bridged.contains(&never), "{never} must stay on the robot");
        }
    }

    #[test]
    fn every_robot_of_a_fleet_is_listed() {
        let fleet = [
            ServiceNames::new("r1").unwrap(),
            ServiceNames::new("r2").unwrap(),
        ];
        let list = allow_list(&fleet);
        assert_eq!(list.len(), 10);
        assert!(list.contains(&"r2/events".to_string()));
    }
}
