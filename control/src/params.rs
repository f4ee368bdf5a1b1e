//! Physical parameters of the robot (docs/control.md, "Parameters") and their validation.

use serde::{Deserialize, Serialize};

use crate::validation::{positive, Invalid};

/// Parameters of the model (1). Field names follow the paper's symbols.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// Mp: mass of the body, kg.
    pub mp: f64,
    /// L: distance from the wheel axle to the body's centre of gravity, m.
    pub l: f64,
    /// Jp: moment of inertia of the body about its centre of gravity (pitch), kg·m².
    pub jp: f64,
    /// Jr: equivalent rotary inertia of one wheel with gear and rotor, kg·m².
    pub jr: f64,
    /// R: wheel radius, m.
    pub r: f64,
    /// Mr: mass of one wheel, kg.
    pub mr: f64,
    /// g: gravitational acceleration, m/s².
    pub g: f64,
    /// D̄: distance between the two wheels, m.
    pub d_bar: f64,
    /// Jδ: moment of inertia of the body about the vertical axis (yaw), kg·m².
    pub j_delta: f64,
}

impl RobotParams {
    /// Every parameter is a mass, length, inertia or acceleration: finite and strictly positive.
    pub fn validate(&self, section: &str) -> Result<(), Invalid> {
        let fields = [
            ("mp", self.mp),
            ("l", self.l),
            ("jp", self.jp),
            ("jr", self.jr),
            ("r", self.r),
            ("mr", self.mr),
            ("g", self.g),
            ("d_bar", self.d_bar),
            ("j_delta", self.j_delta),
        ];
        for (name, value) in fields {
            positive(section, name, value)?;
        }
        Ok(())
    }
}
