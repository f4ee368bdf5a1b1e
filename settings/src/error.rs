//! Why a configuration was refused.

use std::path::PathBuf;

use thiserror::Error;

/// Why a configuration was refused. Every variant names the file or key at fault.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path} is not a regular file (a configuration is read from a file, not a device or a pipe)")]
    NotAFile { path: PathBuf },
    #[error("{path} is larger than the {limit} bytes a configuration file may have")]
    TooLarge { path: PathBuf, limit: u64 },
    #[error("{key} {reason}")]
    Invalid { key: String, reason: String },
    /// A replayed configuration names a file the recording did not keep.
    #[error("{path} is not among the recorded configuration's files")]
    NotRecorded { path: PathBuf },
}

impl From<control::Invalid> for ConfigError {
    /// A value the controller refused: the same key and words.
    fn from(e: control::Invalid) -> Self {
        ConfigError::Invalid {
            key: e.key,
            reason: e.reason,
        }
    }
}
