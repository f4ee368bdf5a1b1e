//! A configuration file, parsed once: the controller's sections (`robot_params`, `rate_hz`,
//! `[controller]`, `[limits]`), validated by `control`, and the daemon's sections
//! ([`DAEMON_SECTIONS`]), typed in [`crate::daemon`]. The offline simulator reads the same files
//! and takes only the controller's part; the daemon takes both.

use std::path::{Path, PathBuf};

use control::{ControlConfig, Gains, Limits, RobotParams};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use toml::de::{DeTable, Deserializer};
use toml::Spanned;

use crate::daemon::DaemonSections;
use crate::error::ConfigError;
use crate::read::{read, resolve};

/// Top-level sections of a configuration file that belong to the daemon, not the controller.
/// The controller's part skips these and refuses any other unknown key.
pub const DAEMON_SECTIONS: &[&str] = &[
    "rt",
    "bus",
    "drives",
    "imu",
    "safety",
    "reference",
    "commands",
    "ipc",
    "health",
    "commission",
];

/// The controller's settings as they appear in a configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlFile {
    /// Path of the robot parameter file, relative to this file.
    pub robot_params: PathBuf,
    /// Control rate, Hz.
    pub rate_hz: f64,
    pub controller: Gains,
    pub limits: Limits,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    robot: RobotParams,
}

/// The text of a configuration file, parsed once; its parts are typed from that one parse.
#[derive(Debug, Clone)]
pub struct ConfigFile<'a> {
    path: &'a Path,
    text: &'a str,
    document: Spanned<DeTable<'a>>,
}

impl<'a> ConfigFile<'a> {
    /// Parses `text`, read from `path` (which errors name and relative paths resolve against).
    pub fn parse(path: &'a Path, text: &'a str) -> Result<Self, ConfigError> {
        let document = DeTable::parse(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(Self {
            path,
            text,
            document,
        })
    }

    /// Where the file was read from.
    pub fn path(&self) -> &Path {
        self.path
    }

    /// Deserializes the whole document as `T`; an error points into the text as a parse of the
    /// text would.
    fn typed<T: Deserialize<'a>>(&self) -> Result<T, ConfigError> {
        T::deserialize(Deserializer::from(self.document.clone())).map_err(|mut e| {
            e.set_input(Some(self.text));
            ConfigError::Parse {
                path: self.path.to_path_buf(),
                message: e.to_string(),
            }
        })
    }

    /// The controller's sections and the robot parameters they name, validated. `load_robot`
    /// turns the robot parameter file's path into its text (reading stays with the caller).
    pub fn control(
        &self,
        load_robot: impl FnOnce(&Path) -> Result<String, ConfigError>,
    ) -> Result<ControlConfig, ConfigError> {
        let parse_error = |message: String| ConfigError::Parse {
            path: self.path.to_path_buf(),
            message,
        };
        let mut table: toml::Table = self.typed()?;
        table.retain(|key, _| !DAEMON_SECTIONS.contains(&key));
        const KNOWN: &[&str] = &["robot_params", "rate_hz", "controller", "limits"];
        if let Some(key) = table.keys().find(|k| !KNOWN.iter().any(|s| s == k)) {
            return Err(parse_error(format!(
                "unknown field `{key}`, expected one of {}",
                KNOWN
                    .iter()
                    .chain(DAEMON_SECTIONS)
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let file: ControlFile = table
            .try_into()
            .map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
        let robot_path = resolve(self.path, &file.robot_params);
        let robot_text = load_robot(&robot_path)?;
        let robot = parse_robot(&robot_path, &robot_text)?;
        Ok(ControlConfig::from_parts(
            robot,
            file.rate_hz,
            file.controller,
            file.limits,
        )?)
    }

    /// The daemon's sections, each required and refusing unknown keys (the controller's keys
    /// are [`Self::control`]'s to check).
    pub fn daemon(&self) -> Result<DaemonSections, ConfigError> {
        self.typed::<crate::daemon::DaemonFile>().map(Into::into)
    }
}

/// Parses a TOML file of another schema (the robot parameters, the simulator's own file), the
/// error naming `path` and pointing into the text.
pub fn parse_toml<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Parses and validates a robot parameter file (a `[robot]` table).
pub fn parse_robot(path: &Path, text: &str) -> Result<RobotParams, ConfigError> {
    let file: RobotFile = parse_toml(path, text)?;
    file.robot.validate("robot")?;
    Ok(file.robot)
}

/// Reads and validates the controller's part of a configuration file and its robot parameter
/// file: what the offline simulator and the study run.
pub fn load_control(path: &Path) -> Result<ControlConfig, ConfigError> {
    let text = read(path)?;
    ConfigFile::parse(path, &text)?.control(read)
}
