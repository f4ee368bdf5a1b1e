//! Baseline controllers for comparison with the paper's scheme, on the same velocity law (17)
//! and the same torque split and limits: an LQR on the model linearised about upright and the
//! PID cascade common on hobby and research robots. The sliding-mode law without the observer
//! is `Controller::with_observer(false)`.

pub mod lqr;
pub mod pid;
pub mod riccati;

pub use lqr::{Lqr, LqrWeights};
pub use pid::{Pid, PidGains};
pub use riccati::RiccatiError;
