//! The bridge's configuration (`/etc/balanced/ros.toml`): typed, every key bounded, checked once
//! at start-up by [`BridgeConfig::load`] (`balanced-ros check` and `run` share it).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;
use thiserror::Error;

/// The configuration could not be used; each variant names the file and the key.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {key} = {value}: {why}")]
    Invalid {
        path: PathBuf,
        key: &'static str,
        value: String,
        why: String,
    },
}

/// Which ROS 2 middleware the bridge speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Middleware {
    /// DDS/RTPS, what a stock ROS 2 install (Fast DDS, Cyclone DDS) speaks.
    Dds,
    /// rmw_zenoh's key space over Zenoh.
    Zenoh,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    pub bridge: Bridge,
    #[serde(default)]
    pub frames: Frames,
    #[serde(default)]
    pub rates: Rates,
    #[serde(default)]
    pub covariance: Covariance,
    #[serde(default)]
    pub joints: Joints,
    #[serde(default)]
    pub cmd_vel: CmdVel,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bridge {
    pub middleware: Middleware,
    /// ROS_DOMAIN_ID (0–232: DDS maps it to UDP ports, rmw_zenoh to the key space).
    #[serde(default)]
    pub domain_id: u16,
    /// The node's namespace, `/` or `/name[/name…]`.
    #[serde(default = "default_namespace")]
    pub namespace: String,
    #[serde(default = "default_node")]
    pub node_name: String,
    /// The daemon's `ipc.prefix`.
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// rmw_zenoh only: the Zenoh configuration (JSON5) the session opens with.
    #[serde(default)]
    pub zenoh_config: Option<PathBuf>,
}

/// REP 105 frame names.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Frames {
    pub odom: String,
    pub base: String,
    pub imu: String,
}

impl Default for Frames {
    fn default() -> Self {
        Self {
            odom: "odom".into(),
            base: "base_link".into(),
            imu: "base_link".into(),
        }
    }
}

/// Publication rates, Hz; `publish_tf = false` leaves odom → base_link to an EKF.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    pub odom_hz: f64,
    pub publish_tf: bool,
    pub imu_hz: f64,
    pub joint_states_hz: f64,
    pub battery_hz: f64,
    pub diagnostics_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            odom_hz: 50.0,
            publish_tf: true,
            imu_hz: 50.0,
            joint_states_hz: 50.0,
            battery_hz: 1.0,
            diagnostics_hz: 1.0,
        }
    }
}

/// The variances the odometry and IMU messages carry (diagonal, SI units squared).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Covariance {
    pub position_m2: f64,
    pub yaw_rad2: f64,
    pub linear_velocity_m2_s2: f64,
    pub yaw_rate_rad2_s2: f64,
    /// z, roll and pitch of the planar odometry: not observed.
    pub unobserved: f64,
    pub gyro_rad2_s2: f64,
}

impl Default for Covariance {
    fn default() -> Self {
        Self {
            position_m2: 1e-3,
            yaw_rad2: 1e-2,
            linear_velocity_m2_s2: 1e-3,
            yaw_rate_rad2_s2: 1e-2,
            unobserved: 1e6,
            gyro_rad2_s2: 1e-4,
        }
    }
}

/// The wheel joints of `/joint_states` (the URDF's names).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Joints {
    pub left: String,
    pub right: String,
}

impl Default for Joints {
    fn default() -> Self {
        Self {
            left: "left_wheel_joint".into(),
            right: "right_wheel_joint".into(),
        }
    }
}

/// `/cmd_vel` → the daemon's velocity command. Off unless enabled: then the bridge subscribes
/// and forwards the newest valid message at `forward_hz` while messages keep coming.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CmdVel {
    pub enabled: bool,
    pub topic: String,
    /// geometry_msgs/TwistStamped (Jazzy's diff_drive_controller, Nav2) instead of Twist.
    pub stamped: bool,
    /// No new valid message this long → one zero velocity, then nothing (the daemon's lease is
    /// the bound when the bridge itself stops).
    pub timeout_ms: f64,
    pub forward_hz: f64,
    /// Stamped only: older than this (by the bridge's real-time clock) is refused as stale.
    pub max_stamp_age_ms: f64,
    /// Stamped only: further ahead than this is refused as from the future.
    pub max_stamp_future_ms: f64,
}

impl Default for CmdVel {
    fn default() -> Self {
        Self {
            enabled: false,
            topic: "cmd_vel".into(),
            stamped: false,
            timeout_ms: 250.0,
            forward_hz: 50.0,
            max_stamp_age_ms: 250.0,
            max_stamp_future_ms: 50.0,
        }
    }
}

impl CmdVel {
    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.timeout_ms * 1e-3)
    }

    pub fn forward_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.forward_hz)
    }
}

fn default_namespace() -> String {
    "/".into()
}
fn default_node() -> String {
    "balanced".into()
}
fn default_prefix() -> String {
    ipc_types::services::DEFAULT_PREFIX.into()
}

/// A ROS name token: a letter first, then letters, digits and underscores.
fn is_token(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(f) if f.is_ascii_alphabetic())
        && c.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !s.contains("__")
}

impl BridgeConfig {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses and checks `text`, read from `path`.
    pub fn parse(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        config.check(path)?;
        Ok(config)
    }

    fn check(&self, path: &Path) -> Result<(), ConfigError> {
        let invalid = |key: &'static str, value: String, why: &str| ConfigError::Invalid {
            path: path.to_path_buf(),
            key,
            value,
            why: why.to_string(),
        };
        let range = |key: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(invalid(
                    key,
                    v.to_string(),
                    &format!("must be within {lo}..={hi}"),
                ))
            }
        };
        let b = &self.bridge;
        if b.domain_id > 232 {
            return Err(invalid(
                "bridge.domain_id",
                b.domain_id.to_string(),
                "must be within 0..=232",
            ));
        }
        let ns_ok = b.namespace == "/"
            || (b.namespace.starts_with('/') && b.namespace[1..].split('/').all(is_token));
        if !ns_ok {
            return Err(invalid(
                "bridge.namespace",
                format!("{:?}", b.namespace),
                "must be / or /name[/name...] (letters, digits, _)",
            ));
        }
        if !is_token(&b.node_name) {
            return Err(invalid(
                "bridge.node_name",
                format!("{:?}", b.node_name),
                "must be a ROS name: a letter, then letters, digits, _",
            ));
        }
        ipc_types::ServiceNames::new(&b.prefix)
            .map_err(|e| invalid("bridge.prefix", format!("{:?}", b.prefix), &e.to_string()))?;
        match (b.middleware, &b.zenoh_config) {
            (Middleware::Zenoh, None) => {
                return Err(invalid(
                    "bridge.zenoh_config",
                    "(absent)".into(),
                    "middleware = \"zenoh\" needs the Zenoh configuration to open",
                ));
            }
            (Middleware::Dds, Some(p)) => {
                return Err(invalid(
                    "bridge.zenoh_config",
                    p.display().to_string(),
                    "only with middleware = \"zenoh\"",
                ));
            }
            _ => {}
        }
        for (key, frame) in [
            ("frames.odom", &self.frames.odom),
            ("frames.base", &self.frames.base),
            ("frames.imu", &self.frames.imu),
        ] {
            if frame.is_empty() || frame.starts_with('/') || frame.chars().any(char::is_whitespace)
            {
                return Err(invalid(
                    key,
                    format!("{frame:?}"),
                    "must be a tf2 frame id: not empty, no leading /, no spaces",
                ));
            }
        }
        if self.frames.odom == self.frames.base {
            return Err(invalid(
                "frames.base",
                format!("{:?}", self.frames.base),
                "must differ from frames.odom",
            ));
        }
        let r = &self.rates;
        range("rates.odom_hz", r.odom_hz, 1.0, 200.0)?;
        range("rates.imu_hz", r.imu_hz, 1.0, 200.0)?;
        range("rates.joint_states_hz", r.joint_states_hz, 1.0, 200.0)?;
        range("rates.battery_hz", r.battery_hz, 0.1, 10.0)?;
        range("rates.diagnostics_hz", r.diagnostics_hz, 0.1, 10.0)?;
        let c = &self.covariance;
        for (key, v) in [
            ("covariance.position_m2", c.position_m2),
            ("covariance.yaw_rad2", c.yaw_rad2),
            ("covariance.linear_velocity_m2_s2", c.linear_velocity_m2_s2),
            ("covariance.yaw_rate_rad2_s2", c.yaw_rate_rad2_s2),
            ("covariance.unobserved", c.unobserved),
            ("covariance.gyro_rad2_s2", c.gyro_rad2_s2),
        ] {
            // Zero would tell an EKF the value is exact (robot_localization refuses all-zero).
            range(key, v, 1e-12, 1e12)?;
        }
        if !is_token(&self.joints.left)
            || !is_token(&self.joints.right)
            || self.joints.left == self.joints.right
        {
            return Err(invalid(
                "joints",
                format!("{:?}, {:?}", self.joints.left, self.joints.right),
                "must be two different ROS names",
            ));
        }
        let v = &self.cmd_vel;
        if !v.topic.split('/').all(is_token) {
            return Err(invalid(
                "cmd_vel.topic",
                format!("{:?}", v.topic),
                "must be a relative ROS topic name (letters, digits, _, /)",
            ));
        }
        range("cmd_vel.forward_hz", v.forward_hz, 5.0, 200.0)?;
        // Above the daemon's shortest lease (100 ms) the lease, not the bridge, would stop it.
        range("cmd_vel.timeout_ms", v.timeout_ms, 20.0, 1000.0)?;
        if v.timeout_ms * 1e-3 < 2.0 / v.forward_hz {
            return Err(invalid(
                "cmd_vel.timeout_ms",
                v.timeout_ms.to_string(),
                "must cover at least two forward periods (2 / cmd_vel.forward_hz)",
            ));
        }
        range("cmd_vel.max_stamp_age_ms", v.max_stamp_age_ms, 1.0, 2000.0)?;
        range(
            "cmd_vel.max_stamp_future_ms",
            v.max_stamp_future_ms,
            0.0,
            1000.0,
        )?;
        Ok(())
    }
}
