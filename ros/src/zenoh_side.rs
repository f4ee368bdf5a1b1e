//! The rmw_zenoh side: a ROS 2 node in rmw_zenoh's key space (`hiroz`), what ROS 2 with
//! `RMW_IMPLEMENTATION=rmw_zenoh_cpp` and its router (`rmw_zenohd`) discovers: liveliness tokens
//! `@ros2_lv/<domain>/…` for the node and each endpoint, data on
//! `<domain>/<topic>/<type>/RIHS01_<hash>`, the rmw_zenoh attachment on every sample. The
//! payloads are the same CDR the DDS side sends ([`crate::msg`] through `cdr-encoding`);
//! hiroz's generated types name the topics' types and hashes (a test checks that both
//! definitions give the same bytes).

use std::num::NonZeroUsize;
use std::path::Path;
use std::time::Duration;

use hiroz::context::ZContextBuilder;
use hiroz::pubsub::{ZPub, ZSub};
use hiroz::qos::{QosDurability, QosHistory, QosProfile, QosReliability};
use hiroz::Builder;
use serde::Serialize;
use thiserror::Error;

use crate::config::BridgeConfig;
use crate::msg::{self, BatteryState, DiagnosticArray, Imu, JointState, Odometry, TfMessage};
use crate::{Incoming, Inputs, Outputs};

#[derive(Debug, Error)]
pub enum ZenohError {
    #[error("the Zenoh configuration {path}: {detail}")]
    Config { path: String, detail: String },
    #[error("rmw_zenoh context (domain {domain}): {detail}")]
    Context { domain: u16, detail: String },
    #[error("ROS node {node}: {detail}")]
    Node { node: String, detail: String },
    #[error("topic {topic}: {detail}")]
    Topic { topic: String, detail: String },
}

/// The 4-byte encapsulation header of CDR little-endian (plain CDR, XCDR1), as rmw_zenoh sends.
pub const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// `m` as rmw_zenoh's payload: the header, then the CDR body.
pub fn cdr<T: Serialize>(m: &T) -> Result<Vec<u8>, String> {
    let body = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(m).map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A payload decoded as `T` (any trailing alignment padding is allowed).
pub fn from_cdr<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let Some((header, body)) = bytes.split_first_chunk::<4>() else {
        return Err(format!(
            "{} bytes: shorter than the CDR header",
            bytes.len()
        ));
    };
    if header[..2] != CDR_LE[..2] {
        return Err(format!(
            "encapsulation {:02x}{:02x}, not CDR_LE (0001)",
            header[0], header[1]
        ));
    }
    cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)
        .map(|(m, _)| m)
        .map_err(|e| e.to_string())
}

type Pub<T> = ZPub<T, <T as hiroz::msg::ZMessage>::Serdes>;

enum CmdVel {
    Plain(
        ZSub<
            hiroz_msgs::geometry_msgs::Twist,
            zenoh::sample::Sample,
            <hiroz_msgs::geometry_msgs::Twist as hiroz::msg::ZMessage>::Serdes,
        >,
    ),
    Stamped(
        ZSub<
            hiroz_msgs::geometry_msgs::TwistStamped,
            zenoh::sample::Sample,
            <hiroz_msgs::geometry_msgs::TwistStamped as hiroz::msg::ZMessage>::Serdes,
        >,
    ),
}

/// The bridge's ROS 2 node on rmw_zenoh.
pub struct ZenohSide {
    odom: Pub<hiroz_msgs::nav_msgs::Odometry>,
    tf: Option<Pub<hiroz_msgs::tf2_msgs::TFMessage>>,
    imu: Pub<hiroz_msgs::sensor_msgs::Imu>,
    battery: Pub<hiroz_msgs::sensor_msgs::BatteryState>,
    joints: Pub<hiroz_msgs::sensor_msgs::JointState>,
    diagnostics: Pub<hiroz_msgs::diagnostic_msgs::DiagnosticArray>,
    cmd_vel: Option<CmdVel>,
    // Last: the endpoints' tokens go before the node's and the session.
    _node: hiroz::node::ZNode,
    _context: hiroz::context::ZContext,
}

/// Reliable, keep the last 10, volatile: ROS 2's default publisher QoS.
fn published() -> QosProfile {
    QosProfile {
        reliability: QosReliability::Reliable,
        durability: QosDurability::Volatile,
        history: QosHistory::KeepLast(NonZeroUsize::new(10).expect("10 > 0")),
        ..Default::default()
    }
}

/// Best effort for `/cmd_vel`, as on DDS: a lost Twist is replaced by the next.
fn cmd_vel_qos() -> QosProfile {
    QosProfile {
        reliability: QosReliability::BestEffort,
        ..published()
    }
}

fn topic_error(topic: &str, e: impl std::fmt::Display) -> ZenohError {
    ZenohError::Topic {
        topic: topic.to_string(),
        detail: e.to_string(),
    }
}

/// The topic under the node's namespace, absolute (`/ns/odom`).
fn full_name(namespace: &str, topic: &str) -> String {
    format!("{}/{topic}", namespace.trim_end_matches('/'))
}

impl ZenohSide {
    pub fn open(config: &BridgeConfig, zenoh_config: &Path) -> Result<Self, ZenohError> {
        let b = &config.bridge;
        let zc = zenoh::Config::from_file(zenoh_config).map_err(|e| ZenohError::Config {
            path: zenoh_config.display().to_string(),
            detail: e.to_string(),
        })?;
        let context = ZContextBuilder::default()
            .with_zenoh_config(zc)
            .with_domain_id(b.domain_id as usize)
            .build()
            .map_err(|e| ZenohError::Context {
                domain: b.domain_id,
                detail: e.to_string(),
            })?;
        let node = context
            .create_node(&b.node_name)
            .with_namespace(&b.namespace)
            .without_parameters()
            .build()
            .map_err(|e| ZenohError::Node {
                node: b.node_name.clone(),
                detail: e.to_string(),
            })?;
        let ns = &b.namespace;
        macro_rules! publisher {
            ($t:ty, $topic:expr, $qos:expr) => {{
                let name = full_name(ns, $topic);
                node.create_pub::<$t>(&name)
                    .with_qos($qos)
                    .build()
                    .map_err(|e| topic_error(&name, e))?
            }};
        }
        let tf_qos = QosProfile {
            history: QosHistory::KeepLast(NonZeroUsize::new(100).expect("100 > 0")),
            ..published()
        };
        let cmd_vel = if config.cmd_vel.enabled {
            let name = full_name(ns, &config.cmd_vel.topic);
            Some(if config.cmd_vel.stamped {
                CmdVel::Stamped(
                    node.create_sub::<hiroz_msgs::geometry_msgs::TwistStamped>(&name)
                        .with_qos(cmd_vel_qos())
                        .build()
                        .map_err(|e| topic_error(&name, e))?,
                )
            } else {
                CmdVel::Plain(
                    node.create_sub::<hiroz_msgs::geometry_msgs::Twist>(&name)
                        .with_qos(cmd_vel_qos())
                        .build()
                        .map_err(|e| topic_error(&name, e))?,
                )
            })
        } else {
            None
        };
        Ok(Self {
            odom: publisher!(hiroz_msgs::nav_msgs::Odometry, "odom", published()),
            tf: if config.rates.publish_tf {
                Some(publisher!(hiroz_msgs::tf2_msgs::TFMessage, "tf", tf_qos))
            } else {
                None
            },
            imu: publisher!(hiroz_msgs::sensor_msgs::Imu, "imu", published()),
            battery: publisher!(
                hiroz_msgs::sensor_msgs::BatteryState,
                "battery_state",
                published()
            ),
            joints: publisher!(
                hiroz_msgs::sensor_msgs::JointState,
                "joint_states",
                published()
            ),
            diagnostics: publisher!(
                hiroz_msgs::diagnostic_msgs::DiagnosticArray,
                "diagnostics",
                published()
            ),
            cmd_vel,
            _node: node,
            _context: context,
        })
    }
}

impl Inputs for ZenohSide {
    /// Decoded here, not by hiroz: a payload that does not decode is reported, never retried.
    fn take_cmd_vel(&self, max: usize, out: &mut Vec<Incoming>) {
        let Some(sub) = &self.cmd_vel else { return };
        for _ in 0..max {
            let sample = match sub {
                CmdVel::Plain(s) => s.recv_serialized_timeout(Duration::ZERO),
                CmdVel::Stamped(s) => s.recv_serialized_timeout(Duration::ZERO),
            };
            let Ok(sample) = sample else { break };
            let bytes = sample.payload().to_bytes();
            out.push(match sub {
                CmdVel::Plain(_) => match from_cdr::<msg::Twist>(&bytes) {
                    Ok(t) => Incoming::Twist(t, None),
                    Err(e) => Incoming::Malformed(e),
                },
                CmdVel::Stamped(_) => match from_cdr::<msg::TwistStamped>(&bytes) {
                    Ok(t) => Incoming::Twist(t.twist, Some(t.header.stamp)),
                    Err(e) => Incoming::Malformed(e),
                },
            });
        }
    }
}

fn put<T: hiroz::msg::ZMessage, M: Serialize>(p: &Pub<T>, m: &M) -> Result<(), String> {
    p.publish_serialized(cdr(m)?).map_err(|e| e.to_string())
}

impl Outputs for ZenohSide {
    fn odometry(&mut self, m: Odometry) -> Result<(), String> {
        put(&self.odom, &m)
    }
    fn transform(&mut self, m: TfMessage) -> Result<(), String> {
        match &self.tf {
            Some(p) => put(p, &m),
            None => Ok(()),
        }
    }
    fn imu(&mut self, m: Imu) -> Result<(), String> {
        put(&self.imu, &m)
    }
    fn battery(&mut self, m: BatteryState) -> Result<(), String> {
        put(&self.battery, &m)
    }
    fn joint_state(&mut self, m: JointState) -> Result<(), String> {
        put(&self.joints, &m)
    }
    fn diagnostics(&mut self, m: DiagnosticArray) -> Result<(), String> {
        put(&self.diagnostics, &m)
    }
}
