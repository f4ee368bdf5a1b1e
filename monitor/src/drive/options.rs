//! `balanced-monitor drive`'s command line.

use std::path::PathBuf;
use std::time::Duration;

use evdev::{AbsoluteAxisCode, KeyCode};

use super::gamepad::Mapping;
use super::keyboard::HoldTimes;
use super::Limits;

/// A number in (0, `max`].
fn positive_up_to(max: f64) -> impl Fn(&str) -> Result<f64, String> + Clone {
    move |s| {
        let x: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
        if x.is_finite() && x > 0.0 && x <= max {
            Ok(x)
        } else {
            Err(format!("{s} is not in (0, {max}]"))
        }
    }
}

fn fraction(s: &str) -> Result<f64, String> {
    let x: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if (0.0..=0.9).contains(&x) {
        Ok(x)
    } else {
        Err(format!("{s} is not in [0, 0.9]"))
    }
}

fn axis(s: &str) -> Result<AbsoluteAxisCode, String> {
    s.parse().map_err(|_| {
        format!("{s:?} is not an evdev absolute axis (ABS_X, ABS_Y, ABS_RX, ABS_RY, …)")
    })
}

fn button(s: &str) -> Result<KeyCode, String> {
    s.parse().map_err(|_| {
        format!("{s:?} is not an evdev key code (BTN_TL, BTN_TR, BTN_SELECT, BTN_MODE, …)")
    })
}

/// Drive the robot: from the keyboard (a terminal), or a gamepad with a dead-man button.
#[derive(clap::Args, Debug, Clone)]
pub struct DriveArgs {
    /// Largest speed commanded, m/s (never above the daemon's reference.max_speed_m_s).
    #[arg(long, default_value_t = 0.3, value_parser = positive_up_to(3.0))]
    pub max_speed: f64,
    /// Largest yaw rate commanded, rad/s (never above reference.max_yaw_rate_rad_s).
    #[arg(long, default_value_t = 0.8, value_parser = positive_up_to(6.0))]
    pub max_yaw_rate: f64,
    /// How fast the commanded speed may change, m/s² (never above commands.accel_limit_m_s2).
    #[arg(long, default_value_t = 0.5, value_parser = positive_up_to(5.0))]
    pub accel: f64,
    /// How fast the commanded yaw rate may change, rad/s² (never above
    /// commands.yaw_accel_limit_rad_s2).
    #[arg(long, default_value_t = 1.0, value_parser = positive_up_to(20.0))]
    pub yaw_accel: f64,
    /// Keyboard: a key counts as held this long after its press without a repeat or release
    /// (longer than the terminal's auto-repeat delay), ms.
    #[arg(long, default_value_t = 700, value_parser = clap::value_parser!(u64).range(100..=3000))]
    pub repeat_delay_ms: u64,
    /// Keyboard: once repeating, a key counts as released after this long without a repeat, ms.
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u64).range(30..=1000))]
    pub repeat_gap_ms: u64,
    /// Drive with a gamepad instead: an evdev DEVICE (/dev/input/eventN), or without one the
    /// first device with the enable button, the e-stop button and both axes.
    #[arg(long, value_name = "DEVICE", num_args = 0..=1)]
    pub gamepad: Option<Option<PathBuf>>,
    /// Gamepad: the axis for the speed (stick forward = forward).
    #[arg(long, default_value = "ABS_Y", value_parser = axis)]
    pub speed_axis: AbsoluteAxisCode,
    /// Gamepad: the axis for the yaw rate (stick left = turn left); ABS_X for the left stick.
    #[arg(long, default_value = "ABS_RX", value_parser = axis)]
    pub turn_axis: AbsoluteAxisCode,
    /// Gamepad: the dead-man button; motion only while it is held.
    #[arg(long, default_value = "BTN_TL", value_parser = button)]
    pub enable_button: KeyCode,
    /// Gamepad: the e-stop button (drives idle: the robot falls unless held or on its stand).
    #[arg(long, default_value = "BTN_SELECT", value_parser = button)]
    pub estop_button: KeyCode,
    /// Gamepad: the dead zone around each stick's centre, a fraction of its half-range (at
    /// least the axis's own `flat`).
    #[arg(long, default_value_t = 0.1, value_parser = fraction)]
    pub dead_zone: f64,
    /// Gamepad: the speed axis reads positive forward.
    #[arg(long)]
    pub invert_speed: bool,
    /// Gamepad: the turn axis reads positive left.
    #[arg(long)]
    pub invert_turn: bool,
    /// Gamepad: with the enable button held and nothing from the gamepad for this long, stop
    /// until the button is pressed again, ms.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(200..=10_000))]
    pub gamepad_silence_ms: u64,
    /// Panics this long after the start (checks the panic path's zero and terminal restore), ms.
    #[arg(long, hide = true)]
    pub panic_after_ms: Option<u64>,
}

impl DriveArgs {
    pub fn limits(&self) -> Limits {
        Limits {
            max_speed: self.max_speed,
            max_yaw_rate: self.max_yaw_rate,
            accel: self.accel,
            yaw_accel: self.yaw_accel,
        }
    }

    pub fn hold_times(&self) -> HoldTimes {
        HoldTimes {
            first: Duration::from_millis(self.repeat_delay_ms),
            gap: Duration::from_millis(self.repeat_gap_ms),
        }
    }

    pub fn mapping(&self) -> Mapping {
        Mapping {
            speed_axis: self.speed_axis,
            turn_axis: self.turn_axis,
            enable: self.enable_button,
            estop: self.estop_button,
            dead_zone: self.dead_zone,
            invert_speed: self.invert_speed,
            invert_turn: self.invert_turn,
            silence: Duration::from_millis(self.gamepad_silence_ms),
        }
    }
}
