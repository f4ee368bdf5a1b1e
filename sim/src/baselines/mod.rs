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

use control::controller::ControlOutput;
use control::kinematics::{PoseError, VelocityCommand};
use control::model::Torques;
use control::smc::WheelTorques;

/// The output of a baseline: (Cθ, Cδ) split over the wheels within `limit`. v̇_c, σ, s and D̂
/// belong to the sliding-mode scheme and are left at 0.
fn output(
    error: PoseError,
    command: VelocityCommand,
    c_theta: f64,
    c_delta: f64,
    limit: f64,
) -> ControlOutput {
    let wheels = WheelTorques::split(c_theta, c_delta, limit);
    ControlOutput {
        error,
        command,
        demanded: Torques { c_theta, c_delta },
        wheels,
        applied: wheels.applied(),
        ..ControlOutput::default()
    }
}
