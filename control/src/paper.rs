//! The paper's §IV controller at 1 kHz on the parameter set of `deploy/config/robot.toml`, as
//! Rust values: the defaults of the offline simulator, the study, the benches and the tests. The
//! literals are those of `deploy/config/paper.toml` and `deploy/config/robot.toml`, so the two
//! give the same f64 values (the `settings` crate's tests hold the shipped files to them).

use crate::config::{
    ControlConfig, Gains, Limits, Surface, Switching, CATCH_UP_LEAN_MAX_RAD, GPI_BANDWIDTH_RAD_S,
    THETA_STAR_FILTER_RAD_S, THETA_STAR_MAX_RAD,
};
use crate::params::RobotParams;

/// The robot parameters of `deploy/config/robot.toml`: Table I of the paper lost its numbers,
/// this set stands in until a real robot is measured.
pub const ROBOT: RobotParams = RobotParams {
    mp: 4.0,
    l: 0.12,
    jp: 0.06,
    jr: 0.002,
    r: 0.065,
    mr: 0.5,
    g: 9.81,
    d_bar: 0.36,
    j_delta: 0.08,
};

/// Control rate, Hz.
pub const RATE_HZ: f64 = 1000.0;

/// The gains of the paper's §IV, with the sign function and the paper's surface.
pub const GAINS: Gains = Gains {
    lambda1: 0.185,
    lambda2: 5.0,
    lambda3: 0.85,
    beta1: 1.0,
    beta2: 1.0,
    k1: 10.0,
    k2: 1.0,
    k3: 10.0,
    k4: 1.0,
    l1: [5.0, 5.0, 5.0],
    l2: [10.0, 5.0, 15.0],
    switching: Switching::Sign,
    boundary_layer: 0.05,
    vc_dot_cutoff_hz: None,
    surface: Surface::Paper,
    theta_star_max_rad: THETA_STAR_MAX_RAD,
    observer: None,
    gpi_bandwidth_rad_s: GPI_BANDWIDTH_RAD_S,
    theta_star_filter_rad_s: THETA_STAR_FILTER_RAD_S,
    catch_up_lean_max_rad: CATCH_UP_LEAN_MAX_RAD,
};

/// The torque and tilt limits of `deploy/config/paper.toml`.
pub const LIMITS: Limits = Limits {
    torque_per_wheel_nm: 10.0,
    tilt_rad: 1.2,
};

/// The whole default configuration (valid: `ControlConfig::from_parts` accepts it, a test says).
pub fn paper_defaults() -> ControlConfig {
    ControlConfig {
        robot: ROBOT,
        rate_hz: RATE_HZ,
        gains: GAINS,
        limits: LIMITS,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_their_own_validation() {
        let cfg = ControlConfig::from_parts(ROBOT, RATE_HZ, GAINS, LIMITS).unwrap();
        assert_eq!(cfg, paper_defaults());
    }
}
