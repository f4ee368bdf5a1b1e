//! The controller's typed configuration sections and their validation. Which file they come
//! from and how it is read is the `settings` crate's business: this crate takes typed parts and
//! refuses what it cannot run, naming the key.

use serde::{Deserialize, Serialize};

use crate::params::RobotParams;
use crate::validation::{invalid, positive, Invalid};

/// The switching function that replaces sign(·) in (33) and (39).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switching {
    /// sign(σ), as in the paper.
    Sign,
    /// σ/φ clamped to [−1, 1]: a boundary layer of half-width φ.
    Sat,
    /// tanh(σ/φ).
    Tanh,
}

/// The sliding surface of the pitch–translation channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    /// σ = (ẋ − v_c) + λ3(θ̇ + λ2θ) of (31), as in the paper.
    #[default]
    Paper,
    /// σ = E·tanh((ẋ − v_c)/E) + λ3((θ̇ − θ̇_r) + λ2(θ − θ_r)), θ_r the filtered pitch that holds
    /// the commanded speed against the estimated disturbances (docs/compensated-surface.md).
    Compensated,
}

impl Surface {
    pub fn name(self) -> &'static str {
        match self {
            Surface::Paper => "paper",
            Surface::Compensated => "compensated",
        }
    }
}

/// The disturbance observer of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObserverKind {
    /// The paper's nonlinear disturbance observer (23), gains `l1`, `l2`.
    Ndo,
    /// The GPI observer of docs/compensated-surface.md §3 (D, Ḋ, D̈), gain `gpi_bandwidth_rad_s`.
    Gpi,
}

/// Default bound on |θ*| of the compensated surface, rad (docs/compensated-surface.md §6).
pub const THETA_STAR_MAX_RAD: f64 = 0.25;

/// Default pole of the GPI observer, rad/s (docs/compensated-surface.md §3).
pub const GPI_BANDWIDTH_RAD_S: f64 = 10.0;

/// Default bandwidth of the filter on θ*, rad/s (docs/compensated-surface.md §5).
pub const THETA_STAR_FILTER_RAD_S: f64 = 10.0;

/// Default lean the compensated surface spends on a speed error at most, rad
/// (docs/compensated-surface.md §6).
pub const CATCH_UP_LEAN_MAX_RAD: f64 = 0.08;

/// Smallest GPI pole and θ* filter bandwidth accepted, rad/s: slower than the slowest disturbance
/// worth estimating, and far from where their gains underflow.
pub const BANDWIDTH_MIN_RAD_S: f64 = 0.1;

/// Smallest catch-up lean accepted, rad: below it the speed term would saturate at any speed
/// error and leave the speed uncontrolled.
pub const CATCH_UP_LEAN_MIN_RAD: f64 = 0.01;

/// Largest pole × control period accepted for the GPI observer and the θ* filter: Euler steps
/// put a pole −p at z = 1 − p·h, which below it stands for a continuous pole within 3 % of −p.
pub const BANDWIDTH_PERIOD_MAX: f64 = 0.05;

fn default_theta_star_max() -> f64 {
    THETA_STAR_MAX_RAD
}

fn default_gpi_bandwidth() -> f64 {
    GPI_BANDWIDTH_RAD_S
}

fn default_theta_star_filter() -> f64 {
    THETA_STAR_FILTER_RAD_S
}

fn default_catch_up_lean_max() -> f64 {
    CATCH_UP_LEAN_MAX_RAD
}

/// Gains of the velocity law (17), the observer (23) and the sliding-mode laws (33), (39).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// λ1 of (9) and (17).
    pub lambda1: f64,
    /// λ2 of (30).
    pub lambda2: f64,
    /// λ3 of (31); must exceed λ3_crit = −g11/g21 (docs/control.md, "Gain check").
    pub lambda3: f64,
    /// β1, β2 of (17).
    pub beta1: f64,
    pub beta2: f64,
    /// k1, k2 of (33).
    pub k1: f64,
    pub k2: f64,
    /// k3, k4 of (39).
    pub k3: f64,
    pub k4: f64,
    /// Diagonal of L1 = ∂K1/∂x̄2 in (23).
    pub l1: [f64; 3],
    /// Diagonal of L2 = ∂K2/∂x̄2 in (23).
    pub l2: [f64; 3],
    /// Switching function of the sliding-mode laws.
    pub switching: Switching,
    /// Half-width φ of the boundary layer for `sat` and `tanh` (ignored by `sign`).
    pub boundary_layer: f64,
    /// Cut-off of the first-order low-pass on the backward difference v̇_c, Hz; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vc_dot_cutoff_hz: Option<f64>,
    /// Sliding surface: `paper` (31) or `compensated`; absent = `paper`.
    #[serde(default)]
    pub surface: Surface,
    /// Bound on |θ*| of the compensated surface, rad (ignored by `paper`).
    #[serde(default = "default_theta_star_max")]
    pub theta_star_max_rad: f64,
    /// Disturbance observer; absent = `ndo` with the paper's surface, `gpi` with the
    /// compensated one ([`Gains::observer_kind`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observer: Option<ObserverKind>,
    /// Pole p of the GPI observer, rad/s (ignored by `ndo`).
    #[serde(default = "default_gpi_bandwidth")]
    pub gpi_bandwidth_rad_s: f64,
    /// Bandwidth ω_f of the filter the compensated surface passes θ* through, rad/s (ignored by
    /// `paper`).
    #[serde(default = "default_theta_star_filter")]
    pub theta_star_filter_rad_s: f64,
    /// Lean the compensated surface spends on a speed error at most, rad: the speed error in σ
    /// saturates smoothly at λ2λ3 times this (ignored by `paper`).
    #[serde(default = "default_catch_up_lean_max")]
    pub catch_up_lean_max_rad: f64,
}

impl Gains {
    /// The observer the controller runs: `observer`, or the surface's default.
    pub fn observer_kind(&self) -> ObserverKind {
        self.observer.unwrap_or(match self.surface {
            Surface::Paper => ObserverKind::Ndo,
            Surface::Compensated => ObserverKind::Gpi,
        })
    }

    pub fn validate(&self, section: &str) -> Result<(), Invalid> {
        let scalars = [
            ("lambda1", self.lambda1),
            ("lambda2", self.lambda2),
            ("lambda3", self.lambda3),
            ("beta1", self.beta1),
            ("beta2", self.beta2),
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
            ("k4", self.k4),
            ("boundary_layer", self.boundary_layer),
            ("theta_star_max_rad", self.theta_star_max_rad),
            ("gpi_bandwidth_rad_s", self.gpi_bandwidth_rad_s),
            ("theta_star_filter_rad_s", self.theta_star_filter_rad_s),
            ("catch_up_lean_max_rad", self.catch_up_lean_max_rad),
        ];
        for (name, value) in scalars {
            positive(section, name, value)?;
        }
        for (name, diag) in [("l1", self.l1), ("l2", self.l2)] {
            for (i, value) in diag.iter().enumerate() {
                positive(section, &format!("{name}[{i}]"), *value)?;
            }
        }
        if let Some(fc) = self.vc_dot_cutoff_hz {
            positive(section, "vc_dot_cutoff_hz", fc)?;
        }
        // Floors of the compensated surface's keys, whatever the surface
        // (docs/compensated-surface.md §3, §5, §6).
        for (name, value, floor) in [
            (
                "gpi_bandwidth_rad_s",
                self.gpi_bandwidth_rad_s,
                BANDWIDTH_MIN_RAD_S,
            ),
            (
                "theta_star_filter_rad_s",
                self.theta_star_filter_rad_s,
                BANDWIDTH_MIN_RAD_S,
            ),
            (
                "catch_up_lean_max_rad",
                self.catch_up_lean_max_rad,
                CATCH_UP_LEAN_MIN_RAD,
            ),
        ] {
            if value < floor {
                return Err(invalid(
                    section,
                    name,
                    format!("must be at least {floor} (got {value})"),
                ));
            }
        }
        Ok(())
    }
}

/// Safety and actuator limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Largest torque either wheel may be commanded, N·m (at the wheel).
    pub torque_per_wheel_nm: f64,
    /// |θ| beyond which the robot has fallen, rad.
    pub tilt_rad: f64,
}

impl Limits {
    pub fn validate(&self, section: &str) -> Result<(), Invalid> {
        positive(section, "torque_per_wheel_nm", self.torque_per_wheel_nm)?;
        positive(section, "tilt_rad", self.tilt_rad)?;
        if self.tilt_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(invalid(
                section,
                "tilt_rad",
                format!("must be below π/2 (got {})", self.tilt_rad),
            ));
        }
        Ok(())
    }
}

/// A loaded, validated controller configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    pub robot: RobotParams,
    pub rate_hz: f64,
    pub gains: Gains,
    pub limits: Limits,
}

impl ControlConfig {
    /// The control period h = 1/rate, s.
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Validates typed parts, each under the name of its section in a configuration file
    /// (`robot`, `rate_hz`, `controller`, `limits`), and the one rule that spans two of them.
    pub fn from_parts(
        robot: RobotParams,
        rate_hz: f64,
        gains: Gains,
        limits: Limits,
    ) -> Result<Self, Invalid> {
        robot.validate("robot")?;
        positive("", "rate_hz", rate_hz)?;
        gains.validate("controller")?;
        limits.validate("limits")?;
        // A lean the controller aims for must stay inside what counts as upright.
        if gains.theta_star_max_rad >= limits.tilt_rad {
            return Err(invalid(
                "controller",
                "theta_star_max_rad",
                format!(
                    "must be below limits.tilt_rad = {} (got {})",
                    limits.tilt_rad, gains.theta_star_max_rad
                ),
            ));
        }
        // The compensated surface leans up to θ*_max + θ_c (docs/compensated-surface.md §6).
        let lean = gains.theta_star_max_rad + gains.catch_up_lean_max_rad;
        if lean >= limits.tilt_rad {
            return Err(invalid(
                "controller",
                "catch_up_lean_max_rad",
                format!(
                    "plus theta_star_max_rad = {} must be below limits.tilt_rad = {} (got {})",
                    gains.theta_star_max_rad, limits.tilt_rad, gains.catch_up_lean_max_rad
                ),
            ));
        }
        // Euler steps of the GPI observer and of the θ* filter at one period
        // (docs/compensated-surface.md §3, §5): checked where they run, so that a slow paper
        // configuration is not refused for keys it does not use. A surface switched on later
        // goes through this function again (the simulator's --surface, the study).
        for (name, value, used) in [
            (
                "gpi_bandwidth_rad_s",
                gains.gpi_bandwidth_rad_s,
                gains.observer_kind() == ObserverKind::Gpi,
            ),
            (
                "theta_star_filter_rad_s",
                gains.theta_star_filter_rad_s,
                gains.surface == Surface::Compensated,
            ),
        ] {
            if used && value / rate_hz > BANDWIDTH_PERIOD_MAX {
                return Err(invalid(
                    "controller",
                    name,
                    format!(
                        "must be at most {} × rate_hz = {} rad/s at {} Hz (got {})",
                        BANDWIDTH_PERIOD_MAX,
                        BANDWIDTH_PERIOD_MAX * rate_hz,
                        rate_hz,
                        value
                    ),
                ));
            }
        }
        Ok(Self {
            robot,
            rate_hz,
            gains,
            limits,
        })
    }
}
