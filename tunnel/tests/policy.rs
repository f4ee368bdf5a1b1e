//! The shipped Zenoh configurations pass the tunnel's checks, and every edit a careless owner
//! (or an attacker with write access to the file) would make to weaken them is refused, naming
//! the key.

use std::path::{Path, PathBuf};

use tunnel::policy::{self, PolicyError, Role};

/// Certificates made by the shipped script, once for all the tests of this file.
fn certs() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir =
            std::env::temp_dir().join(format!("balanced-policy-certs-{}", std::process::id()));
        let out = std::process::Command::new("bash")
            .arg(deploy().join("make-certs.sh"))
            .arg(&dir)
            .output()
            .expect("running make-certs.sh");
        assert!(
            out.status.success(),
            "make-certs.sh: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/tunnel")
}

/// A shipped file, its certificate paths pointed at [`certs`].
fn shipped(file: &str) -> (PathBuf, String) {
    let path = deploy().join(file);
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("/etc/balanced/tunnel/", &format!("{}/", certs().display()));
    (path, text)
}

/// The shipped viewer file with a real password in place of the placeholder.
fn viewer() -> (PathBuf, String) {
    let (path, text) = shipped("viewer.json5");
    (
        path,
        text.replace(policy::PLACEHOLDER_PASSWORD, "0123456789abcdef"),
    )
}

fn edited(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from:?} is not in the shipped file");
    text.replace(from, to)
}

fn refused_key(path: &Path, text: &str, role: Role) -> &'static str {
    match policy::parse(path, text, role) {
        Err(PolicyError::Refused { key, why, .. }) => {
            assert!(!why.is_empty());
            key
        }
        Err(other) => panic!("refused for another reason: {other}"),
        Ok(_) => panic!("accepted:\n{text}"),
    }
}

#[test]
fn the_shipped_configurations_are_accepted() {
    let (path, text) = shipped("robot.json5");
    let robot = policy::parse(&path, &text, Role::Robot).unwrap();
    // The robot's access control is the tunnel's, whatever the file says.
    assert_eq!(robot.get_json("access_control/enabled").unwrap(), "true");
    assert!(robot
        .get_json("access_control/rules")
        .unwrap()
        .contains("\"ingress\""));
    assert_eq!(
        robot.get_json("transport/link/protocols").unwrap(),
        r#"["tls","quic"]"#
    );
    let (path, text) = viewer();
    let viewer = policy::parse(&path, &text, Role::Viewer).unwrap();
    assert_eq!(viewer.get_json("access_control/enabled").unwrap(), "false");
}

#[test]
fn the_placeholder_password_is_refused() {
    let (path, text) = shipped("viewer.json5");
    assert_eq!(
        refused_key(&path, &text, Role::Viewer),
        "transport/auth/usrpwd/password"
    );
}

#[test]
fn unencrypted_endpoints_are_refused() {
    let (path, text) = shipped("robot.json5");
    for endpoint in [
        "tcp/0.0.0.0:7447",
        "udp/0.0.0.0:7447",
        "ws/0.0.0.0:7447",
        "unixsock-stream/x",
    ] {
        let text = edited(&text, "tls/0.0.0.0:7447", endpoint);
        assert_eq!(
            refused_key(&path, &text, Role::Robot),
            "listen/endpoints",
            "{endpoint}"
        );
    }
    let (path, text) = viewer();
    let text = edited(&text, "tls/robot.local:7447", "tcp/robot.local:7447");
    assert_eq!(refused_key(&path, &text, Role::Viewer), "connect/endpoints");
    // A plain endpoint hidden among good ones, and in Zenoh's per-mode form.
    let (path, text) = shipped("robot.json5");
    let text = edited(
        &text,
        r#"listen: { endpoints: ["tls/0.0.0.0:7447"] }"#,
        r#"listen: { endpoints: { peer: ["tls/0.0.0.0:7447", "tcp/0.0.0.0:7448"] } }"#,
    );
    assert_eq!(refused_key(&path, &text, Role::Robot), "listen/endpoints");
}

#[test]
fn weaker_authentication_is_refused() {
    let (path, text) = shipped("robot.json5");
    let cases = [
        (
            "enable_mtls: true",
            "enable_mtls: false",
            "transport/link/tls/enable_mtls",
        ),
        ("enable_mtls: true,", "", "transport/link/tls/enable_mtls"),
        (
            &format!("root_ca_certificate: \"{}/ca.pem\",", certs().display()),
            "",
            "transport/link/tls/root_ca_certificate",
        ),
        (
            &format!("listen_certificate: \"{}/robot.pem\",", certs().display()),
            "",
            "transport/link/tls/listen_certificate",
        ),
        (
            "multicast: { enabled: false }",
            "multicast: { enabled: true }",
            "scouting/multicast/enabled",
        ),
        // Left out, Zenoh scouts by multicast.
        (
            "multicast: { enabled: false }, ",
            "",
            "scouting/multicast/enabled",
        ),
    ];
    for (from, to, key) in cases {
        assert_eq!(
            refused_key(&path, &edited(&text, from, to), Role::Robot),
            key,
            "{from} -> {to}"
        );
    }
    let (path, text) = viewer();
    let cases = [
        (
            "verify_name_on_connect: true",
            "verify_name_on_connect: false",
            "transport/link/tls/verify_name_on_connect",
        ),
        (
            &format!("connect_certificate: \"{}/viewer.pem\",", certs().display()),
            "",
            "transport/link/tls/connect_certificate",
        ),
    ];
    for (from, to, key) in cases {
        assert_eq!(
            refused_key(&path, &edited(&text, from, to), Role::Viewer),
            key,
            "{from} -> {to}"
        );
    }
}

#[test]
fn the_robot_keeps_its_own_access_control() {
    let (path, text) = shipped("robot.json5");
    let text = edited(
        &text,
        "mode: \"peer\",",
        "mode: \"peer\", access_control: { enabled: true, default_permission: \"allow\" },",
    );
    assert_eq!(
        refused_key(&path, &text, Role::Robot),
        "access_control/enabled"
    );
    let (path, text) = shipped("robot.json5");
    let text = edited(
        &text,
        "mode: \"peer\",",
        "mode: \"peer\", adminspace: { enabled: true },",
    );
    assert_eq!(refused_key(&path, &text, Role::Robot), "adminspace/enabled");
}

#[test]
fn no_endpoint_at_all_is_refused() {
    let (path, text) = shipped("robot.json5");
    let text = edited(&text, r#"["tls/0.0.0.0:7447"]"#, "[]");
    assert_eq!(refused_key(&path, &text, Role::Robot), "listen/endpoints");
}

#[test]
fn unreadable_and_malformed_files_name_the_file() {
    let missing = Path::new("/nonexistent/robot.json5");
    let e = policy::load(missing, Role::Robot).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/robot.json5"), "{e}");
    let e = policy::parse(missing, "{ mode: ", Role::Robot).unwrap_err();
    assert!(matches!(e, PolicyError::Parse { .. }), "{e}");
    let e = policy::parse(missing, "{ no_such_key: 1 }", Role::Robot).unwrap_err();
    assert!(matches!(e, PolicyError::Parse { .. }), "{e}");
}

#[test]
fn endpoint_settings_that_override_the_tls_section_are_refused() {
    let (path, text) = shipped("robot.json5");
    for suffix in ["#enable_mtls=false", "#root_ca_certificate_file=/tmp/x.pem"] {
        let text = edited(
            &text,
            "tls/0.0.0.0:7447",
            &format!("tls/0.0.0.0:7447{suffix}"),
        );
        assert_eq!(
            refused_key(&path, &text, Role::Robot),
            "listen/endpoints",
            "{suffix}"
        );
    }
    let (path, text) = viewer();
    let text = edited(
        &text,
        "tls/robot.local:7447",
        "tls/robot.local:7447#verify_name_on_connect=false",
    );
    assert_eq!(refused_key(&path, &text, Role::Viewer), "connect/endpoints");
}

#[test]
fn gossip_and_included_files_are_refused() {
    let (path, text) = shipped("robot.json5");
    let gossip = edited(
        &text,
        "gossip: { enabled: false }",
        "gossip: { enabled: true }",
    );
    assert_eq!(
        refused_key(&path, &gossip, Role::Robot),
        "scouting/gossip/enabled"
    );
    let left_out = edited(&text, ", gossip: { enabled: false }", "");
    assert_eq!(
        refused_key(&path, &left_out, Role::Robot),
        "scouting/gossip/enabled"
    );
    let include = edited(
        &text,
        "mode: \"peer\",",
        "mode: \"peer\", __config__: \"/etc/other.json5\",",
    );
    assert_eq!(refused_key(&path, &include, Role::Robot), "__config__");
}

#[test]
fn a_certificate_that_cannot_be_read_is_named() {
    let (path, text) = viewer();
    let text = edited(&text, "viewer.pem", "missing.pem");
    match policy::parse(&path, &text, Role::Viewer) {
        Err(PolicyError::Unreadable { key, file, .. }) => {
            assert_eq!(key, "transport/link/tls/connect_certificate");
            assert!(file.ends_with("missing.pem"), "{file}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_robot_takes_in_neither_samples_nor_offers() {
    let (path, text) = shipped("robot.json5");
    let robot = policy::parse(&path, &text, Role::Robot).unwrap();
    let rules = robot.get_json("access_control/rules").unwrap();
    for message in [
        "put",
        "delete",
        "liveliness_token",
        "declare_queryable",
        "reply",
    ] {
        assert!(
            rules.contains(&format!("\"{message}\"")),
            "{message} not denied: {rules}"
        );
    }
    // What the robot's offers and samples need from peers stays allowed.
    for message in ["\"query\"", "declare_subscriber"] {
        assert!(!rules.contains(message), "{message} denied: {rules}");
    }
}
