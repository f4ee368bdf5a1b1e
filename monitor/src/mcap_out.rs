//! Writing payloads to an MCAP file outside a live recording (a replay's output): the same
//! channels, schemas and messages `balanced-log` writes, so that the file reads back, plots and
//! opens in Foxglove like a recording.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::{Context, McapAttachment, McapWriterHandle, PartialMetadata, RawChannel};
use records::{topic_name, Encoding, Recorded};

use crate::config_tap::{CONFIG_ATTACHMENT, CONFIG_MEDIA_TYPE};
use crate::recorder::{log_batch, record_channel};
use crate::MonitorError;

/// An MCAP file being written, one channel per payload type.
pub struct McapOut {
    path: PathBuf,
    prefix: String,
    ctx: Arc<Context>,
    writer: Option<McapWriterHandle<BufWriter<File>>>,
    channels: HashMap<&'static str, Arc<RawChannel>>,
    encoding: Encoding,
    buf: Vec<u8>,
}

impl McapOut {
    /// Creates `path`; topics are `/{prefix}/{service}`; chunks compressed with zstd at
    /// `zstd_level` (0: zstd's default, 3; up to 22); messages in `encoding`.
    pub fn create(
        path: &Path,
        prefix: &str,
        zstd_level: u32,
        encoding: Encoding,
    ) -> Result<Self, MonitorError> {
        let ctx = Context::new();
        let file = File::create(path).map_err(|source| MonitorError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let options = foxglove::McapWriteOptions::default().compression_level(zstd_level);
        let writer = foxglove::McapWriter::with_options(options)
            .context(&ctx)
            .create(BufWriter::new(file))
            .map_err(|e| MonitorError::Mcap {
                detail: format!("{}: {e}", path.display()),
            })?;
        Ok(Self {
            path: path.to_path_buf(),
            prefix: prefix.to_string(),
            ctx,
            writer: Some(writer),
            channels: HashMap::new(),
            encoding,
            buf: Vec::with_capacity(1024),
        })
    }

    /// Writes one payload, logged at its own `t_ns`.
    pub fn write<T: Recorded + Copy>(&mut self, sample: &T) -> Result<(), MonitorError> {
        self.write_all(std::slice::from_ref(sample))
    }

    /// Writes payloads, each logged at its own `t_ns`; a batched payload in CDR as batches of
    /// equal [`Recorded::batch_key`], each logged at its first sample's time.
    pub fn write_all<T: Recorded + Copy>(&mut self, samples: &[T]) -> Result<(), MonitorError> {
        let channel = match self.channels.get(T::SERVICE) {
            Some(c) => c,
            None => {
                let topic = topic_name(&self.prefix, T::SERVICE);
                let c = record_channel::<T>(&self.ctx, &topic, T::SERVICE, self.encoding)?;
                self.channels.entry(T::SERVICE).or_insert(c)
            }
        };
        if records::batch_in::<T>(self.encoding) {
            for batch in samples.chunk_by(|a, b| a.batch_key() == b.batch_key()) {
                log_batch(channel, batch, &mut self.buf);
            }
            return Ok(());
        }
        for sample in samples {
            records::encode(sample, self.encoding, &mut self.buf);
            channel.log_with_meta(
                &self.buf,
                PartialMetadata {
                    log_time: Some(sample.t_ns()),
                },
            );
        }
        Ok(())
    }

    /// Stores a configuration's files (TOML, `settings::Sources`) as a recording does.
    pub fn attach_config(&self, text: &str, log_time: u64) -> Result<(), MonitorError> {
        let Some(writer) = &self.writer else {
            return Ok(());
        };
        writer
            .attach(&McapAttachment {
                log_time,
                create_time: log_time,
                name: CONFIG_ATTACHMENT.to_string(),
                media_type: CONFIG_MEDIA_TYPE.to_string(),
                data: Cow::Borrowed(text.as_bytes()),
            })
            .map_err(|e| MonitorError::Mcap {
                detail: format!("{}: writing the configuration: {e}", self.path.display()),
            })
    }

    /// Finishes the file (summary, index, end magic).
    pub fn close(mut self) -> Result<PathBuf, MonitorError> {
        if let Some(writer) = self.writer.take() {
            writer.close().map_err(|e| MonitorError::Mcap {
                detail: format!("finishing {}: {e}", self.path.display()),
            })?;
        }
        Ok(self.path)
    }
}
