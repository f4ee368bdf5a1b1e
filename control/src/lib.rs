//! Pure maths of the balancing controller of "Robust Tracking Control for Self-balancing Mobile
//! Robots Using Disturbance Observer": the model (1)–(5) with its misprints corrected, the
//! velocity law (17), the nonlinear disturbance observer (23), the sliding-mode torques (33) and
//! (39), the gain check, reference trajectories, the offline simulator core and the baseline
//! controllers it compares the scheme with; and a disturbance-compensated sliding surface
//! (docs/compensated-surface.md).
//!
//! No I/O and no allocation happen in [`Controller::step`]; binaries own clocks, buses and threads.

pub mod baselines;
pub mod compensated;
pub mod config;
pub mod controller;
pub mod gaincheck;
pub mod kinematics;
pub mod law;
pub mod model;
pub mod observer;
pub mod params;
pub mod reference;
pub mod sim;
pub mod smc;

#[cfg(test)]
mod paper_tests;

pub use config::{ConfigError, ControlConfig, Gains, Limits, Surface, Switching};
pub use controller::{ControlOutput, Controller, Measurement};
pub use kinematics::{Pose, PoseError, RefSample};
pub use law::TrackingLaw;
pub use model::{Model, PlantState, Torques};
pub use params::RobotParams;
pub use reference::{Profile, Reference, VelocityTable};
pub use sim::{Disturbance, Metrics, OfflineSim, TraceRow};
