//! `balanced-sim run --stand`: the robot on its commissioning stand. The body is held at a fixed
//! pitch, still; the wheels turn free in the air, driven by their drives' torques through the
//! drivetrain, or by the operator's hand (lines on standard input). A hand is a witness
//! independent of the daemon's configuration: the daemon's direction setting flips its torque
//! and its encoder conversion alike, so only a wheel turned by hand shows a wrong one.

use std::io::BufRead;
use std::sync::mpsc::{self, Receiver};

use control::{Drivetrain, PlantState};
use thiserror::Error;

/// A hand turns a wheel at this rate relative to the body, rad/s (wheel side)…
pub const HAND_RATE_RAD_S: f64 = 3.0;
/// …for this long, s, and then lets it go.
pub const HAND_HOLD_S: f64 = 0.5;

/// A wheel: index 0 right, 1 left, as everywhere in the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Right,
    Left,
}

impl Side {
    pub fn index(self) -> usize {
        match self {
            Side::Right => 0,
            Side::Left => 1,
        }
    }
}

/// Physical forward: the way that turn would drive the robot forward, in the simulator's own
/// wheel frame (the one its `[drives]` directions convert into motor turns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sense {
    Forward,
    Backward,
}

/// `turn <right|left> <forward|backward>`: a hand turns that wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HandTurn {
    pub wheel: Side,
    pub sense: Sense,
}

impl HandTurn {
    /// The wheel's rate relative to the body while the hand holds it, rad/s.
    pub fn rate_rad_s(self) -> f64 {
        match self.sense {
            Sense::Forward => HAND_RATE_RAD_S,
            Sense::Backward => -HAND_RATE_RAD_S,
        }
    }
}

/// A line on standard input that is not a command.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown line {0:?} ignored; expected `turn right|left forward|backward`")]
pub struct UnknownLine(pub String);

/// One line of standard input: a hand turn, nothing (a blank line), or an unknown line. Words
/// are separated by any whitespace and compared without regard to ASCII case.
pub fn parse_line(line: &str) -> Result<Option<HandTurn>, UnknownLine> {
    let words: Vec<String> = line
        .split_whitespace()
        .map(str::to_ascii_lowercase)
        .collect();
    let words: Vec<&str> = words.iter().map(String::as_str).collect();
    let (wheel, sense) = match words.as_slice() {
        [] => return Ok(None),
        ["turn", wheel, sense] => (*wheel, *sense),
        _ => return Err(UnknownLine(line.to_string())),
    };
    let wheel = match wheel {
        "right" => Side::Right,
        "left" => Side::Left,
        _ => return Err(UnknownLine(line.to_string())),
    };
    let sense = match sense {
        "forward" => Sense::Forward,
        "backward" => Sense::Backward,
        _ => return Err(UnknownLine(line.to_string())),
    };
    Ok(Some(HandTurn { wheel, sense }))
}

/// Reads standard input line by line on a thread of its own; the hand turns arrive on the
/// receiver, unknown lines are logged and dropped. At end of input (or a closed stdin) the
/// thread ends: no more turns.
pub fn spawn_stdin_reader() -> std::io::Result<Receiver<HandTurn>> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("stdin".into())
        .spawn(move || {
            for line in std::io::stdin().lock().lines() {
                match line {
                    Ok(line) => match parse_line(&line) {
                        Ok(Some(turn)) => {
                            if tx.send(turn).is_err() {
                                return;
                            }
                        }
                        Ok(None) => {}
                        Err(e) => tracing::warn!("stdin: {e}"),
                    },
                    Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                        tracing::warn!("stdin: a line that is not UTF-8 ignored")
                    }
                    Err(_) => break,
                }
            }
            tracing::info!("stdin closed: no more hand turns");
        })?;
    Ok(rx)
}

/// A wheel in the air: its angle ψ and rate ψ̇ relative to the body (the body is still, so
/// also absolute), rad and rad/s, positive forward.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StandWheel {
    pub angle: f64,
    pub rate: f64,
    /// A hand's rate and how long it still holds the wheel, s.
    hand: Option<(f64, f64)>,
}

impl StandWheel {
    /// Whether a hand holds the wheel.
    pub fn held(&self) -> bool {
        self.hand.is_some()
    }

    /// One step of length `h`. Held: the wheel turns at the hand's rate, whatever the torque.
    /// Free: Jr·ψ̈ = τ(ψ̇) = k·τ_cmd − b·ψ̇, where `accel` = τ(ψ̇)/Jr now and `lambda` = b/Jr;
    /// the linear equation is stepped exactly (stable at any step, friction or none).
    fn step(&mut self, h: f64, accel: f64, lambda: f64) {
        if let Some((rate, left_s)) = self.hand {
            self.rate = rate;
            self.angle += rate * h;
            // Half a step of slack: the hold is a whole number of steps despite rounding.
            self.hand = (left_s - h > 0.5 * h).then_some((rate, left_s - h));
            return;
        }
        if lambda > 0.0 {
            // ψ̇(t) = ψ̇ + (a/λ)·(1 − e^(−λt)); expm1 keeps a small λh accurate.
            let decay = (-lambda * h).exp_m1();
            self.angle += self.rate * h + accel / lambda * (h + decay / lambda);
            self.rate -= accel / lambda * decay;
        } else {
            self.angle += self.rate * h + 0.5 * accel * h * h;
            self.rate += accel * h;
        }
    }
}

/// The stand and its two wheels.
#[derive(Debug, Clone, PartialEq)]
pub struct Stand {
    /// The pitch at which the stand holds the body, rad.
    pub pitch_rad: f64,
    wheels: [StandWheel; 2],
    /// One wheel's inertia with its gear and rotor, kg·m².
    jr: f64,
    drivetrain: Drivetrain,
    /// Time since the start, s.
    t: f64,
}

impl Stand {
    pub fn new(pitch_rad: f64, jr: f64, drivetrain: Drivetrain) -> Self {
        Self {
            pitch_rad,
            wheels: [StandWheel::default(); 2],
            jr,
            drivetrain,
            t: 0.0,
        }
    }

    /// A hand takes the wheel (a turn already under way is replaced).
    pub fn hand_turn(&mut self, turn: HandTurn) {
        let wheel = &mut self.wheels[turn.wheel.index()];
        wheel.hand = Some((turn.rate_rad_s(), HAND_HOLD_S));
    }

    /// One step under the commanded wheel torques (right, left; N·m, positive forward);
    /// returns the torques the drivetrain puts on the wheels at the step's start.
    pub fn step(&mut self, h: f64, commanded_nm: [f64; 2]) -> [f64; 2] {
        let rates = self.wheels.map(|w| w.rate);
        let tau = self.drivetrain.wheel_torques(commanded_nm, rates);
        let lambda = self.drivetrain.viscous_nm_s_per_rad / self.jr;
        for (wheel, tau) in self.wheels.iter_mut().zip(tau) {
            wheel.step(h, tau / self.jr, lambda);
        }
        self.t += h;
        tau
    }

    /// The wheels (right, left).
    pub fn wheels(&self) -> [StandWheel; 2] {
        self.wheels
    }

    /// Time since the start, s.
    pub fn t(&self) -> f64 {
        self.t
    }

    /// The body as the stand holds it: at its pitch, no motion.
    pub fn body(&self) -> PlantState {
        PlantState {
            theta: self.pitch_rad,
            ..PlantState::default()
        }
    }
}

#[cfg(test)]
mod tests;
