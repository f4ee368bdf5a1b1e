//! What a Zenoh configuration must say before the tunnel opens a session with it, and what the
//! tunnel sets itself whatever the file says: encrypted, mutually authenticated links only,
//! no announcing the robot to the network, and on the robot nothing written in from outside.
//!
//! The file is the owner's (addresses, certificates, passwords); the checks are ours, so no
//! edit of it can open the robot up (docs/remote.md, "Security model").

use std::path::{Path, PathBuf};

use serde_json::Value;
use thiserror::Error;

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
    /// On the robot: offers the daemon's telemetry, takes nothing in.
    Robot,
    /// On the other computer: puts the robot's telemetry into its own iceoryx2.
    Viewer,
}

/// The robot's Zenoh access control: every sample or deletion arriving from a peer is dropped
/// before it reaches the tunnel, so no peer can publish into the robot's services; and so are
/// the peers' offers (liveliness tokens, their queryables and replies), so the robot's link
/// never mirrors a viewer's service, which would create `state` and the rest with iceoryx2's
/// default sizes whenever the daemon is not running and lock the daemon out of its own
/// services. Queries and subscriptions from peers stay allowed: they are how the robot's offers
/// and samples reach them.
pub const ROBOT_ACCESS_CONTROL: &str = r#"{
    enabled: true,
    default_permission: "allow",
    rules: [{ id: "nothing-in",
              messages: ["put", "delete", "liveliness_token", "declare_queryable", "reply"],
              flows: ["ingress"], permission: "deny", key_exprs: ["**"] }],
    subjects: [{ id: "every-peer" }],
    policies: [{ rules: ["nothing-in"], subjects: ["every-peer"] }],
}"#;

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
    #[error("the Zenoh configuration {}: cannot set `{key}`: {detail}", path.display())]
    Enforce {
        path: PathBuf,
        key: &'static str,
        detail: String,
    },
}

/// Reads `path` (JSON5), checks it for `role` and returns it with the tunnel's own settings in.
pub fn load(path: &Path, role: Role) -> Result<zenoh::Config, PolicyError> {
    let text = read_limited(path)?;
    parse(path, &text, role)
}

/// [`load`] on text already read; `path` names it in errors.
pub fn parse(path: &Path, text: &str, role: Role) -> Result<zenoh::Config, PolicyError> {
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
            "with neither `listen` nor `connect` endpoints the tunnel reaches no one; name at least one (tls/HOST:PORT)",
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
    }

    // The tunnel's own settings, whatever the file says.
    let protocols = serde_json::to_string(&PROTOCOLS).expect("two strings serialise");
    enforce(path, &mut config, "transport/link/protocols", &protocols)?;
    if role == Role::Robot {
        enforce(path, &mut config, "access_control", ROBOT_ACCESS_CONTROL)?;
    }
    Ok(config)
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
                        "an endpoint is a string, e.g. \"tls/robot.local:7447\"",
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
