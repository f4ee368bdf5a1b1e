//! Pure maths of the balancing controller of "Robust Tracking Control for Self-balancing Mobile
//! Robots Using Disturbance Observer": the model (1)–(5) with its misprints corrected, the
//! velocity law (17), the nonlinear disturbance observer (23), the sliding-mode torques (33) and
//! (39), the gain check, reference trajectories, and a disturbance-compensated sliding surface
//! (docs/compensated-surface.md); the typed configuration sections with their validation and
//! the paper's parameters as values.
//!
//! No files, no I/O and no allocation in [`Controller::step`]: the configuration file is read by
//! the `settings` crate, the offline simulator and the baselines live in `sim`, and binaries own
//! clocks, buses and threads.

pub mod battery;
pub mod compensated;
pub mod config;
pub mod controller;
pub mod excitation;
pub mod gaincheck;
pub mod kinematics;
pub mod law;
pub mod model;
pub mod observer;
pub mod paper;
pub mod params;
pub mod reference;
pub mod smc;
pub mod timing;
pub mod validation;

pub use config::{ControlConfig, Gains, Limits, ObserverKind, Surface, Switching};
pub use controller::{ControlOutput, Controller, Measurement};
pub use excitation::{Excitation, ExcitationError, ExcitationSpec};
pub use kinematics::{Pose, PoseError, RefSample};
pub use law::TrackingLaw;
pub use model::{Drivetrain, Model, PlantState, Torques};
pub use paper::paper_defaults;
pub use params::RobotParams;
pub use reference::{Profile, Reference, TableError, VelocityTable};
pub use timing::{period_timing, PeriodTiming, StepKind, MAX_STEP_PERIODS, MAX_WALL_STEP_S};
pub use validation::Invalid;
