//! The daemon's own bounds on velocity commands, read from the configuration it publishes on
//! `{prefix}/config`: `drive` never asks for more than these (the daemon would refuse it).

use std::time::{Duration, Instant};

use ipc_types::config_doc::ConfigDocument;
use ipc_types::ServiceNames;

use crate::config_tap::ConfigTap;
use crate::tap::client_node;
use crate::MonitorError;

/// What the daemon's configuration says; `None` where it does not say (an older daemon, a key
/// left at its default).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DaemonBounds {
    /// `reference.max_speed_m_s`
    pub max_speed: Option<f64>,
    /// `reference.max_yaw_rate_rad_s`
    pub max_yaw_rate: Option<f64>,
    /// `commands.accel_limit_m_s2`
    pub accel: Option<f64>,
    /// `commands.yaw_accel_limit_rad_s2`
    pub yaw_accel: Option<f64>,
    /// `commands.velocity_lease_ms`
    pub lease_ms: Option<f64>,
}

impl DaemonBounds {
    /// From the configuration document the daemon publishes (TOML: `sha256` and `[[files]]`
    /// with `path` and `text`, the main configuration first).
    pub fn from_document(document: &str) -> Result<Self, String> {
        let config = ConfigDocument::parse(document)?;
        Ok(Self {
            max_speed: config.number("reference", "max_speed_m_s"),
            max_yaw_rate: config.number("reference", "max_yaw_rate_rad_s"),
            accel: config.number("commands", "accel_limit_m_s2"),
            yaw_accel: config.number("commands", "yaw_accel_limit_rad_s2"),
            lease_ms: config.number("commands", "velocity_lease_ms"),
        })
    }

    /// The bounds of the daemon with `prefix`, waiting up to `timeout` for its configuration;
    /// `None` when it publishes none (or not in time).
    pub fn fetch(prefix: &str, timeout: Duration) -> Result<Option<Self>, MonitorError> {
        let names = ServiceNames::new(prefix)?;
        let node = client_node("balanced-drive-config")?;
        let mut tap = ConfigTap::default();
        if !tap.retry(&node, &names)? {
            return Ok(None);
        }
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(bytes) = tap.receive()? {
                let text = String::from_utf8_lossy(&bytes);
                return Self::from_document(&text).map(Some).map_err(|detail| {
                    MonitorError::Receive {
                        service: "config",
                        detail: format!("the daemon's configuration: {detail}"),
                    }
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(None)
    }
}
