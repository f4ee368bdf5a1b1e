//! Typed configuration of the controller, read from TOML once at start-up and validated there.
//!
//! A configuration file names its robot parameter file (`robot_params = "robot.toml"`, relative
//! to the configuration file) so that one parameter set serves every configuration.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::params::RobotParams;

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
}

/// Rejects a value that is not finite and strictly positive, naming `section.name`.
pub(crate) fn positive(section: &str, name: &str, value: f64) -> Result<(), ConfigError> {
    if !value.is_finite() {
        return Err(invalid(
            section,
            name,
            format!("must be a finite number (got {value})"),
        ));
    }
    if value <= 0.0 {
        return Err(invalid(section, name, format!("must be > 0 (got {value})")));
    }
    Ok(())
}

fn invalid(section: &str, name: &str, reason: String) -> ConfigError {
    ConfigError::Invalid {
        key: if section.is_empty() {
            name.to_string()
        } else {
            format!("{section}.{name}")
        },
        reason,
    }
}

/// The switching function that replaces sign(·) in (33) and (39).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switching {
    /// sign(σ), as in the paper.
    Sign,
    /// σ/φ clamped to [−1, 1]: a boundary layer of half-width φ.
    Sat,
    /// tanh(σ/φ).
    Tanh,
}

/// The sliding surface of the pitch–translation channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// σ = (ẋ − v_c) + λ3(θ̇ + λ2θ) of (31), as in the paper.
    #[default]
    Paper,
    /// σ = (ẋ − v_c) + λ3(θ̇ + λ2(θ − θ*)), θ* the pitch that holds the commanded speed against
    /// the estimated disturbances (docs/compensated-surface.md).
    Compensated,
}

impl Surface {
    pub fn name(self) -> &'static str {
        match self {
            Surface::Paper => "paper",
            Surface::Compensated => "compensated",
        }
    }
}

/// Default bound on |θ*| of the compensated surface, rad (docs/compensated-surface.md §5).
pub const THETA_STAR_MAX_RAD: f64 = 0.25;

fn default_theta_star_max() -> f64 {
    THETA_STAR_MAX_RAD
}

/// Gains of the velocity law (17), the observer (23) and the sliding-mode laws (33), (39).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// λ1 of (9) and (17).
    pub lambda1: f64,
    /// λ2 of (30).
    pub lambda2: f64,
    /// λ3 of (31); must exceed λ3_crit = −g11/g21 (DESIGN §4).
    pub lambda3: f64,
    /// β1, β2 of (17).
    pub beta1: f64,
    pub beta2: f64,
    /// k1, k2 of (33).
    pub k1: f64,
    pub k2: f64,
    /// k3, k4 of (39).
    pub k3: f64,
    pub k4: f64,
    /// Diagonal of L1 = ∂K1/∂x̄2 in (23).
    pub l1: [f64; 3],
    /// Diagonal of L2 = ∂K2/∂x̄2 in (23).
    pub l2: [f64; 3],
    /// Switching function of the sliding-mode laws.
    pub switching: Switching,
    /// Half-width φ of the boundary layer for `sat` and `tanh` (ignored by `sign`).
    pub boundary_layer: f64,
    /// Cut-off of the first-order low-pass on the backward difference v̇_c, Hz; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vc_dot_cutoff_hz: Option<f64>,
    /// Sliding surface: `paper` (31) or `compensated`; absent = `paper`.
    #[serde(default)]
    pub surface: Surface,
    /// Bound on |θ*| of the compensated surface, rad (ignored by `paper`).
    #[serde(default = "default_theta_star_max")]
    pub theta_star_max_rad: f64,
}

impl Gains {
    pub fn validate(&self, section: &str) -> Result<(), ConfigError> {
        let scalars = [
            ("lambda1", self.lambda1),
            ("lambda2", self.lambda2),
            ("lambda3", self.lambda3),
            ("beta1", self.beta1),
            ("beta2", self.beta2),
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
            ("k4", self.k4),
            ("boundary_layer", self.boundary_layer),
            ("theta_star_max_rad", self.theta_star_max_rad),
        ];
        for (name, value) in scalars {
            positive(section, name, value)?;
        }
        for (name, diag) in [("l1", self.l1), ("l2", self.l2)] {
            for (i, value) in diag.iter().enumerate() {
                positive(section, &format!("{name}[{i}]"), *value)?;
            }
        }
        if let Some(fc) = self.vc_dot_cutoff_hz {
            positive(section, "vc_dot_cutoff_hz", fc)?;
        }
        Ok(())
    }
}

/// Safety and actuator limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Largest torque either wheel may be commanded, N·m (at the wheel).
    pub torque_per_wheel_nm: f64,
    /// |θ| beyond which the robot has fallen, rad.
    pub tilt_rad: f64,
}

impl Limits {
    pub fn validate(&self, section: &str) -> Result<(), ConfigError> {
        positive(section, "torque_per_wheel_nm", self.torque_per_wheel_nm)?;
        positive(section, "tilt_rad", self.tilt_rad)?;
        if self.tilt_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(invalid(
                section,
                "tilt_rad",
                format!("must be below π/2 (got {})", self.tilt_rad),
            ));
        }
        Ok(())
    }
}

/// Top-level sections of a configuration file that belong to the daemon, not the controller.
/// The controller's reader skips these and refuses any other unknown key.
pub const SYSTEM_SECTIONS: &[&str] = &["rt", "bus", "drives", "safety", "reference", "ipc"];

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

/// A loaded, validated controller configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    pub robot: RobotParams,
    pub rate_hz: f64,
    pub gains: Gains,
    pub limits: Limits,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    robot: RobotParams,
}

impl ControlConfig {
    /// The control period h = 1/rate, s.
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Parses a configuration and the robot parameters it refers to, and validates both.
    /// `load_robot` resolves `robot_params` to its text (file reading stays with the caller).
    pub fn parse(
        path: &Path,
        text: &str,
        load_robot: impl FnOnce(&Path) -> Result<String, ConfigError>,
    ) -> Result<Self, ConfigError> {
        let parse_error = |message: String| ConfigError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
        table.retain(|key, _| !SYSTEM_SECTIONS.contains(&key));
        const KNOWN: &[&str] = &["robot_params", "rate_hz", "controller", "limits"];
        if let Some(key) = table.keys().find(|k| !KNOWN.iter().any(|s| s == k)) {
            return Err(parse_error(format!(
                "unknown field `{key}`, expected one of {}",
                KNOWN
                    .iter()
                    .chain(SYSTEM_SECTIONS)
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let file: ControlFile = table
            .try_into()
            .map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
        let robot_path = path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(&file.robot_params);
        let robot_text = load_robot(&robot_path)?;
        let robot = parse_robot(&robot_path, &robot_text)?;
        Self::from_parts(robot, file)
    }

    /// Reads and validates a configuration file and its robot parameter file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = read(path)?;
        Self::parse(path, &text, read)
    }

    /// Validates already-parsed parts.
    pub fn from_parts(robot: RobotParams, file: ControlFile) -> Result<Self, ConfigError> {
        robot.validate("robot")?;
        positive("", "rate_hz", file.rate_hz)?;
        file.controller.validate("controller")?;
        file.limits.validate("limits")?;
        // A lean the controller aims for must stay inside what counts as upright.
        if file.controller.theta_star_max_rad >= file.limits.tilt_rad {
            return Err(invalid(
                "controller",
                "theta_star_max_rad",
                format!(
                    "must be below limits.tilt_rad = {} (got {})",
                    file.limits.tilt_rad, file.controller.theta_star_max_rad
                ),
            ));
        }
        Ok(Self {
            robot,
            rate_hz: file.rate_hz,
            gains: file.controller,
            limits: file.limits,
        })
    }
}

/// Parses and validates a robot parameter file (a `[robot]` table).
pub fn parse_robot(path: &Path, text: &str) -> Result<RobotParams, ConfigError> {
    let file: RobotFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    file.robot.validate("robot")?;
    Ok(file.robot)
}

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

/// The shipped default configuration (`deploy/config/paper.toml` and `robot.toml`): the paper's
/// §IV gains at 1 kHz with the parameter set of DESIGN §3.
pub fn paper_defaults() -> ControlConfig {
    ControlConfig::parse(Path::new("deploy/config/paper.toml"), PAPER_TOML, |_| {
        Ok(ROBOT_TOML.to_string())
    })
    .expect("the shipped deploy/config/paper.toml is valid (checked by a test)")
}

/// Text of `deploy/config/paper.toml`, built in so that the defaults are the shipped file.
pub const PAPER_TOML: &str = include_str!("../../deploy/config/paper.toml");
/// Text of `deploy/config/robot.toml`.
pub const ROBOT_TOML: &str = include_str!("../../deploy/config/robot.toml");

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(config: &str, robot: &str) -> Result<ControlConfig, ConfigError> {
        let robot = robot.to_string();
        ControlConfig::parse(Path::new("test.toml"), config, move |_| Ok(robot))
    }

    fn message(r: Result<ControlConfig, ConfigError>) -> String {
        r.expect_err("must be rejected").to_string()
    }

    #[test]
    fn shipped_files_are_valid_and_hold_the_paper_values() {
        let cfg = paper_defaults();
        assert_eq!(cfg.rate_hz, 1000.0);
        assert_eq!(cfg.gains.lambda3, 0.85);
        assert_eq!(cfg.gains.l2, [10.0, 5.0, 15.0]);
        assert_eq!(cfg.robot.mp, 4.0);
        assert_eq!(cfg.gains.switching, Switching::Sign);
        assert_eq!(cfg.gains.surface, Surface::Paper);
        assert_eq!(cfg.gains.theta_star_max_rad, THETA_STAR_MAX_RAD);
    }

    #[test]
    fn surface_defaults_to_the_papers_and_a_bad_value_is_named() {
        let line = "surface = \"paper\"";
        assert!(PAPER_TOML.contains(line));
        let cfg = parse(&PAPER_TOML.replace(line, ""), ROBOT_TOML).unwrap();
        assert_eq!(cfg.gains.surface, Surface::Paper);
        let text = PAPER_TOML.replace(line, "surface = \"compensated\"");
        let cfg = parse(&text, ROBOT_TOML).unwrap();
        assert_eq!(cfg.gains.surface, Surface::Compensated);

        for bad in [
            "surface = \"compensating\"",
            "surface = 1",
            "surface = \"Paper\"",
        ] {
            let msg = message(parse(&PAPER_TOML.replace(line, bad), ROBOT_TOML));
            assert!(msg.contains("surface"), "{bad}: {msg}");
        }
        let msg = message(parse(
            &PAPER_TOML.replace(line, "surface = \"compensating\""),
            ROBOT_TOML,
        ));
        assert!(
            msg.contains("compensating") && msg.contains("expected `paper` or `compensated`"),
            "{msg}"
        );
    }

    #[test]
    fn theta_star_bound_is_positive_and_inside_the_tilt_limit() {
        let with = |value: &str| {
            PAPER_TOML.replace(
                "surface = \"paper\"",
                &format!("surface = \"compensated\"\ntheta_star_max_rad = {value}"),
            )
        };
        let cfg = parse(&with("0.1"), ROBOT_TOML).unwrap();
        assert_eq!(cfg.gains.theta_star_max_rad, 0.1);
        let msg = message(parse(&with("-0.1"), ROBOT_TOML));
        assert!(
            msg.starts_with("controller.theta_star_max_rad must be > 0"),
            "{msg}"
        );
        let msg = message(parse(&with("1.2"), ROBOT_TOML));
        assert!(
            msg.starts_with("controller.theta_star_max_rad must be below limits.tilt_rad = 1.2"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_key_is_named() {
        let text = PAPER_TOML.replace("k4 = 1.0", "k4 = 1.0\nk5 = 2.0");
        let msg = message(parse(&text, ROBOT_TOML));
        assert!(msg.contains("unknown field `k5`"), "{msg}");
        let robot = ROBOT_TOML.replace("mp = 4.0", "mp = 4.0\nmass = 3.0");
        let msg = message(parse(PAPER_TOML, &robot));
        assert!(
            msg.contains("unknown field `mass`") && msg.contains("robot.toml"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_top_level_key_is_named_and_daemon_sections_are_skipped() {
        let msg = message(parse(&format!("rate_hx = 1.0\n{PAPER_TOML}"), ROBOT_TOML));
        assert!(msg.contains("unknown field `rate_hx`"), "{msg}");
        // paper.toml carries the daemon's sections; the controller's reader leaves them to the
        // daemon's, which refuses unknown keys inside them.
        assert!(PAPER_TOML.contains("\n[rt]\n") && PAPER_TOML.contains("\n[ipc]\n"));
        let cfg = parse(
            &PAPER_TOML.replace("[rt]\n", "[rt]\nnot_a_controller_key = 1\n"),
            ROBOT_TOML,
        );
        assert!(cfg.is_ok(), "{cfg:?}");
    }

    #[test]
    fn missing_key_is_named() {
        let text = PAPER_TOML.replace("lambda2 = 5.0\n", "");
        let msg = message(parse(&text, ROBOT_TOML));
        assert!(msg.contains("missing field `lambda2`"), "{msg}");
        let robot = ROBOT_TOML.replace("j_delta = 0.08", "");
        let msg = message(parse(PAPER_TOML, &robot));
        assert!(msg.contains("missing field `j_delta`"), "{msg}");
    }

    #[test]
    fn non_positive_parameters_are_named() {
        for (from, to, key) in [
            ("mp = 4.0", "mp = -4.0", "robot.mp"),
            ("l = 0.12", "l = 0.0", "robot.l"),
            ("jr = 0.002", "jr = -0.002", "robot.jr"),
            ("j_delta = 0.08", "j_delta = 0", "robot.j_delta"),
        ] {
            let robot = ROBOT_TOML.replace(from, to);
            let msg = message(parse(PAPER_TOML, &robot));
            assert!(
                msg.starts_with(key) && msg.contains("must be > 0"),
                "{to}: {msg}"
            );
        }
        let text = PAPER_TOML.replace("l2 = [10.0, 5.0, 15.0]", "l2 = [10.0, -5.0, 15.0]");
        let msg = message(parse(&text, ROBOT_TOML));
        assert!(msg.starts_with("controller.l2[1]"), "{msg}");
    }

    #[test]
    fn non_finite_numbers_are_named() {
        for (from, to, key) in [
            ("k1 = 10.0", "k1 = nan", "controller.k1"),
            ("rate_hz = 1000.0", "rate_hz = inf", "rate_hz"),
            ("tilt_rad = 1.2", "tilt_rad = -inf", "limits.tilt_rad"),
        ] {
            let text = PAPER_TOML.replace(from, to);
            let msg = message(parse(&text, ROBOT_TOML));
            assert!(
                msg.starts_with(key) && msg.contains("finite"),
                "{to}: {msg}"
            );
        }
        let robot = ROBOT_TOML.replace("g = 9.81", "g = nan");
        assert!(message(parse(PAPER_TOML, &robot)).starts_with("robot.g must be a finite"));
    }

    #[test]
    fn wrong_types_and_enum_values_are_named() {
        let text = PAPER_TOML.replace("switching = \"sign\"", "switching = \"bang\"");
        let msg = message(parse(&text, ROBOT_TOML));
        assert!(msg.contains("bang") && msg.contains("switching"), "{msg}");
        let text = PAPER_TOML.replace("k2 = 1.0", "k2 = \"one\"");
        let msg = message(parse(&text, ROBOT_TOML));
        assert!(msg.contains("k2"), "{msg}");
    }

    #[test]
    fn devices_pipes_and_huge_files_are_refused_naming_the_path() {
        let err = read(Path::new("/dev/zero")).unwrap_err();
        assert!(matches!(err, ConfigError::NotAFile { .. }), "{err}");
        assert!(err.to_string().contains("/dev/zero"), "{err}");
        let dir = std::env::temp_dir().join(format!("control-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.toml");
        std::fs::write(&big, vec![b'#'; MAX_FILE_BYTES as usize + 1]).unwrap();
        let err = read(&big).unwrap_err();
        assert!(
            matches!(err, ConfigError::TooLarge { limit, .. } if limit == MAX_FILE_BYTES),
            "{err}"
        );
        assert!(err.to_string().contains("big.toml"), "{err}");
        let fits = dir.join("fits.toml");
        std::fs::write(&fits, vec![b'#'; MAX_FILE_BYTES as usize]).unwrap();
        assert_eq!(read(&fits).unwrap().len() as u64, MAX_FILE_BYTES);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_robot_file_names_its_path() {
        let err = ControlConfig::load(Path::new("/nonexistent/balanced.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Io { .. }));
        assert!(
            err.to_string().contains("/nonexistent/balanced.toml"),
            "{err}"
        );
    }
}
