//! The shipped Zenoh configurations pass the tunnel's checks, and every edit a careless owner
//! (or an attacker with write access to the file) would make to weaken them is refused, naming
//! the key.

mod common;

use std::path::Path;

use common::{certs, edited, shipped, viewer};
use tunnel::policy::{self, Access, PolicyError, Role};

fn refused_key(path: &Path, text: &str, role: Role) -> &'static str {
    match policy::parse(path, text, role, &Access::nobody()) {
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
    let robot = policy::parse(&path, &text, Role::Robot, &Access::nobody()).unwrap();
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
    let viewer = policy::parse(&path, &text, Role::Viewer, &Access::nobody()).unwrap();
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
        let text = edited(&text, "quic/[::]:7447", endpoint);
        assert_eq!(
            refused_key(&path, &text, Role::Robot),
            "listen/endpoints",
            "{endpoint}"
        );
    }
    let (path, text) = viewer();
    let text = edited(&text, "quic/robot.local:7447", "tcp/robot.local:7447");
    assert_eq!(refused_key(&path, &text, Role::Viewer), "connect/endpoints");
    // A plain endpoint hidden among good ones, and in Zenoh's per-mode form.
    let (path, text) = shipped("robot.json5");
    let text = edited(
        &text,
        r#"listen: { endpoints: ["quic/[::]:7447"] }"#,
        r#"listen: { endpoints: { peer: ["quic/[::]:7447", "tcp/[::]:7448"] } }"#,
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
    let text = edited(&text, r#"["quic/[::]:7447"]"#, "[]");
    assert_eq!(refused_key(&path, &text, Role::Robot), "listen/endpoints");
}

#[test]
fn unreadable_and_malformed_files_name_the_file() {
    let missing = Path::new("/nonexistent/robot.json5");
    let e = policy::load(missing, Role::Robot, &Access::nobody()).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/robot.json5"), "{e}");
    let e = policy::parse(missing, "{ mode: ", Role::Robot, &Access::nobody()).unwrap_err();
    assert!(matches!(e, PolicyError::Parse { .. }), "{e}");
    let e = policy::parse(
        missing,
        "{ no_such_key: 1 }",
        Role::Robot,
        &Access::nobody(),
    )
    .unwrap_err();
    assert!(matches!(e, PolicyError::Parse { .. }), "{e}");
}

#[test]
fn endpoint_settings_that_override_the_tls_section_are_refused() {
    let (path, text) = shipped("robot.json5");
    for suffix in ["#enable_mtls=false", "#root_ca_certificate_file=/tmp/x.pem"] {
        let text = edited(&text, "quic/[::]:7447", &format!("quic/[::]:7447{suffix}"));
        assert_eq!(
            refused_key(&path, &text, Role::Robot),
            "listen/endpoints",
            "{suffix}"
        );
    }
    let (path, text) = viewer();
    let text = edited(
        &text,
        "quic/robot.local:7447",
        "quic/robot.local:7447#verify_name_on_connect=false",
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
    match policy::parse(&path, &text, Role::Viewer, &Access::nobody()) {
        Err(PolicyError::Unreadable { key, file, .. }) => {
            assert_eq!(key, "transport/link/tls/connect_certificate");
            assert!(file.ends_with("missing.pem"), "{file}");
        }
        other => panic!("{other:?}"),
    }
}

/// The robot's access control as the configuration Zenoh reads: its rules by id, and the
/// rule ids of the policy of each subject.
struct Acl {
    default: String,
    rules: Vec<serde_json::Value>,
    subjects: Vec<serde_json::Value>,
    policies: Vec<serde_json::Value>,
}

impl Acl {
    fn of(access: &Access) -> Self {
        let (path, text) = shipped("robot.json5");
        let robot = policy::parse(&path, &text, Role::Robot, access).unwrap();
        let get = |key: &str| -> serde_json::Value {
            serde_json::from_str(&robot.get_json(&format!("access_control/{key}")).unwrap())
                .unwrap()
        };
        let list = |key: &str| get(key).as_array().unwrap().clone();
        Self {
            default: get("default_permission").as_str().unwrap().to_string(),
            rules: list("rules"),
            subjects: list("subjects"),
            policies: list("policies"),
        }
    }

    fn rule(&self, id: &str) -> &serde_json::Value {
        self.rules
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("no rule {id}"))
    }

    /// The rule ids that apply to `subject`.
    fn rules_of(&self, subject: &str) -> Vec<String> {
        self.policies
            .iter()
            .filter(|p| {
                p["subjects"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|s| s == subject)
            })
            .flat_map(|p| p["rules"].as_array().unwrap().iter())
            .map(|r| r.as_str().unwrap().to_string())
            .collect()
    }

    /// Every (message, key) an allow rule of `subject` admits coming in.
    fn admitted(&self, subject: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for id in self.rules_of(subject) {
            let rule = self.rule(&id);
            let ingress = rule["flows"]
                .as_array()
                .unwrap()
                .iter()
                .any(|f| f == "ingress");
            if rule["permission"] != "allow" || !ingress {
                continue;
            }
            for m in rule["messages"].as_array().unwrap() {
                for k in rule["key_exprs"].as_array().unwrap() {
                    out.push((m.as_str().unwrap().into(), k.as_str().unwrap().into()));
                }
            }
        }
        out.sort();
        out
    }
}

fn strings(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    let mut out: Vec<_> = pairs
        .iter()
        .map(|(m, k)| (m.to_string(), k.to_string()))
        .collect();
    out.sort();
    out
}

#[test]
fn the_robot_takes_in_neither_samples_nor_offers() {
    let acl = Acl::of(&Access::nobody());
    // Deny unless allowed: a message no rule names is dropped.
    assert_eq!(acl.default, "deny");
    let nothing_in = acl.rule("nothing-in");
    assert_eq!(nothing_in["permission"], "deny");
    assert_eq!(nothing_in["key_exprs"], serde_json::json!(["**"]));
    for message in [
        "put",
        "delete",
        "liveliness_token",
        "declare_queryable",
        "reply",
    ] {
        assert!(
            nothing_in["messages"]
                .as_array()
                .unwrap()
                .iter()
                .any(|m| m == message),
            "{message} not denied"
        );
    }
    // One subject, of every property (no name, no interface, …): every peer.
    assert_eq!(acl.subjects.len(), 1);
    let every = acl.subjects[0].as_object().unwrap();
    assert_eq!(every["id"], "every-peer");
    assert!(
        every.iter().all(|(k, v)| k == "id" || v.is_null()),
        "{every:?}"
    );
    assert!(acl
        .rules_of("every-peer")
        .contains(&"nothing-in".to_string()));
    // What comes in: what the telemetry's peers must ask for, on the carrier's keys alone.
    assert_eq!(
        acl.admitted("every-peer"),
        strings(&[
            ("declare_liveliness_subscriber", "iox2/**"),
            ("declare_subscriber", "iox2/**"),
            ("liveliness_query", "iox2/**"),
            ("query", "iox2/**"),
        ])
    );
}

#[test]
fn driving_admits_the_command_key_from_the_named_certificates_and_e_stops_from_every_peer() {
    let robots = [
        ipc_types::ServiceNames::new("r1").unwrap(),
        ipc_types::ServiceNames::new("r2").unwrap(),
    ];
    let access = Access::drivers(&robots, &["viewer-alice".into(), "base".into()]).unwrap();
    let acl = Acl::of(&access);
    assert_eq!(acl.default, "deny");
    let drivers = acl.subjects.iter().find(|s| s["id"] == "drivers").unwrap();
    assert_eq!(
        drivers["cert_common_names"],
        serde_json::json!(["viewer-alice", "base"])
    );
    let telemetry = [
        ("declare_liveliness_subscriber", "iox2/**"),
        ("declare_subscriber", "iox2/**"),
        ("liveliness_query", "iox2/**"),
        ("query", "iox2/**"),
    ];
    let mut every_peer = telemetry.to_vec();
    every_peer.extend([
        ("query", "balanced/r1/estop"),
        ("query", "balanced/r2/estop"),
    ]);
    assert_eq!(acl.admitted("every-peer"), strings(&every_peer));
    assert_eq!(
        acl.admitted("drivers"),
        strings(&[
            ("query", "balanced/r1/command"),
            ("query", "balanced/r2/command")
        ])
    );
    // A peer matching both subjects is allowed by either; so the drivers' subject denies what
    // every peer is denied, or its default-less policy would let a driver write in.
    for subject in ["every-peer", "drivers"] {
        assert!(
            acl.rules_of(subject).contains(&"nothing-in".to_string()),
            "{subject}"
        );
    }
}

#[test]
fn commands_are_refused_over_tls() {
    let robots = [ipc_types::ServiceNames::new("r1").unwrap()];
    let driving = Access::drivers(&robots, &["viewer-alice".into()]).unwrap();
    let (path, text) = shipped("robot.json5");
    let tls = edited(&text, "quic/[::]:7447", "tls/[::]:7447");
    // Telemetry alone may still go over tls/; commands may not.
    assert!(policy::parse(&path, &tls, Role::Robot, &Access::nobody()).is_ok());
    match policy::parse(&path, &tls, Role::Robot, &driving) {
        Err(PolicyError::Refused { key, why, .. }) => {
            assert_eq!(key, "listen/endpoints");
            assert!(why.contains("quic/"), "{why}");
        }
        other => panic!("{other:?}"),
    }
    assert!(policy::parse(&path, &text, Role::Robot, &driving).is_ok());
    let (path, text) = viewer();
    let tls = edited(&text, "quic/robot.local:7447", "tls/robot.local:7447");
    let config = policy::parse(&path, &tls, Role::Viewer, &Access::nobody()).unwrap();
    assert!(matches!(
        policy::commands_over_quic_only(&path, &config),
        Err(PolicyError::Refused {
            key: "connect/endpoints",
            ..
        })
    ));
    let config = policy::parse(&path, &text, Role::Viewer, &Access::nobody()).unwrap();
    assert!(policy::commands_over_quic_only(&path, &config).is_ok());
}
