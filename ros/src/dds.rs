//! The DDS side: a ROS 2 node on RTPS (`ros2-client` on `rustdds`), what a stock ROS 2 install
//! (Fast DDS, Cyclone DDS) discovers: a participant announcing the node on `ros_discovery_info`,
//! topics `rt/<name>` of the ROS type names (`nav_msgs::msg::dds_::Odometry_`), CDR payloads.

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};
use serde::de::DeserializeOwned;
use serde::Serialize;
use thiserror::Error;

use crate::config::BridgeConfig;
use crate::msg::*;
use crate::{Incoming, Inputs, Outputs};

#[derive(Debug, Error)]
pub enum DdsError {
    #[error("DDS domain {domain}: {detail}")]
    Participant { domain: u16, detail: String },
    #[error("ROS node {node}: {detail}")]
    Node { node: String, detail: String },
    #[error("topic /{topic}: {detail}")]
    Topic { topic: String, detail: String },
}

/// Reliable, keep the last 10, volatile: what ROS 2's default publisher QoS is, and what
/// `ros2 topic echo` and RViz subscribe with.
const PUBLISHED: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::DEFAULT)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

/// Best effort: it matches reliable and best-effort publishers alike (teleop_twist_keyboard,
/// Nav2's controller, a joystick at sensor QoS); a lost Twist is replaced by the next one.
const CMD_VEL: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

enum CmdVelSubscription {
    Plain(Subscription<Twist>),
    Stamped(Subscription<TwistStamped>),
}

/// The bridge's ROS 2 node on DDS.
pub struct DdsSide {
    odom: Publisher<Odometry>,
    tf: Option<Publisher<TfMessage>>,
    imu: Publisher<Imu>,
    battery: Publisher<BatteryState>,
    joints: Publisher<JointState>,
    diagnostics: Publisher<DiagnosticArray>,
    cmd_vel: Option<CmdVelSubscription>,
    // Last: fields drop in order, and the endpoints go before their node and participant.
    node: Node,
    _context: Context,
}

fn topic_error(topic: &str, e: impl std::fmt::Debug) -> DdsError {
    DdsError::Topic {
        topic: topic.to_string(),
        detail: format!("{e:?}"),
    }
}

impl DdsSide {
    pub fn open(config: &BridgeConfig) -> Result<Self, DdsError> {
        let b = &config.bridge;
        let context =
            Context::with_options(ContextOptions::new().domain_id(b.domain_id)).map_err(|e| {
                DdsError::Participant {
                    domain: b.domain_id,
                    detail: format!("{e:?}"),
                }
            })?;
        let mut node = context
            .new_node(
                NodeName::new(&b.namespace, &b.node_name).map_err(|e| DdsError::Node {
                    node: b.node_name.clone(),
                    detail: format!("{e:?}"),
                })?,
                NodeOptions::new().enable_rosout(false),
            )
            .map_err(|e| DdsError::Node {
                node: b.node_name.clone(),
                detail: format!("{e:?}"),
            })?;
        let odom = publisher::<Odometry>(&mut node, "odom")?;
        let tf = if config.rates.publish_tf {
            Some(publisher_qos::<TfMessage>(
                &mut node,
                "tf",
                PUBLISHED.history(History::KeepLast { depth: 100 }),
            )?)
        } else {
            None
        };
        let imu = publisher::<Imu>(&mut node, "imu")?;
        let battery = publisher::<BatteryState>(&mut node, "battery_state")?;
        let joints = publisher::<JointState>(&mut node, "joint_states")?;
        let diagnostics = publisher::<DiagnosticArray>(&mut node, "diagnostics")?;
        let cmd_vel = if config.cmd_vel.enabled {
            let t = &config.cmd_vel.topic;
            Some(if config.cmd_vel.stamped {
                CmdVelSubscription::Stamped(subscription::<TwistStamped>(&mut node, t)?)
            } else {
                CmdVelSubscription::Plain(subscription::<Twist>(&mut node, t)?)
            })
        } else {
            None
        };
        Ok(Self {
            _context: context,
            node,
            odom,
            tf,
            imu,
            battery,
            joints,
            diagnostics,
            cmd_vel,
        })
    }

    /// Matched subscribers of `/odom` (for the log).
    pub fn odom_subscribers(&self) -> usize {
        self.odom.get_subscription_count(&self.node)
    }
}

impl Inputs for DdsSide {
    /// A payload that fails to decode is taken off the queue and reported, never retried.
    fn take_cmd_vel(&self, max: usize, out: &mut Vec<Incoming>) {
        let Some(sub) = &self.cmd_vel else { return };
        for _ in 0..max {
            let item = match sub {
                CmdVelSubscription::Plain(s) => {
                    s.take().map(|m| m.map(|(t, _)| Incoming::Twist(t, None)))
                }
                CmdVelSubscription::Stamped(s) => s
                    .take()
                    .map(|m| m.map(|(t, _)| Incoming::Twist(t.twist, Some(t.header.stamp)))),
            };
            match item {
                Ok(Some(i)) => out.push(i),
                Ok(None) => break,
                Err(e) => out.push(Incoming::Malformed(e.to_string())),
            }
        }
    }
}

impl Outputs for DdsSide {
    fn odometry(&mut self, m: Odometry) -> Result<(), String> {
        self.odom.publish(m).map_err(|e| format!("{e:?}"))
    }
    fn transform(&mut self, m: TfMessage) -> Result<(), String> {
        match &self.tf {
            Some(p) => p.publish(m).map_err(|e| format!("{e:?}")),
            None => Ok(()),
        }
    }
    fn imu(&mut self, m: Imu) -> Result<(), String> {
        self.imu.publish(m).map_err(|e| format!("{e:?}"))
    }
    fn battery(&mut self, m: BatteryState) -> Result<(), String> {
        self.battery.publish(m).map_err(|e| format!("{e:?}"))
    }
    fn joint_state(&mut self, m: JointState) -> Result<(), String> {
        self.joints.publish(m).map_err(|e| format!("{e:?}"))
    }
    fn diagnostics(&mut self, m: DiagnosticArray) -> Result<(), String> {
        self.diagnostics.publish(m).map_err(|e| format!("{e:?}"))
    }
}

fn type_name<T: RosType>() -> MessageTypeName {
    MessageTypeName::new(T::PACKAGE, T::NAME)
}

/// `topic` under the node's namespace, as an absolute name (`/ns/odom`: DDS `rt/ns/odom`).
fn ros_name(namespace: &str, topic: &str) -> Result<Name, DdsError> {
    let full = format!("{}/{topic}", namespace.trim_end_matches('/'));
    let (ns, base) = full.rsplit_once('/').expect("full has a slash");
    Name::new(if ns.is_empty() { "/" } else { ns }, base).map_err(|e| topic_error(topic, e))
}

fn publisher_qos<T: RosType + Serialize>(
    node: &mut Node,
    topic: &str,
    qos: QosProfile,
) -> Result<Publisher<T>, DdsError> {
    let t = node
        .create_topic(&ros_name(node.namespace(), topic)?, type_name::<T>(), &qos)
        .map_err(|e| topic_error(topic, e))?;
    node.create_publisher::<T>(&t, None)
        .map_err(|e| topic_error(topic, e))
}

fn publisher<T: RosType + Serialize>(
    node: &mut Node,
    topic: &str,
) -> Result<Publisher<T>, DdsError> {
    publisher_qos::<T>(node, topic, PUBLISHED)
}

fn subscription<T: RosType + DeserializeOwned + 'static>(
    node: &mut Node,
    topic: &str,
) -> Result<Subscription<T>, DdsError> {
    let t = node
        .create_topic(
            &ros_name(node.namespace(), topic)?,
            type_name::<T>(),
            &CMD_VEL,
        )
        .map_err(|e| topic_error(topic, e))?;
    node.create_subscription::<T>(&t, None)
        .map_err(|e| topic_error(topic, e))
}
