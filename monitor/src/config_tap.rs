//! The daemon's configuration in a recording: the `{prefix}/config` sample (the files the
//! daemon loaded, as TOML with their SHA-256) stored once, as the MCAP attachment
//! [`CONFIG_ATTACHMENT`] and the metadata record [`CONFIG_METADATA`], so that `balanced replay`
//! can load the configuration the robot ran.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;

use foxglove::{McapAttachment, McapWriterHandle};
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::services::{open_config_service, Svc};
use ipc_types::{IpcError, ServiceNames};

use crate::MonitorError;

/// The attachment holding the configuration's files.
pub const CONFIG_ATTACHMENT: &str = "balanced-config.toml";
/// Its media type.
pub const CONFIG_MEDIA_TYPE: &str = "application/toml";
/// The metadata record naming the configuration (`sha256`, `files`).
pub const CONFIG_METADATA: &str = "balanced.config";

/// The configuration service's subscriber, until its sample is stored.
#[derive(Default)]
pub struct ConfigTap {
    subscriber: Option<Subscriber<Svc, [u8], ()>>,
    /// The SHA-256 of the stored configuration.
    pub stored: Option<String>,
}

/// The `sha256` and the file paths written in the configuration's TOML.
fn describe(text: &str) -> Result<(String, Vec<String>), String> {
    let table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
    let sha256 = table
        .get("sha256")
        .and_then(|v| v.as_str())
        .ok_or("no sha256")?
        .to_string();
    let files = table
        .get("files")
        .and_then(|v| v.as_array())
        .map(|files| {
            files
                .iter()
                .filter_map(|f| f.get("path").and_then(|p| p.as_str()).map(String::from))
                .collect()
        })
        .unwrap_or_default();
    Ok((sha256, files))
}

impl ConfigTap {
    /// Opens the service if it exists now (a daemon too old to publish it is not an error).
    pub fn retry(
        &mut self,
        node: &iceoryx2::node::Node<Svc>,
        names: &ServiceNames,
    ) -> Result<bool, MonitorError> {
        if self.subscriber.is_some() || self.stored.is_some() {
            return Ok(false);
        }
        let factory = match open_config_service(node, names) {
            Ok(f) => f,
            Err(IpcError::NotRunning { .. }) => return Ok(false),
            Err(e) => return Err(e.into()),
        };
        let subscriber = factory
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::Port {
                service: names.config(),
                detail: format!("{e:?}"),
            })?;
        self.subscriber = Some(subscriber);
        Ok(true)
    }

    /// The configuration's text once it has arrived (not yet UTF-8-checked: the bytes).
    pub fn receive(&self) -> Result<Option<Vec<u8>>, MonitorError> {
        let Some(subscriber) = &self.subscriber else {
            return Ok(None);
        };
        match subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(sample.payload().to_vec())),
            Ok(None) => Ok(None),
            Err(e) => Err(MonitorError::Receive {
                service: "config",
                detail: format!("{e:?}"),
            }),
        }
    }

    /// Stores the configuration once it has arrived; returns its SHA-256 when stored now.
    pub fn drain(
        &mut self,
        mcap: &McapWriterHandle<BufWriter<File>>,
        log_time: u64,
    ) -> Result<Option<String>, MonitorError> {
        let Some(bytes) = self.receive()? else {
            return Ok(None);
        };
        let bad = |detail: String| MonitorError::Mcap {
            detail: format!("the daemon's configuration sample: {detail}"),
        };
        let text = std::str::from_utf8(&bytes).map_err(|e| bad(e.to_string()))?;
        let (sha256, files) = describe(text).map_err(bad)?;
        let write = |e: foxglove::FoxgloveError| MonitorError::Mcap {
            detail: format!("writing the configuration: {e}"),
        };
        mcap.attach(&McapAttachment {
            log_time,
            create_time: log_time,
            name: CONFIG_ATTACHMENT.to_string(),
            media_type: CONFIG_MEDIA_TYPE.to_string(),
            data: Cow::Borrowed(text.as_bytes()),
        })
        .map_err(write)?;
        let metadata = BTreeMap::from([
            ("sha256".to_string(), sha256.clone()),
            ("files".to_string(), files.join("\n")),
        ]);
        mcap.write_metadata(CONFIG_METADATA, metadata)
            .map_err(write)?;
        self.stored = Some(sha256.clone());
        self.subscriber = None;
        Ok(Some(sha256))
    }
}
