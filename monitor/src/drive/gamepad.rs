//! The gamepad: a Linux evdev device read without blocking. One stick's axis gives the speed,
//! another the yaw rate, scaled to the maxima past a dead zone; nothing moves unless the enable
//! button (the dead-man) is held, and it must be pressed after the program started or after a
//! stop; another button sends the e-stop.
//!
//! The device going away (a read error: ENODEV when unplugged) is [`GamepadError::Lost`]: the
//! program sends a zero and ends. A gamepad that says nothing for [`Mapping::silence`] while
//! the enable button is held counts as gone (a wireless pad out of range can stay "plugged in"
//! for seconds): zero, until the enable button is pressed again.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use evdev::{AbsoluteAxisCode, Device, EventSummary, KeyCode};

use super::{Limits, Twist};

/// Why the gamepad cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum GamepadError {
    #[error("gamepad {path}: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("gamepad {path} ({name}) has no {what}: choose others with --speed-axis, --turn-axis, --enable-button, --estop-button, or another device")]
    Missing {
        path: PathBuf,
        name: String,
        what: String,
    },
    #[error("gamepad {path}: axis {axis:?} has an empty range ({min}..{max})")]
    BadRange {
        path: PathBuf,
        axis: AbsoluteAxisCode,
        min: i32,
        max: i32,
    },
    #[error("no gamepad found among {count} input devices under /dev/input with {wanted} (is it plugged in, and may this user read /dev/input/event*?)")]
    NoneFound { count: usize, wanted: String },
    #[error("gamepad {path} lost: {source}")]
    Lost {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Which controls do what.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mapping {
    pub speed_axis: AbsoluteAxisCode,
    pub turn_axis: AbsoluteAxisCode,
    pub enable: KeyCode,
    pub estop: KeyCode,
    /// Fraction of each half-range around the centre read as zero (at least the axis's `flat`).
    pub dead_zone: f64,
    /// Evdev's sticks read negative up and left; forward and left are positive here, so both
    /// axes are negated unless inverted.
    pub invert_speed: bool,
    pub invert_turn: bool,
    /// No event for this long with the enable button held: stop.
    pub silence: Duration,
}

/// An axis's range from its absinfo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisRange {
    pub min: i32,
    pub max: i32,
    pub flat: i32,
}

impl AxisRange {
    /// `None` when the range is empty (max ≤ min): nothing can be read from it.
    pub fn new(min: i32, max: i32, flat: i32) -> Option<Self> {
        (max > min).then_some(Self { min, max, flat })
    }

    /// `value` in [−1, 1]: 0 at the centre and within the dead zone (the larger of `dead_zone`
    /// and the axis's `flat`, as fractions of the half-range), rising from there to ±1 at the
    /// ends. Values beyond the range clamp.
    pub fn normalise(&self, value: i32, dead_zone: f64) -> f64 {
        let half = (f64::from(self.max) - f64::from(self.min)) / 2.0;
        let centre = (f64::from(self.max) + f64::from(self.min)) / 2.0;
        let x = ((f64::from(value) - centre) / half).clamp(-1.0, 1.0);
        let dz = dead_zone
            .max(f64::from(self.flat.max(0)) / half)
            .clamp(0.0, 0.99);
        if x.abs() <= dz {
            0.0
        } else {
            (x.signum() * (x.abs() - dz) / (1.0 - dz)).clamp(-1.0, 1.0)
        }
    }
}

/// What the gamepad asks for besides its target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PadAction {
    /// The e-stop button pressed.
    EStop,
    /// The enable button released: zero at once.
    EnableReleased,
    /// Nothing from the gamepad for [`Mapping::silence`] with the enable button held.
    Silent,
}

/// The gamepad's state, fed its events on injected time.
#[derive(Debug, Clone)]
pub struct PadState {
    map: Mapping,
    speed: AxisRange,
    turn: AxisRange,
    speed_raw: i32,
    turn_raw: i32,
    /// The enable button is down.
    enable_down: bool,
    /// It was pressed since the start or the last stop: motion allowed while it stays down.
    engaged: bool,
    last_event: Instant,
}

impl PadState {
    /// The state at `now` with the axes at `speed_raw`, `turn_raw` and the enable button down
    /// or not; held at the start, it must be let go and pressed again.
    pub fn new(
        map: Mapping,
        (speed, speed_raw): (AxisRange, i32),
        (turn, turn_raw): (AxisRange, i32),
        enable_down: bool,
        now: Instant,
    ) -> Self {
        Self {
            map,
            speed,
            turn,
            speed_raw,
            turn_raw,
            enable_down,
            engaged: false,
            last_event: now,
        }
    }

    pub fn mapping(&self) -> &Mapping {
        &self.map
    }

    /// True while motion is allowed.
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    pub fn enable_down(&self) -> bool {
        self.enable_down
    }

    /// A key event: `value` 1 pressed, 0 released, 2 auto-repeat.
    pub fn on_key(&mut self, code: KeyCode, value: i32, now: Instant) -> Option<PadAction> {
        self.last_event = now;
        if code == self.map.estop && value == 1 {
            self.engaged = false;
            return Some(PadAction::EStop);
        }
        if code != self.map.enable {
            return None;
        }
        match value {
            1 if !self.enable_down => {
                self.enable_down = true;
                self.engaged = true;
                None
            }
            0 => {
                self.enable_down = false;
                std::mem::take(&mut self.engaged).then_some(PadAction::EnableReleased)
            }
            _ => None,
        }
    }

    /// An absolute axis event.
    pub fn on_abs(&mut self, code: AbsoluteAxisCode, value: i32, now: Instant) {
        self.last_event = now;
        if code == self.map.speed_axis {
            self.speed_raw = value;
        }
        if code == self.map.turn_axis {
            self.turn_raw = value;
        }
    }

    /// Any other event (a SYN_REPORT closes every report): the gamepad is alive.
    pub fn on_other(&mut self, now: Instant) {
        self.last_event = now;
    }

    /// [`PadAction::Silent`] once when the gamepad said nothing for too long while engaged.
    pub fn check_silence(&mut self, now: Instant) -> Option<PadAction> {
        if self.engaged && now.saturating_duration_since(self.last_event) >= self.map.silence {
            self.engaged = false;
            return Some(PadAction::Silent);
        }
        None
    }

    /// The sticks, each in [−1, 1], forward and left positive.
    pub fn sticks(&self) -> (f64, f64) {
        let sign = |invert: bool| if invert { 1.0 } else { -1.0 };
        (
            sign(self.map.invert_speed) * self.speed.normalise(self.speed_raw, self.map.dead_zone),
            sign(self.map.invert_turn) * self.turn.normalise(self.turn_raw, self.map.dead_zone),
        )
    }

    /// The target: the sticks scaled to the maxima while engaged, zero otherwise.
    pub fn target(&self, limits: &Limits) -> Twist {
        if !self.engaged {
            return Twist::ZERO;
        }
        let (s, t) = self.sticks();
        Twist::new(s * limits.max_speed, t * limits.max_yaw_rate).clamped(limits)
    }
}

/// An open gamepad.
pub struct Gamepad {
    device: Device,
    pub path: PathBuf,
    pub name: String,
    pub state: PadState,
}

fn event_number(path: &Path) -> u32 {
    path.file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix("event"))
        .and_then(|n| n.parse().ok())
        .unwrap_or(u32::MAX)
}

impl Gamepad {
    /// Opens `path` for `map`: it must have the enable button and both axes.
    pub fn open(path: &Path, map: Mapping, now: Instant) -> Result<Self, GamepadError> {
        let device = Device::open(path).map_err(|source| GamepadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_device(path.to_path_buf(), device, map, now)
    }

    /// The first device under /dev/input (by event number) with the enable button and both
    /// axes of `map`.
    pub fn find(map: Mapping, now: Instant) -> Result<Self, GamepadError> {
        let mut devices: Vec<(PathBuf, Device)> = evdev::enumerate().collect();
        devices.sort_by_key(|(p, _)| event_number(p));
        let count = devices.len();
        for (path, device) in devices {
            if missing(&device, &map).is_none() {
                return Self::from_device(path, device, map, now);
            }
        }
        Err(GamepadError::NoneFound {
            count,
            wanted: format!(
                "{:?}, {:?}, {:?} and {:?}",
                map.enable, map.estop, map.speed_axis, map.turn_axis
            ),
        })
    }

    fn from_device(
        path: PathBuf,
        device: Device,
        map: Mapping,
        now: Instant,
    ) -> Result<Self, GamepadError> {
        let name = device.name().unwrap_or("unnamed").to_string();
        if let Some(what) = missing(&device, &map) {
            return Err(GamepadError::Missing { path, name, what });
        }
        let open = |source| GamepadError::Open {
            path: path.clone(),
            source,
        };
        let abs = device.get_abs_state().map_err(open)?;
        let keys = device.get_key_state().map_err(open)?;
        let axis = |code: AbsoluteAxisCode| {
            let info = abs[code.0 as usize];
            AxisRange::new(info.minimum, info.maximum, info.flat)
                .map(|r| (r, info.value))
                .ok_or(GamepadError::BadRange {
                    path: path.clone(),
                    axis: code,
                    min: info.minimum,
                    max: info.maximum,
                })
        };
        let state = PadState::new(
            map,
            axis(map.speed_axis)?,
            axis(map.turn_axis)?,
            keys.contains(map.enable),
            now,
        );
        device.set_nonblocking(true).map_err(open)?;
        Ok(Self {
            device,
            path,
            name,
            state,
        })
    }

    /// Takes every waiting event; the actions they ask for, oldest first.
    pub fn poll(&mut self, now: Instant) -> Result<Vec<PadAction>, GamepadError> {
        let mut actions = Vec::new();
        match self.device.fetch_events() {
            Ok(events) => {
                for ev in events {
                    match ev.destructure() {
                        EventSummary::Key(_, code, value) => {
                            actions.extend(self.state.on_key(code, value, now))
                        }
                        EventSummary::AbsoluteAxis(_, code, value) => {
                            self.state.on_abs(code, value, now)
                        }
                        _ => self.state.on_other(now),
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(source) => {
                return Err(GamepadError::Lost {
                    path: self.path.clone(),
                    source,
                })
            }
        }
        actions.extend(self.state.check_silence(now));
        Ok(actions)
    }
}

/// What `device` lacks of `map`, named.
fn missing(device: &Device, map: &Mapping) -> Option<String> {
    let mut lacks = Vec::new();
    if !device
        .supported_keys()
        .is_some_and(|k| k.contains(map.enable))
    {
        lacks.push(format!("button {:?}", map.enable));
    }
    if !device
        .supported_keys()
        .is_some_and(|k| k.contains(map.estop))
    {
        lacks.push(format!("button {:?} (--estop-button)", map.estop));
    }
    for axis in [map.speed_axis, map.turn_axis] {
        if !device
            .supported_absolute_axes()
            .is_some_and(|a| a.contains(axis))
        {
            lacks.push(format!("axis {axis:?}"));
        }
    }
    (!lacks.is_empty()).then(|| lacks.join(", "))
}
