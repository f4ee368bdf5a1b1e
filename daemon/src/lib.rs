//! The daemon `balanced`: configuration, odometry, safety state machine, the real-time thread
//! toolkit, loop statistics, the control loop and its publishers, and the parts `run`
//! supervises (control thread, command server, telemetry, statistics, signals, systemd). The
//! binary wires them to a bus, a clock and a thread.

pub mod command_server;
pub mod commission;
pub mod config;
pub mod config_topic;
pub mod control_loop;
pub mod control_thread;
pub mod health;
pub mod ipc;
pub mod loop_stats;
pub mod odometry;
pub mod rt;
pub mod run;
pub mod safety;
pub mod signals;
pub mod stats_publisher;
pub mod telemetry;
pub mod watchdog;
