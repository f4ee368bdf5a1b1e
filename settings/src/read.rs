//! Bounded reading of configuration, robot parameter and profile files, and the resolution of
//! the paths a configuration names.

use std::path::{Path, PathBuf};

use crate::error::ConfigError;

/// The largest configuration, robot parameter or profile file read, bytes: far above any real
/// one, small enough that a wrong path (a log, a device) is refused at once instead of filling
/// memory.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Reads a configuration file: a regular file of at most [`MAX_FILE_BYTES`], as UTF-8. A device
/// or a pipe is refused before it is opened, so neither `/dev/zero` nor a FIFO can hang the
/// reader.
pub fn read(path: &Path) -> Result<String, ConfigError> {
    use std::io::Read;
    let io = |source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    };
    if !std::fs::metadata(path).map_err(io)?.is_file() {
        return Err(ConfigError::NotAFile {
            path: path.to_path_buf(),
        });
    }
    let mut text = String::new();
    std::fs::File::open(path)
        .map_err(io)?
        .take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(ConfigError::TooLarge {
            path: path.to_path_buf(),
            limit: MAX_FILE_BYTES,
        });
    }
    Ok(text)
}

/// A path named inside the configuration file `config`: relative to the folder of that file,
/// so that a configuration and its robot parameters move together.
pub fn resolve(config: &Path, named: &Path) -> PathBuf {
    config
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(named)
}
