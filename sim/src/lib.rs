//! The offline simulator: the plant of the model (1) and a tracking law stepped in lock-step,
//! deterministic, with the disturbances, seeded sensor noise and latency of the paper's cases
//! and the study; the run's rows and metrics; and the baseline controllers (LQR, PID cascade)
//! the paper's scheme is compared with. Used by `balanced-sim` and the tests, never linked into
//! the daemon: nothing here runs on the robot.

pub mod baselines;
pub mod disturbance;
pub mod metrics;
pub mod offline;
pub mod sensors;
pub mod timing;

pub use disturbance::Disturbance;
pub use metrics::Metrics;
pub use offline::{run_to_end, simulate, OfflineSim, StepRule, MAX_PLANT_STEP_S};
pub use records::TraceRow;
pub use sensors::{SensorError, SensorNoise, Sensors, MAX_LATENCY_PERIODS};
pub use timing::{LoopClock, TimingError, TimingModel, TimingPreset};
