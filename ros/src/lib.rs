//! balanced-ros: the daemon's telemetry as ROS 2 topics and `/cmd_vel` as its velocity command,
//! over DDS or rmw_zenoh (docs/ros2.md). A client of the daemon's iceoryx2 services like the
//! monitor: it links neither the controller nor the drivers, and what it forwards goes through
//! the daemon's own command path (bounds, lease, refusals).
//!
//! - [`config`]: the typed, bounded configuration;
//! - [`msg`]: the ROS 2 messages as serde structs in `.msg` field order;
//! - [`convert`]: samples → messages (pure);
//! - [`cmd_vel`]: the `/cmd_vel` gate (pure, injected time);
//! - [`bridge`]: both together, generic over the middleware's [`Outputs`];
//! - [`daemon`]: the iceoryx2 side; [`dds`] and [`zenoh_side`]: the two ROS 2 middlewares.

pub mod bridge;
pub mod cmd_vel;
pub mod config;
pub mod convert;
pub mod daemon;
pub mod dds;
pub mod msg;
pub mod zenoh_side;

use msg::{BatteryState, DiagnosticArray, Imu, JointState, Odometry, TfMessage, Time, Twist};

/// Where the bridge's messages go: one implementation per middleware.
pub trait Outputs {
    fn odometry(&mut self, m: Odometry) -> Result<(), String>;
    fn transform(&mut self, m: TfMessage) -> Result<(), String>;
    fn imu(&mut self, m: Imu) -> Result<(), String>;
    fn battery(&mut self, m: BatteryState) -> Result<(), String>;
    fn joint_state(&mut self, m: JointState) -> Result<(), String>;
    fn diagnostics(&mut self, m: DiagnosticArray) -> Result<(), String>;
}

/// A `/cmd_vel` message as it came off the wire.
pub enum Incoming {
    /// Decoded: the twist and, for TwistStamped, its stamp.
    Twist(Twist, Option<Time>),
    /// Did not decode as the configured type: why.
    Malformed(String),
}

/// Where `/cmd_vel` comes from: one implementation per middleware.
pub trait Inputs {
    /// Every message that arrived, at most `max`.
    fn take_cmd_vel(&self, max: usize, out: &mut Vec<Incoming>);
}
