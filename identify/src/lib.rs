//! Least-squares identification of the robot's parameters from a recording of it balancing under
//! an excitation reference (docs/identification.md).
//!
//! The plant of `control::model` with a drivetrain (`control::Drivetrain`: each wheel's torque
//! scale k_i and viscous friction b) is linear in the base parameters θ = [Jr, Mp·L, I, Jδ, k_R,
//! k_L, b] once the measured Mp, Mr, R, D̄ and g are known:
//!
//! ```text
//! (E1) M·v̇ + MpL·(cosθ·θ̈ − sinθ·θ̇²) = (τ_R + τ_L)/R          M  = Mp + 2Mr + 2Jr/R²
//! (E2) MpL·(cosθ·v̇ − g·sinθ) + I·θ̈ = −(τ_R + τ_L)             I  = Jp + Mp·L²
//! (E3) Iδ·ω̇ = D̄/(2R)·(τ_R − τ_L)                              Iδ = Jδ + (Mr + Jr/R²)·D̄²/2
//!      τ_i = k_i·τ_cmd,i − b·ψ̇_i,  ψ̇ = (v ± ω·D̄/2)/R − θ̇  (right +)
//! ```
//!
//! The equations stay true when every inertia, Mp·L, k and b are multiplied by one factor and
//! Jr, Jδ shift to keep the weighed masses' share: the weighed masses alone do not fix the scale
//! (a robot twice as heavy with motors twice as strong moves the same way, and so does one with
//! heavier wheels and stronger motors). One more absolute figure, the [`Anchor`], does.
//!
//! Pure maths on slices of samples; the binary `balanced-identify` reads the files.

pub mod error;
pub mod estimation;
pub mod filter;
pub mod regression;
pub mod report;
pub mod stretches;

pub use error::IdentifyError;
pub use estimation::{
    identify, Anchor, AnchorKind, BaseEstimate, EquationFit, Estimate, Identification, Options,
    Problem, Sample, WeakDirection,
};
pub use filter::{derivative, Butterworth};
pub use regression::{Known, Param};
pub use report::{robot_toml, table};

#[cfg(test)]
mod tests;
