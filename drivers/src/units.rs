//! The one place where drive units (motor turns, turns/s, motor Nm) become wheel units
//! (rad, rad/s, wheel Nm) and back. Nothing else in the system converts.

use thiserror::Error;

use core::f32::consts::TAU;

/// Mounting direction of a motor: the two motors of the robot are mirror images, so one of
/// them turns negative for forward motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Positive motor turns move the wheel forward.
    Forward,
    /// Positive motor turns move the wheel backward.
    Reversed,
}

impl Direction {
    /// +1.0 or −1.0.
    pub const fn sign(self) -> f32 {
        match self {
            Direction::Forward => 1.0,
            Direction::Reversed => -1.0,
        }
    }

    /// From ±1 as written in a config file.
    pub const fn from_sign(s: i8) -> Option<Self> {
        match s {
            1 => Some(Direction::Forward),
            -1 => Some(Direction::Reversed),
            _ => None,
        }
    }
}

/// How the IMU is mounted: the sign of its pitch and of its yaw against the model's (pitch
/// positive leaning forward, yaw counter-clockwise seen from above).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImuMounting {
    /// Forward when the IMU's pitch is the model's.
    pub pitch: Direction,
    /// Forward when the IMU's yaw is the model's.
    pub yaw: Direction,
}

impl ImuMounting {
    /// An IMU whose axes agree with the model's.
    pub const ALIGNED: ImuMounting = ImuMounting {
        pitch: Direction::Forward,
        yaw: Direction::Forward,
    };

    /// A pitch angle or rate as the model counts it.
    pub fn pitch(&self, reported: f32) -> f64 {
        f64::from(self.pitch.sign() * reported)
    }

    /// A yaw angle or rate as the model counts it.
    pub fn yaw(&self, reported: f32) -> f64 {
        f64::from(self.yaw.sign() * reported)
    }
}

/// Rejected wheel drive parameters.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum WheelDriveError {
    /// Gear ratio must be finite and positive.
    #[error("gear ratio must be finite and > 0, got {0}")]
    BadGearRatio(f32),
}

/// Direction and gearing between one motor and its wheel.
///
/// `gear_ratio` is motor turns per wheel turn (1.0 for a hub motor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelDrive {
    direction: Direction,
    gear_ratio: f32,
}

impl WheelDrive {
    /// Checks and builds the conversion.
    pub fn new(direction: Direction, gear_ratio: f32) -> Result<Self, WheelDriveError> {
        if gear_ratio.is_finite() && gear_ratio > 0.0 {
            Ok(WheelDrive {
                direction,
                gear_ratio,
            })
        } else {
            Err(WheelDriveError::BadGearRatio(gear_ratio))
        }
    }

    /// Direction.
    pub const fn direction(&self) -> Direction {
        self.direction
    }

    /// Motor turns per wheel turn.
    pub const fn gear_ratio(&self) -> f32 {
        self.gear_ratio
    }

    /// Motor position (turns) → wheel angle (rad, positive forward).
    pub fn motor_turns_to_wheel_rad(&self, turns: f32) -> f32 {
        self.direction.sign() * turns * TAU / self.gear_ratio
    }

    /// Wheel angle (rad) → motor position (turns).
    pub fn wheel_rad_to_motor_turns(&self, rad: f32) -> f32 {
        self.direction.sign() * rad * self.gear_ratio / TAU
    }

    /// Motor speed (turns/s) → wheel speed (rad/s). Same factor as positions.
    pub fn motor_vel_to_wheel_rad_s(&self, turns_s: f32) -> f32 {
        self.motor_turns_to_wheel_rad(turns_s)
    }

    /// Wheel speed (rad/s) → motor speed (turns/s).
    pub fn wheel_rad_s_to_motor_vel(&self, rad_s: f32) -> f32 {
        self.wheel_rad_to_motor_turns(rad_s)
    }

    /// Wheel torque (Nm, positive drives forward) → motor torque set-point (Nm).
    /// An ideal, lossless gearbox: torque scales inversely to speed.
    pub fn wheel_nm_to_motor_nm(&self, wheel_nm: f32) -> f32 {
        self.direction.sign() * wheel_nm / self.gear_ratio
    }

    /// Motor torque (Nm) → wheel torque (Nm).
    pub fn motor_nm_to_wheel_nm(&self, motor_nm: f32) -> f32 {
        self.direction.sign() * motor_nm * self.gear_ratio
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-5 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn hub_motor_forward() {
        let w = WheelDrive::new(Direction::Forward, 1.0).unwrap();
        assert!(close(
            w.motor_turns_to_wheel_rad(0.5),
            core::f32::consts::PI
        ));
        assert!(close(w.wheel_nm_to_motor_nm(0.3), 0.3));
    }

    #[test]
    fn reversed_geared_motor() {
        let w = WheelDrive::new(Direction::Reversed, 4.0).unwrap();
        // 4 motor turns = one wheel turn, backwards.
        assert!(close(w.motor_turns_to_wheel_rad(4.0), -TAU));
        assert!(close(w.motor_vel_to_wheel_rad_s(-2.0), TAU / 2.0));
        // 1 Nm at the wheel needs 0.25 Nm at the motor, with the sign flipped.
        assert!(close(w.wheel_nm_to_motor_nm(1.0), -0.25));
        for x in [-3.0f32, -0.1, 0.0, 0.7, 12.0] {
            assert!(close(
                w.wheel_rad_to_motor_turns(w.motor_turns_to_wheel_rad(x)),
                x
            ));
            assert!(close(w.motor_nm_to_wheel_nm(w.wheel_nm_to_motor_nm(x)), x));
            assert!(close(
                w.wheel_rad_s_to_motor_vel(w.motor_vel_to_wheel_rad_s(x)),
                x
            ));
        }
    }

    #[test]
    fn an_imu_mounted_the_other_way_reports_negated_angles_and_an_aligned_one_exactly() {
        let flipped = ImuMounting {
            pitch: Direction::Reversed,
            yaw: Direction::Forward,
        };
        assert_eq!(flipped.pitch(0.1), -f64::from(0.1f32));
        assert_eq!(flipped.yaw(0.1), f64::from(0.1f32));
        // Aligned, a reading passes bit for bit (recordings replay unchanged).
        for x in [0.1f32, -3.5, 0.0, -0.0, 1e-30] {
            assert_eq!(
                ImuMounting::ALIGNED.pitch(x).to_bits(),
                f64::from(x).to_bits()
            );
        }
    }

    #[test]
    fn bad_parameters_rejected() {
        assert!(WheelDrive::new(Direction::Forward, 0.0).is_err());
        assert!(WheelDrive::new(Direction::Forward, -1.0).is_err());
        assert!(WheelDrive::new(Direction::Forward, f32::NAN).is_err());
        assert_eq!(Direction::from_sign(-1), Some(Direction::Reversed));
        assert_eq!(Direction::from_sign(0), None);
    }
}
