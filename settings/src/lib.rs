//! The configuration files: what `balanced` and `balanced-sim` read at start-up, read once and
//! refused with the file or key at fault. A file is read bounded ([`read()`]: a regular file of
//! at most [`MAX_FILE_BYTES`]) and parsed once ([`ConfigFile`]); the controller's sections are
//! handed to `control` as typed parts to validate, the daemon's sections come back as plain
//! typed values for the daemon to check against its bounds. The robot parameter file
//! (`robot.toml`) and a velocity profile (CSV) are named relative to the configuration file.

pub mod commission;
pub mod daemon;
pub mod error;
pub mod file;
pub mod health;
pub mod profile;
pub mod read;
pub mod sources;

pub use daemon::DaemonSections;
pub use error::ConfigError;
pub use file::{load_control, parse_robot, parse_toml, ConfigFile, ControlFile, DAEMON_SECTIONS};
pub use profile::{parse_profile, ProfileError};
pub use read::{read, resolve, MAX_FILE_BYTES};
pub use sources::{Recorder, SourceFile, Sources};
