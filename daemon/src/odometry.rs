//! Odometry: pose (X, Y, δ) and velocities (v, ω) from the wheel encoders and the IMU.
//!
//! Encoders measure each wheel *relative to the body* (docs/control.md, "Parameters"), so a wheel's ground travel is
//! R·(Δφ + Δθ). Heading integrates the IMU yaw rate (a gyro does not slip with the wheels); v and
//! ω come from the wheels: v = R((φ̇_r + φ̇_l)/2 + θ̇), ω = R(φ̇_r − φ̇_l)/D̄ (misprint 3 corrected:
//! the paper divides by 2, not by D̄).

use control::Pose;

/// One encoder reading in wheel units (converted from the drive's at the codec boundary).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WheelReading {
    /// Wheel angle relative to the body, rad, positive forward.
    pub angle_rad: f64,
    /// Its rate, rad/s.
    pub rate_rad_s: f64,
}

/// Pose and velocities.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Kinematics {
    pub pose: Pose,
    pub v: f64,
    pub omega: f64,
}

/// Dead reckoning state.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    r: f64,
    d_bar: f64,
    pose: Pose,
    /// Right angle, left angle and pitch at the previous update.
    last: Option<(f64, f64, f64)>,
}

impl Odometry {
    pub fn new(wheel_radius: f64, wheel_distance: f64) -> Self {
        Self {
            r: wheel_radius,
            d_bar: wheel_distance,
            pose: Pose::default(),
            last: None,
        }
    }

    /// Restarts at `pose`; the next update only sets the reference angles.
    pub fn reset(&mut self, pose: Pose) {
        self.pose = pose;
        self.last = None;
    }

    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Advances by one period `h` with the latest readings.
    pub fn update(
        &mut self,
        right: WheelReading,
        left: WheelReading,
        theta: f64,
        theta_dot: f64,
        yaw_rate: f64,
        h: f64,
    ) -> Kinematics {
        if let Some((r0, l0, th0)) = self.last {
            let d_theta = theta - th0;
            let ds = self.r * (0.5 * ((right.angle_rad - r0) + (left.angle_rad - l0)) + d_theta);
            let d_delta = yaw_rate * h;
            let mid = self.pose.delta + 0.5 * d_delta;
            self.pose.x += ds * mid.cos();
            self.pose.y += ds * mid.sin();
            self.pose.delta += d_delta;
        }
        self.last = Some((right.angle_rad, left.angle_rad, theta));
        Kinematics {
            pose: self.pose,
            v: self.r * (0.5 * (right.rate_rad_s + left.rate_rad_s) + theta_dot),
            omega: self.r * (right.rate_rad_s - left.rate_rad_s) / self.d_bar,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: f64 = 0.065;
    const D: f64 = 0.36;

    /// Encoder readings of a robot moving at (v, ω) along its path while the body pitches
    /// θ(t) = 0.1 sin 3t: each wheel turns (s ± δD̄/2)/R relative to the ground, minus θ.
    fn readings(t: f64, v: f64, omega: f64) -> (WheelReading, WheelReading, f64, f64) {
        let theta = 0.1 * (3.0 * t).sin();
        let theta_dot = 0.3 * (3.0 * t).cos();
        let s = v * t;
        let delta = omega * t;
        let right = WheelReading {
            angle_rad: (s + delta * D / 2.0) / R - theta,
            rate_rad_s: (v + omega * D / 2.0) / R - theta_dot,
        };
        let left = WheelReading {
            angle_rad: (s - delta * D / 2.0) / R - theta,
            rate_rad_s: (v - omega * D / 2.0) / R - theta_dot,
        };
        (right, left, theta, theta_dot)
    }

    #[test]
    fn a_pitching_robot_on_a_circle_is_tracked() {
        let (v, omega, h) = (0.3, 0.2, 1e-3);
        let mut odo = Odometry::new(R, D);
        let mut k = Kinematics::default();
        for i in 0..=20_000 {
            let t = i as f64 * h;
            let (right, left, theta, theta_dot) = readings(t, v, omega);
            k = odo.update(right, left, theta, theta_dot, omega, h);
            assert!(
                (k.v - v).abs() < 1e-9,
                "v = {} at t = {t}: pitching must not show as speed",
                k.v
            );
            assert!((k.omega - omega).abs() < 1e-9, "ω = {}", k.omega);
        }
        // After 20 s on a circle of radius v/ω = 1.5 m from the origin heading +x.
        let (rad, delta) = (v / omega, omega * 20.0);
        let (x, y) = (rad * delta.sin(), rad * (1.0 - delta.cos()));
        assert!(
            (k.pose.x - x).abs() < 1e-6 && (k.pose.y - y).abs() < 1e-6,
            "{:?} vs ({x}, {y})",
            k.pose
        );
        assert!((k.pose.delta - delta).abs() < 1e-9);
    }

    #[test]
    fn pitching_in_place_does_not_move_the_robot() {
        let mut odo = Odometry::new(R, D);
        let mut k = Kinematics::default();
        for i in 0..5000 {
            let (right, left, theta, theta_dot) = readings(i as f64 * 1e-3, 0.0, 0.0);
            k = odo.update(right, left, theta, theta_dot, 0.0, 1e-3);
        }
        assert!(k.pose.x.abs() < 1e-12 && k.pose.y.abs() < 1e-12 && k.v.abs() < 1e-12);
    }

    #[test]
    fn reset_restarts_at_the_given_pose() {
        let mut odo = Odometry::new(R, D);
        let (right, left, theta, theta_dot) = readings(1.0, 0.2, 0.0);
        odo.update(right, left, theta, theta_dot, 0.0, 1e-3);
        odo.reset(Pose {
            x: 1.0,
            y: 2.0,
            delta: 0.5,
        });
        // The first update after a reset takes the angles as the new zero: no jump.
        let k = odo.update(right, left, theta, theta_dot, 0.0, 1e-3);
        assert_eq!(
            k.pose,
            Pose {
                x: 1.0,
                y: 2.0,
                delta: 0.5
            }
        );
    }
}
