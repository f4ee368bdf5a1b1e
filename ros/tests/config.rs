//! The bridge's configuration: the shipped file is accepted, and each absurd value is refused
//! naming its key, through the one path `check` and `run` share.

use std::path::{Path, PathBuf};
use std::process::Command;

use ros_bridge::config::{BridgeConfig, ConfigError};

fn shipped() -> (PathBuf, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config/ros.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    (path, text)
}

fn refused_key(text: &str) -> String {
    match BridgeConfig::parse(Path::new("ros.toml"), text) {
        Err(ConfigError::Invalid { key, .. }) => key.to_string(),
        Err(e) => format!("not Invalid: {e}"),
        Ok(_) => "accepted".into(),
    }
}

#[test]
fn the_shipped_configuration_is_accepted_and_drives_nothing() {
    let (path, text) = shipped();
    let config = BridgeConfig::parse(&path, &text).unwrap();
    assert!(!config.cmd_vel.enabled, "the shipped file lets ROS 2 drive");
    assert_eq!(config.rates.odom_hz, 50.0);
    assert_eq!(
        (config.frames.odom.as_str(), config.frames.base.as_str()),
        ("odom", "base_link")
    );
}

#[test]
fn absurd_values_are_refused_naming_the_key() {
    let (_, text) = shipped();
    for (from, to, key) in [
        ("domain_id = 0 ", "domain_id = 233 ", "bridge.domain_id"),
        (
            "namespace = \"/\"",
            "namespace = \"robot\"",
            "bridge.namespace",
        ),
        (
            "namespace = \"/\"",
            "namespace = \"/a//b\"",
            "bridge.namespace",
        ),
        (
            "node_name = \"balanced\"",
            "node_name = \"9lives\"",
            "bridge.node_name",
        ),
        ("prefix = \"balanced\"", "prefix = \"\"", "bridge.prefix"),
        (
            "middleware = \"dds\"",
            "middleware = \"zenoh\"",
            "bridge.zenoh_config",
        ),
        ("odom = \"odom\"", "odom = \"/odom\"", "frames.odom"),
        ("base = \"base_link\"", "base = \"odom\"", "frames.base"),
        ("odom_hz = 50.0", "odom_hz = 0.0", "rates.odom_hz"),
        ("odom_hz = 50.0", "odom_hz = nan", "rates.odom_hz"),
        ("imu_hz = 50.0", "imu_hz = 1e9", "rates.imu_hz"),
        ("battery_hz = 1.0", "battery_hz = -1.0", "rates.battery_hz"),
        (
            "position_m2 = 1e-3",
            "position_m2 = 0.0",
            "covariance.position_m2",
        ),
        (
            "right = \"right_wheel_joint\"",
            "right = \"left_wheel_joint\"",
            "joints",
        ),
        (
            "topic = \"cmd_vel\"",
            "topic = \"/cmd_vel\"",
            "cmd_vel.topic",
        ),
        (
            "timeout_ms = 250.0",
            "timeout_ms = 0.0",
            "cmd_vel.timeout_ms",
        ),
        (
            "timeout_ms = 250.0",
            "timeout_ms = 1e9",
            "cmd_vel.timeout_ms",
        ),
        (
            "timeout_ms = 250.0",
            "timeout_ms = 30.0",
            "cmd_vel.timeout_ms",
        ),
        (
            "forward_hz = 50.0",
            "forward_hz = 1e6",
            "cmd_vel.forward_hz",
        ),
        (
            "max_stamp_age_ms = 250.0",
            "max_stamp_age_ms = inf",
            "cmd_vel.max_stamp_age_ms",
        ),
    ] {
        assert!(text.contains(from), "{from:?} not in ros.toml");
        assert_eq!(refused_key(&text.replacen(from, to, 1)), key, "{to}");
    }
}

#[test]
fn unknown_keys_and_wrong_types_are_parse_errors() {
    let (_, text) = shipped();
    for bad in [
        text.replace("[cmd_vel]", "[cmd_vel]\nenable = true"),
        text.replace("enabled = false", "enabled = \"yes\""),
        text.replace("[bridge]", "[bridge]\nrate = 3"),
    ] {
        match BridgeConfig::parse(Path::new("ros.toml"), &bad) {
            Err(ConfigError::Parse { message, .. }) => assert!(!message.is_empty()),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn check_exits_2_naming_the_key_and_0_on_the_shipped_file() {
    let (path, text) = shipped();
    let ok = Command::new(env!("CARGO_BIN_EXE_balanced-ros"))
        .args(["check", "--config", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("ROS 2 cannot drive"));
    let dir = std::env::temp_dir().join(format!("balanced-ros-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("ros.toml");
    std::fs::write(&bad, text.replace("odom_hz = 50.0", "odom_hz = 0.0")).unwrap();
    for sub in ["check", "run"] {
        let out = Command::new(env!("CARGO_BIN_EXE_balanced-ros"))
            .args([sub, "--config", bad.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{sub}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("rates.odom_hz = 0"), "{sub}: {err}");
    }
    let missing = Command::new(env!("CARGO_BIN_EXE_balanced-ros"))
        .args([
            "check",
            "--config",
            dir.join("absent.toml").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("absent.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}
