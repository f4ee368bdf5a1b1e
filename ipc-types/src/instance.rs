//! One daemon per instance prefix: a lock file in the private iceoryx2 root, held (`flock`) for
//! the daemon's whole life and naming its PID.
//!
//! A second daemon on the same prefix is refused here, before it opens the bus or any service:
//! iceoryx2 would refuse only its command server ("ExceedsMaxSupportedServers"), after it had
//! joined the bus. The kernel drops the lock when the holder dies, however it dies, so a crash
//! leaves nothing that blocks the next start; the file itself stays and is reused.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use thiserror::Error;

use crate::root::{IpcRoot, RootError};
use crate::services::ServiceNames;
use crate::IpcError;

/// Why this process may not be the daemon of a prefix.
#[derive(Debug, Error)]
pub enum InstanceError {
    #[error(transparent)]
    Prefix(#[from] IpcError),
    #[error(transparent)]
    Root(#[from] RootError),
    #[error(
        "another balanced daemon is running with prefix {prefix:?} ({holder}; lock {path}): \
         stop it first, or give this one its own ipc.prefix"
    )]
    Running {
        prefix: String,
        /// "PID n", or why the PID is not known.
        holder: String,
        path: PathBuf,
    },
    #[error("instance lock {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The lock of one running daemon; released when dropped (or when the process dies).
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
    path: PathBuf,
}

impl InstanceLock {
    /// Takes the lock of `prefix` in this process's iceoryx2 root, checking the root first.
    pub fn acquire(prefix: &str) -> Result<InstanceLock, InstanceError> {
        let names = ServiceNames::new(prefix)?;
        let root = IpcRoot::get()?;
        root.ensure()?;
        Self::acquire_in(root.dir(), names.prefix())
    }

    /// The path of the lock file for `prefix` under `dir`.
    pub fn path_in(dir: &Path, prefix: &str) -> PathBuf {
        dir.join(format!("instance-{prefix}.lock"))
    }

    fn acquire_in(dir: &Path, prefix: &str) -> Result<InstanceLock, InstanceError> {
        let path = Self::path_in(dir, prefix);
        let io = |source| InstanceError::Io {
            path: path.clone(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(&path)
            .map_err(io)?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let err = std::io::Error::last_os_error();
            if err.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(io(err));
            }
            return Err(InstanceError::Running {
                prefix: prefix.to_string(),
                holder: holder(&mut file),
                path,
            });
        }
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(InstanceLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The PID the holder wrote; it writes it just after locking, so wait briefly for it.
fn holder(file: &mut File) -> String {
    for _ in 0..20 {
        let mut text = String::new();
        if file.rewind().is_ok() && file.read_to_string(&mut text).is_ok() {
            if let Ok(pid) = text.trim().parse::<u32>() {
                return format!("PID {pid}");
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    "PID not recorded".to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_second_lock_on_a_prefix_is_refused_with_the_holders_pid() {
        let dir = std::env::temp_dir().join(format!("balanced-lock-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = InstanceLock::acquire_in(&dir, "p").unwrap();
        // flock locks belong to the open file description: a second open conflicts even in the
        // same process, as a second daemon's would.
        let err = InstanceLock::acquire_in(&dir, "p").unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains(&format!("PID {}", std::process::id())) && text.contains("\"p\""),
            "{text}"
        );
        // Another prefix is another instance.
        let other = InstanceLock::acquire_in(&dir, "q").unwrap();
        drop(first);
        let again = InstanceLock::acquire_in(&dir, "p").unwrap();
        drop((other, again));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
