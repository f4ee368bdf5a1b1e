//! A CPU idle-latency request (PM QoS), held open for as long as the caller needs it.

use std::io::Write;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// Where the CPU-wide PM QoS requests are made.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// The request could not be made (no such device, or not writable here).
#[derive(Debug, Error)]
#[error("the CPU idle-latency request ({CPU_DMA_LATENCY}) failed: {}: {source}", path.display())]
pub struct PmQosError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

/// A PM QoS request on `/dev/cpu_dma_latency`: while it is held, no CPU enters an idle state
/// whose exit latency exceeds the requested bound, so a wake-up does not first pay for leaving a
/// deep C-state. The kernel drops the request when the file is closed (on drop, or when the
/// process dies).
#[derive(Debug)]
pub struct PmQosRequest {
    _file: std::fs::File,
    pub latency_us: u32,
}

impl PmQosRequest {
    /// Holds a request for at most `latency_us` µs of idle-exit latency, made through `path`
    /// (normally [`CPU_DMA_LATENCY`]).
    pub fn hold(path: &Path, latency_us: u32) -> Result<Self, PmQosError> {
        let fail = |source| PmQosError {
            path: path.to_path_buf(),
            source,
        };
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(fail)?;
        // The device takes the bound as a native-endian 32-bit integer.
        file.write_all(&latency_us.to_ne_bytes()).map_err(fail)?;
        Ok(Self {
            _file: file,
            latency_us,
        })
    }
}
