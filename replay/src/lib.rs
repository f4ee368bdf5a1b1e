//! `balanced replay`: a recording's received bus frames fed again, period by period with their
//! recorded times, through the daemon's own [`daemon::control_loop::ControlLoop`], its bus and
//! clock injected ([`engine`]).
//!
//! With the recording's own configuration (stored in the log by `balanced-log`) every frame,
//! state sample, observer sample and event comes out bit for bit as recorded, or [`compare`]
//! names the first period and field that differs. With another configuration it is an
//! open-loop counterfactual: what that controller would have commanded on the same inputs (the
//! plant is not simulated again), written as a new MCAP beside a comparison figure.
//! docs/replay.md says what is recorded and what breaks bit-identity.

pub mod compare;
pub mod engine;
pub mod log;
pub mod run;

pub use compare::Difference;
pub use engine::{PeriodOutput, Replayer};
pub use log::{Log, LogError, Period};
pub use run::{check, counterfactual, Checked, Counterfactual, ReplayError};
