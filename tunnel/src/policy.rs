//! What a Zenoh configuration must say before the tunnel opens a session with it, and what the
//! tunnel sets itself whatever the file says: encrypted, mutually authenticated links only,
//! no announcing the robot to the network, and on the robot nothing written in from outside.
//!
//! The file is the owner's (addresses, certificates, passwords); the checks are ours, so no
//! edit of it can open the robot up (docs/remote.md, "Security model").

use std::path::{Path, PathBuf};

use ipc_types::ServiceNames;
use serde_json::{json, Value};
use thiserror::Error;

use crate::drive;

/// A Zenoh configuration larger than this is refused unread.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The link protocols a tunnel may use: both are TLS 1.3 underneath.
pub const PROTOCOLS: [&str; 2] = ["tls", "quic"];

/// The password of the shipped viewer configuration, refused so that it is never used.
pub const PLACEHOLDER_PASSWORD: &str = "CHANGE-ME";

/// The keys that name a certificate, key or password file: each must be readable at start, so
/// that a missing one stops the tunnel with its name instead of a session that never connects.
const FILE_KEYS: [&str; 6] = [
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
    "transport/auth/usrpwd/dictionary_file",
];

/// Which side of the tunnel a process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// On the robot: offers the daemon's telemetry, takes in only what [`Access`] admits.
    Robot,
    /// On the other computer: puts the robot's telemetry into its own iceoryx2.
    Viewer,
}

/// Who may send the robot commands through the tunnel: nobody unless certificates are named
/// (docs/remote.md, "Driving from another computer").
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Access {
    robots: Vec<ServiceNames>,
    drivers: Vec<String>,
}

/// The longest common name a certificate can carry (X.509's upper bound).
pub const MAX_COMMON_NAME: usize = 64;

impl Access {
    /// Nothing comes in but what the telemetry's peers must ask for: the default.
    pub fn nobody() -> Self {
        Self::default()
    }

    /// Arm, disarm, e-stop and velocity requests for `robots` from the certificates whose
    /// common names are `drivers`, and e-stops from every authenticated peer; with no
    /// `drivers`, [`Access::nobody`].
    pub fn drivers(robots: &[ServiceNames], drivers: &[String]) -> Result<Self, PolicyError> {
        let mut names: Vec<String> = Vec::new();
        for name in drivers {
            let why = if name.trim().is_empty() {
                Some("it is empty")
            } else if name.trim() != name {
                Some("it begins or ends with white space, which no certificate's name matches")
            } else if name.len() > MAX_COMMON_NAME {
                Some("it is longer than the 64 bytes a certificate's common name can have")
            } else if name.chars().any(char::is_control) {
                Some("it has a control character")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(PolicyError::CommonName {
                    name: name.clone(),
                    why,
                });
            }
            if !names.contains(name) {
                names.push(name.clone());
            }
        }
        if names.is_empty() {
            return Ok(Self::nobody());
        }
        Ok(Self {
            robots: robots.to_vec(),
            drivers: names,
        })
    }

    /// True when some certificate may drive (and so every peer may e-stop).
    pub fn driving(&self) -> bool {
        !self.drivers.is_empty()
    }

    /// The common names allowed to drive.
    pub fn driver_names(&self) -> &[String] {
        &self.drivers
    }
}

/// Every message type Zenoh's access control knows.
const MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// The key space of iceoryx2's Zenoh carrier (its offers and channels).
const CARRIER_KEYS: &str = "iox2/**";

/// The robot's Zenoh access control, set by the program whatever the file says.
///
/// `default_permission` is deny, and a message passes only if a rule allows it: in Zenoh 1.x a
/// subject's deny rules are looked at first, then its allow rules, and a rule applies only when
/// its key expression includes the message's whole key, so a query on `**` or `balanced/**` is
/// allowed by no rule below and dropped. A peer matches every subject it fits, and one subject's
/// allow is enough; so the drivers' subject carries the `nothing-in` rule as well, and allows
/// nothing a peer may not do but the command keys.
///
/// - every peer: nothing comes in (`put`, `delete`, liveliness tokens, queryables, replies:
///   no peer publishes into the robot's services, and the robot's link never mirrors a viewer's
///   offer, which would create `state` and the rest with iceoryx2's default sizes whenever the
///   daemon is not running); what the telemetry's peers must ask for is allowed on the carrier's
///   keys only (queries, subscriptions, liveliness); the robot's own messages go out on those
///   keys and its command keys;
/// - when driving is on: queries on each robot's e-stop key from every peer, on its command key
///   from the named certificates only.
pub fn robot_access_control(access: &Access) -> String {
    let estop: Vec<String> = access.robots.iter().map(drive::estop_key).collect();
    let command: Vec<String> = access.robots.iter().map(drive::command_key).collect();
    let mut out_keys = vec![CARRIER_KEYS.to_string()];
    if access.driving() {
        out_keys.extend(estop.iter().chain(&command).cloned());
    }
    let mut rules = vec![
        json!({ "id": "nothing-in", "flows": ["ingress"], "permission": "deny",
                "messages": ["put", "delete", "liveliness_token", "declare_queryable", "reply"],
                "key_exprs": ["**"] }),
        json!({ "id": "telemetry-asked", "flows": ["ingress"], "permission": "allow",
                "messages": ["query", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                "key_exprs": [CARRIER_KEYS] }),
        json!({ "id": "robot-out", "flows": ["egress"], "permission": "allow",
                "messages": MESSAGES, "key_exprs": out_keys }),
    ];
    let mut subjects = vec![json!({ "id": "every-peer" })];
    let mut every_peer = vec!["nothing-in", "telemetry-asked", "robot-out"];
    let mut policies = Vec::new();
    if access.driving() {
        rules.push(
            json!({ "id": "estop-in", "flows": ["ingress"], "permission": "allow",
                           "messages": ["query"], "key_exprs": estop }),
        );
        rules.push(
            json!({ "id": "command-in", "flows": ["ingress"], "permission": "allow",
                           "messages": ["query"], "key_exprs": command }),
        );
        every_peer.push("estop-in");
        subjects.push(json!({ "id": "drivers", "cert_common_names": access.drivers }));
        policies.push(json!({ "rules": ["nothing-in", "command-in"], "subjects": ["drivers"] }));
    }
    policies.insert(
        0,
        json!({ "rules": every_peer, "subjects": ["every-peer"] }),
    );
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
    .to_string()
}

/// Why a Zenoh configuration was refused.
#[derive(Debug, Error)]
pub enum PolicyError {
    #[error("cannot read the Zenoh configuration {}: {detail}", path.display())]
    Read { path: PathBuf, detail: String },
    #[error("the Zenoh configuration {} is larger than {MAX_CONFIG_BYTES} bytes", path.display())]
    TooLarge { path: PathBuf },
    #[error("the Zenoh configuration {} is not valid: {detail}", path.display())]
    Parse { path: PathBuf, detail: String },
    #[error("the Zenoh configuration {}: `{key}` is {found}: {why}", path.display())]
    Refused {
        path: PathBuf,
        key: &'static str,
        found: String,
        why: &'static str,
    },
    #[error("the Zenoh configuration {}: `{key}` names {file}, which cannot be read: {detail}", path.display())]
    Unreadable {
        path: PathBuf,
        key: &'static str,
        file: String,
        detail: String,
    },
    #[error("--drive-allow {name:?}: {why}")]
    CommonName { name: String, why: &'static str },
    #[error("the Zenoh configuration {}: cannot set `{key}`: {detail}", path.display())]
    Enforce {
        path: PathBuf,
        key: &'static str,
        detail: String,
    },
}

/// Reads `path` (JSON5), checks it for `role` and returns it with the tunnel's own settings in;
/// on the robot, the access control of [`robot_access_control`] for `access` (a viewer's is the
/// file's own, and `access` is not used).
pub fn load(path: &Path, role: Role, access: &Access) -> Result<zenoh::Config, PolicyError> {
    let text = read_limited(path)?;
    parse(path, &text, role, access)
}

/// [`load`] on text already read; `path` names it in errors.
pub fn parse(
    path: &Path,
    text: &str,
    role: Role,
    access: &Access,
) -> Result<zenoh::Config, PolicyError> {
    // Before Zenoh reads it: an include would be read unbounded and unchecked.
    if text.contains("__config__") {
        return Err(PolicyError::Refused {
            path: path.to_path_buf(),
            key: "__config__",
            found: "an included file".into(),
            why: "the whole configuration must be in this one file, where it is checked",
        });
    }
    let mut config = zenoh::Config::from_json5(text).map_err(|e| PolicyError::Parse {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let check = Check {
        path,
        config: &config,
    };
    check.refuse_if("scouting/gossip/enabled", |v| v != &Value::Bool(false),
        "gossip makes this side connect to whatever addresses its peers pass on; set it to false and name the peers in `listen`/`connect`")?;
    check.refuse_if("scouting/multicast/enabled", |v| v != &Value::Bool(false),
        "multicast scouting announces the robot to everything on the network and connects to whatever answers; set it to false and name the peers in `listen`/`connect`")?;
    check.refuse_if("adminspace/enabled", |v| v == &Value::Bool(true),
        "the admin space lets peers read (and, with write permission, change) this configuration; set it to false")?;
    let listen = check.endpoints("listen/endpoints")?;
    let connect = check.endpoints("connect/endpoints")?;
    if listen.is_empty() && connect.is_empty() {
        return Err(check.refused(
            "listen/endpoints",
            "[]".into(),
            "with neither `listen` nor `connect` endpoints the tunnel reaches no one; name at least one (quic/HOST:PORT)",
        ));
    }
    for endpoint in listen.iter().chain(&connect) {
        let key = if listen.contains(endpoint) {
            "listen/endpoints"
        } else {
            "connect/endpoints"
        };
        if endpoint.contains('#') {
            return Err(check.refused(
                key,
                format!("{endpoint:?}"),
                "settings after `#` override the TLS section for that endpoint (mutual TLS, the CA, name checks); put them in transport/link/tls",
            ));
        }
        let protocol = endpoint.split('/').next().unwrap_or_default();
        if !PROTOCOLS.contains(&protocol) {
            return Err(check.refused(
                key,
                format!("{endpoint:?}"),
                "only tls/ and quic/ endpoints are allowed: anything else is unencrypted or unauthenticated",
            ));
        }
    }
    check.refuse_if(
        "transport/link/tls/enable_mtls",
        |v| v != &Value::Bool(true),
        "both sides must prove who they are with a certificate of the same CA; set it to true",
    )?;
    check.refuse_if("transport/link/tls/verify_name_on_connect", |v| v == &Value::Bool(false),
        "the name the viewer connects to must be the one in the robot's certificate; remove it or set it to true")?;
    check.require_one_of(
        &[
            "transport/link/tls/root_ca_certificate",
            "transport/link/tls/root_ca_certificate_base64",
        ],
        "the CA that both sides' certificates are checked against",
    )?;
    if !listen.is_empty() {
        check.require_one_of(
            &[
                "transport/link/tls/listen_certificate",
                "transport/link/tls/listen_certificate_base64",
            ],
            "the certificate this side presents to peers that connect to it",
        )?;
        check.require_one_of(
            &[
                "transport/link/tls/listen_private_key",
                "transport/link/tls/listen_private_key_base64",
            ],
            "the private key of the listen certificate",
        )?;
    }
    if !connect.is_empty() {
        check.require_one_of(
            &[
                "transport/link/tls/connect_certificate",
                "transport/link/tls/connect_certificate_base64",
            ],
            "the certificate this side presents to the peers it connects to (mutual TLS)",
        )?;
        check.require_one_of(
            &[
                "transport/link/tls/connect_private_key",
                "transport/link/tls/connect_private_key_base64",
            ],
            "the private key of the connect certificate",
        )?;
    }
    check.refuse_if(
        "transport/auth/usrpwd/password",
        |v| v == &Value::String(PLACEHOLDER_PASSWORD.into()),
        "that is the shipped placeholder; put the password make-certs.sh wrote into users.txt",
    )?;
    for key in FILE_KEYS {
        if let Value::String(file) = check.value(key) {
            if let Err(e) = std::fs::File::open(&file) {
                return Err(PolicyError::Unreadable {
                    path: path.to_path_buf(),
                    key,
                    file,
                    detail: e.to_string(),
                });
            }
        }
    }
    if role == Role::Robot {
        check.refuse_if("access_control/enabled", |v| v == &Value::Bool(true),
            "the robot's access control is balanced-tunnel's own (nothing written in from peers); remove the section and narrow who connects with certificates and user/password")?;
        if access.driving() {
            check.quic_only()?;
        }
    }

    // The tunnel's own settings, whatever the file says.
    let protocols = serde_json::to_string(&PROTOCOLS).expect("two strings serialise");
    enforce(path, &mut config, "transport/link/protocols", &protocols)?;
    if role == Role::Robot {
        enforce(
            path,
            &mut config,
            "access_control",
            &robot_access_control(access),
        )?;
    }
    Ok(config)
}

/// Refuses `tls/` endpoints in a configuration that carries commands (a viewer with `--drive`;
/// [`parse`] does it for a robot with drivers).
pub fn commands_over_quic_only(path: &Path, config: &zenoh::Config) -> Result<(), PolicyError> {
    Check { path, config }.quic_only()
}

struct Check<'a> {
    path: &'a Path,
    config: &'a zenoh::Config,
}

impl Check<'_> {
    fn value(&self, key: &str) -> Value {
        self.config
            .get_json(key)
            .ok()
            .and_then(|text| serde_json::from_str(&text).ok())
            .unwrap_or(Value::Null)
    }

    fn refused(&self, key: &'static str, found: String, why: &'static str) -> PolicyError {
        PolicyError::Refused {
            path: self.path.to_path_buf(),
            key,
            found,
            why,
        }
    }

    /// Refuses when `bad` holds for the key's value (`null` when the file leaves it out, which
    /// is Zenoh's default for that key).
    fn refuse_if(
        &self,
        key: &'static str,
        bad: impl Fn(&Value) -> bool,
        why: &'static str,
    ) -> Result<(), PolicyError> {
        let value = self.value(key);
        if bad(&value) {
            let found = match value {
                Value::Null => "not set (Zenoh's default)".to_string(),
                other => other.to_string(),
            };
            return Err(self.refused(key, found, why));
        }
        Ok(())
    }

    fn require_one_of(&self, keys: &[&'static str], what: &'static str) -> Result<(), PolicyError> {
        if keys.iter().any(|k| !matches!(self.value(k), Value::Null)) {
            return Ok(());
        }
        Err(self.refused(keys[0], "not set".into(), what))
    }

    /// With commands in one direction and telemetry in the other, a `tls/` link of Zenoh 1.10
    /// is read and written from two threads at once (eclipse-zenoh/zenoh#2557): refused.
    fn quic_only(&self) -> Result<(), PolicyError> {
        for key in ["listen/endpoints", "connect/endpoints"] {
            if let Some(tls) = self
                .endpoints(key)?
                .into_iter()
                .find(|e| e.starts_with("tls/"))
            {
                return Err(self.refused(key, format!("{tls:?}"),
                    "commands go over quic/ only: Zenoh 1.10's tls/ link reads and writes one TLS connection from two threads at once, which with traffic both ways can abort the tunnel (docs/remote.md, \"Why QUIC\")"));
            }
        }
        Ok(())
    }

    /// The endpoints under `key`, a list or Zenoh's per-mode map of lists.
    fn endpoints(&self, key: &'static str) -> Result<Vec<String>, PolicyError> {
        let lists = match self.value(key) {
            Value::Null => Vec::new(),
            Value::Array(list) => vec![list],
            Value::Object(by_mode) => by_mode
                .into_iter()
                .filter_map(|(_, v)| match v {
                    Value::Array(list) => Some(list),
                    _ => None,
                })
                .collect(),
            other => {
                return Err(self.refused(key, other.to_string(), "expected a list of endpoints"))
            }
        };
        let mut out = Vec::new();
        for item in lists.into_iter().flatten() {
            match item {
                Value::String(s) => out.push(s),
                other => {
                    return Err(self.refused(
                        key,
                        other.to_string(),
                        "an endpoint is a string, e.g. \"quic/robot.local:7447\"",
                    ))
                }
            }
        }
        Ok(out)
    }
}

fn enforce(
    path: &Path,
    config: &mut zenoh::Config,
    key: &'static str,
    value: &str,
) -> Result<(), PolicyError> {
    config
        .insert_json5(key, value)
        .map_err(|e| PolicyError::Enforce {
            path: path.to_path_buf(),
            key,
            detail: e.to_string(),
        })
}

fn read_limited(path: &Path) -> Result<String, PolicyError> {
    ipc_types::root::read_at_most(path, MAX_CONFIG_BYTES)
        .map_err(|e| PolicyError::Read {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?
        .ok_or_else(|| PolicyError::TooLarge {
            path: path.to_path_buf(),
        })
}
