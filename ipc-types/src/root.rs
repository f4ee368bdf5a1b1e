//! Where iceoryx2 keeps the registry of every balanced process, and the checks that keep it
//! private to one user.
//!
//! Every balanced process (daemon, simulator, monitor, logger, tests) takes its iceoryx2
//! configuration from the same place, in this order:
//!
//! 1. the file named by `BALANCED_IOX2_CONFIG` ([`CONFIG_ENV`]), for tests and development;
//! 2. `/etc/balanced/iceoryx2.toml` ([`SYSTEM_CONFIG`]) when it exists: on a robot, the shipped
//!    `deploy/iceoryx2/iceoryx2.toml` (root `/run/balanced/iceoryx2/`, created by the unit);
//! 3. otherwise a root of the user's own, `/tmp/balanced-<uid>/iceoryx2/`, with the shared
//!    memory prefix `balanced_<uid>_`, so a developer needs no root and no two users meet.
//!
//! iceoryx2's own lookup (`config/iceoryx2.toml` relative to the working directory, the user's
//! and `/etc/iceoryx2/`) is never used: a file in whatever directory a process starts in must not
//! decide where the daemon's commands are served.
//!
//! The root directory, its ancestors and iceoryx2's `nodes/` and `services/` are checked before
//! every node: owned by the user that runs the process (ancestors: or by root) and writable by
//! nobody else (ancestors: unless sticky, like `/tmp`), so no other user can create, block or
//! delete anything in the registry. What another user can still do is create a file in the
//! world-writable `/dev/shm` under the configured prefix before the daemon does;
//! [`IpcRoot::foreign_shm`] finds such files and names them and their owner.

use std::fs::{DirBuilder, File};
use std::io::Read;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, Path as IoxPath, SemanticString};
use thiserror::Error;

/// Names a configuration file that overrides [`SYSTEM_CONFIG`] (tests, development).
pub const CONFIG_ENV: &str = "BALANCED_IOX2_CONFIG";
/// The installed configuration (deploy/iceoryx2/iceoryx2.toml).
pub const SYSTEM_CONFIG: &str = "/etc/balanced/iceoryx2.toml";
/// Where shared memory lives on Linux; iceoryx2 names its segments `<prefix><hash><suffix>`.
pub const SHM_DIR: &str = "/dev/shm";
/// A configuration file larger than this is refused unread.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Where the configuration came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigSource {
    /// The file named by [`CONFIG_ENV`].
    Env(PathBuf),
    /// [`SYSTEM_CONFIG`].
    System(PathBuf),
    /// Neither: the user's own root.
    UserDefault,
}

impl core::fmt::Display for ConfigSource {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConfigSource::Env(p) => write!(f, "{} (from {CONFIG_ENV})", p.display()),
            ConfigSource::System(p) => write!(f, "{}", p.display()),
            ConfigSource::UserDefault => write!(
                f,
                "the per-user default (no {CONFIG_ENV}, no {SYSTEM_CONFIG})"
            ),
        }
    }
}

/// A user, by name where the user database knows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct User(pub u32);

impl core::fmt::Display for User {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match user_name(self.0) {
            Some(name) => write!(f, "{name} (uid {})", self.0),
            None => write!(f, "uid {}", self.0),
        }
    }
}

/// The user this process acts as.
pub fn current_user() -> User {
    // SAFETY: geteuid has no preconditions and cannot fail.
    User(unsafe { libc::geteuid() })
}

fn user_name(uid: u32) -> Option<String> {
    let mut buf = vec![0 as libc::c_char; 4096];
    // SAFETY: an all-zero passwd is a valid value for getpwuid_r to overwrite.
    let mut pwd: libc::passwd = unsafe { core::mem::zeroed() };
    let mut result: *mut libc::passwd = core::ptr::null_mut();
    // SAFETY: every pointer refers to memory we own for the duration of the call, and `buf`'s
    // length is passed with it.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pwd, buf.as_mut_ptr(), buf.len(), &mut result) };
    if rc != 0 || result.is_null() {
        return None;
    }
    // SAFETY: on success pw_name points to a NUL-terminated string inside `buf`.
    let name = unsafe { std::ffi::CStr::from_ptr(pwd.pw_name) };
    Some(name.to_string_lossy().into_owned())
}

/// Why the iceoryx2 configuration or root cannot be used.
#[derive(Debug, Error)]
pub enum RootError {
    #[error("iceoryx2 config {path}: {source}")]
    ReadConfig {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("iceoryx2 config {path}: larger than {MAX_CONFIG_BYTES} bytes")]
    ConfigTooLarge { path: PathBuf },
    #[error("iceoryx2 config {path}: {detail}")]
    ParseConfig { path: PathBuf, detail: String },
    #[error("iceoryx2 config {path}: unknown key {key} (iceoryx2 0.10's keys are kebab-case, e.g. global.root-path)")]
    UnknownKey { path: PathBuf, key: String },
    #[error("iceoryx2 config {path}: [global] root-path must be given as an absolute path")]
    NoRootPath { path: PathBuf },
    #[error("iceoryx2 config {path}: [global] prefix must be given, not iceoryx2's default \"iox2_\" (another installation's shared memory would collide with this one's in /dev/shm)")]
    NoPrefix { path: PathBuf },
    #[error(
        "iceoryx2 root {dir} belongs to user {owner}, but this process runs as {me}: the \
         daemon's services are private to its user (operators: `sudo -u {owner_name} \
         balanced-monitor`; config: {config})"
    )]
    NotOwned {
        dir: PathBuf,
        owner: User,
        owner_name: String,
        me: User,
        config: ConfigSource,
    },
    #[error(
        "iceoryx2 root {root} is out of reach: {dir} belongs to user {owner}, but this process \
         runs as {me}: the daemon's services are private to its user (operators: `sudo -u \
         {owner_name} balanced-monitor`; config: {config})"
    )]
    OutOfReach {
        root: PathBuf,
        dir: PathBuf,
        owner: User,
        owner_name: String,
        me: User,
        config: ConfigSource,
    },
    #[error(
        "iceoryx2 root {dir} is writable by users other than its owner {owner} (mode {mode:04o}): \
         anyone could create, block or delete the daemon's services there; make it {owner}'s \
         alone (config: {config})"
    )]
    Shared {
        dir: PathBuf,
        owner: User,
        mode: u32,
        config: ConfigSource,
    },
    #[error(
        "{dir}, above iceoryx2 root {root}, belongs to user {owner} and is writable by others \
         (mode {mode:04o}): another user could replace the root; use a root below directories of \
         root or of {me}"
    )]
    UnsafeAncestor {
        dir: PathBuf,
        root: PathBuf,
        owner: User,
        mode: u32,
        me: User,
    },
    #[error("iceoryx2 root {dir}: {path} is not a directory")]
    NotADirectory { dir: PathBuf, path: PathBuf },
    #[error("cannot create iceoryx2 root {dir} as {me}: {source} (on a robot the unit creates it; is balanced.service installed and started?)")]
    Create {
        dir: PathBuf,
        me: User,
        source: std::io::Error,
    },
    #[error("cannot inspect {path}: {source}")]
    Inspect {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{file} belongs to user {owner}, not to {me}: another user created shared memory under \
         this installation's iceoryx2 prefix {prefix:?} and can block or read the daemon's \
         services; remove it (as root) and find out who did"
    )]
    ForeignShm {
        file: PathBuf,
        owner: User,
        me: User,
        prefix: String,
    },
}

/// This installation's iceoryx2 configuration and where it came from.
#[derive(Debug)]
pub struct IpcRoot {
    config: Config,
    source: ConfigSource,
    dir: PathBuf,
    prefix: String,
}

static ROOT: OnceLock<IpcRoot> = OnceLock::new();

impl IpcRoot {
    /// The configuration of this process, loaded once (see the module documentation).
    pub fn get() -> Result<&'static IpcRoot, RootError> {
        if let Some(root) = ROOT.get() {
            return Ok(root);
        }
        let root = Self::load()?;
        Ok(ROOT.get_or_init(|| root))
    }

    fn load() -> Result<IpcRoot, RootError> {
        if let Some(path) = std::env::var_os(CONFIG_ENV).filter(|p| !p.is_empty()) {
            let path = PathBuf::from(path);
            return Self::from_file(&path, ConfigSource::Env(path.clone()));
        }
        let system = PathBuf::from(SYSTEM_CONFIG);
        match std::fs::symlink_metadata(&system) {
            Ok(_) => Self::from_file(&system, ConfigSource::System(system.clone())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::user_default()),
            Err(source) => Err(RootError::ReadConfig {
                path: system,
                source,
            }),
        }
    }

    /// `/tmp/balanced-<uid>/iceoryx2/`, prefix `balanced_<uid>_`.
    pub fn user_default() -> IpcRoot {
        let uid = current_user().0;
        let dir = PathBuf::from(format!("/tmp/balanced-{uid}/iceoryx2/"));
        let prefix = format!("balanced_{uid}_");
        let mut config = Config::default();
        set_root(&mut config, &dir).expect("a short absolute path is a valid iceoryx2 path");
        config.global.prefix = FileName::new(prefix.as_bytes())
            .expect("letters, digits and '_' make a valid file name");
        IpcRoot {
            config,
            source: ConfigSource::UserDefault,
            dir,
            prefix,
        }
    }

    /// Parses `path` as an iceoryx2 0.10 configuration that must name its root and prefix.
    pub fn from_file(path: &Path, source: ConfigSource) -> Result<IpcRoot, RootError> {
        let text = read_limited(path)?;
        Self::parse(path, &text, source)
    }

    fn parse(path: &Path, text: &str, source: ConfigSource) -> Result<IpcRoot, RootError> {
        let parse_error = |detail: String| RootError::ParseConfig {
            path: path.to_path_buf(),
            detail,
        };
        let table: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
        let config: Config = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
        // iceoryx2 ignores keys it does not know; a misspelt root-path would silently put the
        // registry back in the world-writable default. Every key must be one iceoryx2 writes.
        let known = toml::Table::try_from(&config).map_err(|e| parse_error(e.to_string()))?;
        if let Some(key) = unknown_key(&table, &known, "") {
            return Err(RootError::UnknownKey {
                path: path.to_path_buf(),
                key,
            });
        }
        let global = table.get("global").and_then(toml::Value::as_table);
        let root = global
            .and_then(|g| g.get("root-path"))
            .and_then(toml::Value::as_str)
            .filter(|r| r.starts_with('/'));
        let Some(root) = root else {
            return Err(RootError::NoRootPath {
                path: path.to_path_buf(),
            });
        };
        if global.and_then(|g| g.get("prefix")).is_none() {
            return Err(RootError::NoPrefix {
                path: path.to_path_buf(),
            });
        }
        let dir = PathBuf::from(root);
        let prefix = config.global.prefix.to_string();
        Ok(IpcRoot {
            config,
            source,
            dir,
            prefix,
        })
    }

    /// The iceoryx2 configuration every node of this process is created with.
    pub fn iceoryx2(&self) -> &Config {
        &self.config
    }

    /// The root directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The shared-memory name prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Where the configuration came from.
    pub fn source(&self) -> &ConfigSource {
        &self.source
    }

    /// "iceoryx2 root DIR as USER (config: SOURCE)", for messages.
    pub fn describe(&self) -> String {
        format!(
            "iceoryx2 root {} as {} (config: {})",
            self.dir.display(),
            current_user(),
            self.source
        )
    }

    /// Creates the root if it is missing (owner-only) and checks that it, iceoryx2's directories
    /// in it and its ancestors cannot be changed by any other user.
    pub fn ensure(&self) -> Result<(), RootError> {
        let me = current_user();
        self.reachable(me)?;
        if !self.dir.exists() {
            DirBuilder::new()
                .recursive(true)
                .mode(0o700)
                .create(&self.dir)
                .map_err(|source| RootError::Create {
                    dir: self.dir.clone(),
                    me,
                    source,
                })?;
        }
        for ancestor in self.dir.ancestors().skip(1) {
            let meta = inspect(ancestor)?;
            let mode = meta.permissions().mode() & 0o7777;
            let owner = User(meta.uid());
            let others_write = mode & 0o022 != 0;
            let sticky = mode & 0o1000 != 0;
            if (owner.0 != 0 && owner != me) || (others_write && !sticky) {
                return Err(RootError::UnsafeAncestor {
                    dir: ancestor.to_path_buf(),
                    root: self.dir.clone(),
                    owner,
                    mode,
                    me,
                });
            }
        }
        let mut dirs = vec![self.dir.clone()];
        for sub in [
            self.config.global.node_dir(),
            self.config.global.service_dir(),
        ] {
            let sub = PathBuf::from(sub.to_string());
            if sub.exists() {
                dirs.push(sub);
            }
        }
        for dir in dirs {
            let meta = inspect(&dir)?;
            if !meta.is_dir() {
                return Err(RootError::NotADirectory {
                    dir: self.dir.clone(),
                    path: dir,
                });
            }
            let owner = User(meta.uid());
            if owner != me {
                return Err(RootError::NotOwned {
                    dir,
                    owner,
                    owner_name: user_name(owner.0).unwrap_or_else(|| format!("#{}", owner.0)),
                    me,
                    config: self.source.clone(),
                });
            }
            let mode = meta.permissions().mode() & 0o7777;
            if mode & 0o022 != 0 {
                return Err(RootError::Shared {
                    dir,
                    owner,
                    mode,
                    config: self.source.clone(),
                });
            }
        }
        Ok(())
    }

    /// Fails naming the owner of the first directory on the way to the root that this user
    /// may not enter (an operator's process outside the daemon's user, typically).
    fn reachable(&self, me: User) -> Result<(), RootError> {
        match std::fs::metadata(&self.dir) {
            Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {}
            _ => return Ok(()),
        }
        let blocking = self
            .dir
            .ancestors()
            .skip(1)
            .find_map(|a| std::fs::metadata(a).ok().map(|m| (a, m)));
        let Some((visible, meta)) = blocking else {
            return Ok(());
        };
        // The deepest directory this user can see is the one it cannot enter.
        let owner = User(meta.uid());
        Err(RootError::OutOfReach {
            root: self.dir.clone(),
            dir: visible.to_path_buf(),
            owner,
            owner_name: user_name(owner.0).unwrap_or_else(|| format!("#{}", owner.0)),
            me,
            config: self.source.clone(),
        })
    }

    /// Files in /dev/shm under this installation's prefix that another user owns. Only such a
    /// file can block or spy on the daemon's services once the root is private.
    pub fn foreign_shm(&self) -> Vec<(PathBuf, User)> {
        let me = current_user();
        let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
            return Vec::new();
        };
        entries
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&self.prefix))
            .filter_map(|e| {
                let meta = e.metadata().ok()?;
                (meta.uid() != me.0).then(|| (e.path(), User(meta.uid())))
            })
            .collect()
    }

    /// [`RootError::ForeignShm`] for the first of [`IpcRoot::foreign_shm`], if any.
    pub fn refuse_foreign_shm(&self) -> Result<(), RootError> {
        match self.foreign_shm().into_iter().next() {
            None => Ok(()),
            Some((file, owner)) => Err(RootError::ForeignShm {
                file,
                owner,
                me: current_user(),
                prefix: self.prefix.clone(),
            }),
        }
    }
}

/// [`IpcRoot::describe`] of this process's root, or why there is none.
pub fn describe_current() -> String {
    IpcRoot::get().map_or_else(|e| e.to_string(), IpcRoot::describe)
}

fn set_root(config: &mut Config, dir: &Path) -> Option<()> {
    let path = IoxPath::new(dir.to_str()?.as_bytes()).ok()?;
    config.global.set_root_path(&path);
    Some(())
}

fn inspect(path: &Path) -> Result<std::fs::Metadata, RootError> {
    std::fs::metadata(path).map_err(|source| RootError::Inspect {
        path: path.to_path_buf(),
        source,
    })
}

fn read_limited(path: &Path) -> Result<String, RootError> {
    read_at_most(path, MAX_CONFIG_BYTES)
        .map_err(|source| RootError::ReadConfig {
            path: path.to_path_buf(),
            source,
        })?
        .ok_or_else(|| RootError::ConfigTooLarge {
            path: path.to_path_buf(),
        })
}

/// The text of `path` when it is at most `max` bytes, `None` when it is longer (read no
/// further than one byte past `max`): a configuration file that cannot fill memory.
pub fn read_at_most(path: &Path, max: u64) -> std::io::Result<Option<String>> {
    let file = File::open(path)?;
    let mut text = String::new();
    file.take(max + 1).read_to_string(&mut text)?;
    Ok((text.len() as u64 <= max).then_some(text))
}

/// The first key of `given` (dotted) that `known` does not have.
fn unknown_key(given: &toml::Table, known: &toml::Table, at: &str) -> Option<String> {
    for (key, value) in given {
        let dotted = if at.is_empty() {
            key.clone()
        } else {
            format!("{at}.{key}")
        };
        match (value, known.get(key)) {
            (_, None) => return Some(dotted),
            (toml::Value::Table(g), Some(toml::Value::Table(k))) => {
                if let Some(found) = unknown_key(g, k, &dotted) {
                    return Some(found);
                }
            }
            _ => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = include_str!("../../deploy/iceoryx2/iceoryx2.toml");

    fn parse(text: &str) -> Result<IpcRoot, RootError> {
        let path = Path::new("test.toml");
        IpcRoot::parse(path, text, ConfigSource::Env(path.into()))
    }

    #[test]
    fn the_shipped_config_names_the_private_root_and_prefix() {
        let root = parse(SHIPPED).unwrap();
        assert_eq!(root.dir(), Path::new("/run/balanced/iceoryx2/"));
        assert_eq!(root.prefix(), "balanced_");
        assert_eq!(
            root.iceoryx2().global.root_path().to_string(),
            "/run/balanced/iceoryx2/"
        );
    }

    #[test]
    fn a_misspelt_key_is_refused_not_ignored() {
        let err = parse("[global]\nroot_path = \"/run/x/\"\nprefix = \"x_\"\n").unwrap_err();
        assert!(
            matches!(&err, RootError::UnknownKey { key, .. } if key == "global.root_path"),
            "{err}"
        );
        let err = parse("[globl]\nroot-path = \"/run/x/\"\n").unwrap_err();
        assert!(err.to_string().contains("unknown key globl"), "{err}");
    }

    #[test]
    fn root_and_prefix_must_be_given() {
        let err = parse("[global]\nprefix = \"x_\"\n").unwrap_err();
        assert!(matches!(err, RootError::NoRootPath { .. }), "{err}");
        let err = parse("[global]\nroot-path = \"run/x/\"\nprefix = \"x_\"\n").unwrap_err();
        assert!(matches!(err, RootError::NoRootPath { .. }), "{err}");
        let err = parse("[global]\nroot-path = \"/run/x/\"\n").unwrap_err();
        assert!(matches!(err, RootError::NoPrefix { .. }), "{err}");
    }

    #[test]
    fn an_endless_config_file_is_refused_by_size() {
        let err =
            IpcRoot::from_file(Path::new("/dev/zero"), ConfigSource::UserDefault).unwrap_err();
        assert!(matches!(err, RootError::ConfigTooLarge { .. }), "{err}");
    }

    #[test]
    fn the_user_default_is_the_users_own() {
        let root = IpcRoot::user_default();
        let uid = current_user().0;
        assert_eq!(
            root.dir(),
            Path::new(&format!("/tmp/balanced-{uid}/iceoryx2/"))
        );
        assert_eq!(root.prefix(), format!("balanced_{uid}_"));
    }
}
