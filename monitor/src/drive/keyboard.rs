//! The keyboard: which key means what, and when a key counts as held.
//!
//! A terminal sends a key's press and then, while it is held, its auto-repeat; no release,
//! unless it speaks the kitty keyboard protocol (crossterm's keyboard enhancement, asked for
//! when the terminal supports it). So a key counts as held from its press until its release,
//! or until its repeats stop coming: [`HoldTimes::first`] after the press (longer than the
//! auto-repeat delay, before the first repeat), [`HoldTimes::gap`] after a repeat (a few repeat
//! intervals). The timeout also guards the kitty protocol against a lost release.

use std::time::{Duration, Instant};

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use super::{Limits, Twist};

/// A driving key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Forward,
    Back,
    Left,
    Right,
}

impl Key {
    const ALL: [Key; 4] = [Key::Forward, Key::Back, Key::Left, Key::Right];

    fn index(self) -> usize {
        self as usize
    }
}

/// What a key event asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// A driving key pressed or repeating.
    Hold(Key),
    /// A driving key released (kitty protocol only).
    Release(Key),
    /// Space: zero velocity at once.
    Stop,
    /// Esc: the daemon's e-stop (drives idle: the robot falls unless held or on its stand).
    EStop,
    /// `q` or Ctrl-C.
    Quit,
    /// `+` / `-`: the speed scale up or down a step.
    Faster,
    Slower,
}

/// The action of a key event, if it has one. Releases of other keys, and everything pressed
/// with Ctrl or Alt but Ctrl-C, have none.
pub fn action_of(ev: &KeyEvent) -> Option<Action> {
    let ctrl = ev.modifiers.contains(KeyModifiers::CONTROL);
    let held = match ev.code {
        KeyCode::Up => Some(Key::Forward),
        KeyCode::Down => Some(Key::Back),
        KeyCode::Left => Some(Key::Left),
        KeyCode::Right => Some(Key::Right),
        KeyCode::Char(c) if !ctrl && !ev.modifiers.contains(KeyModifiers::ALT) => {
            match c.to_ascii_lowercase() {
                'w' => Some(Key::Forward),
                's' => Some(Key::Back),
                'a' => Some(Key::Left),
                'd' => Some(Key::Right),
                _ => None,
            }
        }
        _ => None,
    };
    if let Some(key) = held {
        return Some(match ev.kind {
            KeyEventKind::Release => Action::Release(key),
            KeyEventKind::Press | KeyEventKind::Repeat => Action::Hold(key),
        });
    }
    if ev.kind == KeyEventKind::Release {
        return None;
    }
    match ev.code {
        KeyCode::Char('c') | KeyCode::Char('C') if ctrl => Some(Action::Quit),
        _ if ctrl || ev.modifiers.contains(KeyModifiers::ALT) => None,
        KeyCode::Char(' ') => Some(Action::Stop),
        KeyCode::Esc => Some(Action::EStop),
        KeyCode::Char('q') | KeyCode::Char('Q') => Some(Action::Quit),
        KeyCode::Char('+') | KeyCode::Char('=') => Some(Action::Faster),
        KeyCode::Char('-') | KeyCode::Char('_') => Some(Action::Slower),
        _ => None,
    }
}

/// How long a key counts as held without a release.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HoldTimes {
    /// After its press, until the first repeat: longer than the auto-repeat delay (X11's
    /// default 660 ms, desktops' 250–600 ms).
    pub first: Duration,
    /// After a repeat: a few repeat intervals (25–33 Hz, 30–40 ms, by default).
    pub gap: Duration,
}

impl Default for HoldTimes {
    fn default() -> Self {
        Self {
            first: Duration::from_millis(700),
            gap: Duration::from_millis(150),
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Held {
    last: Option<Instant>,
    repeats: u32,
}

/// The speed scale's steps, in tenths of the maxima.
const SCALE_STEPS: std::ops::RangeInclusive<u8> = 1..=10;

/// The driving keys held now, and the speed scale.
#[derive(Debug, Clone)]
pub struct KeyHold {
    times: HoldTimes,
    keys: [Held; 4],
    tenths: u8,
}

impl KeyHold {
    pub fn new(times: HoldTimes) -> Self {
        Self {
            times,
            keys: [Held::default(); 4],
            tenths: *SCALE_STEPS.end(),
        }
    }

    pub fn times(&self) -> HoldTimes {
        self.times
    }

    /// A press or a repeat of `key` at `now`.
    pub fn hold(&mut self, key: Key, now: Instant) {
        self.expire(now);
        let k = &mut self.keys[key.index()];
        match k.last {
            Some(_) => k.repeats = k.repeats.saturating_add(1),
            None => k.repeats = 0,
        }
        k.last = Some(now);
    }

    pub fn release(&mut self, key: Key) {
        self.keys[key.index()] = Held::default();
    }

    /// Everything let go: the stop key, the terminal's focus lost.
    pub fn release_all(&mut self) {
        self.keys = [Held::default(); 4];
    }

    /// Lets go of the keys whose repeats stopped.
    pub fn expire(&mut self, now: Instant) {
        let times = self.times;
        for k in &mut self.keys {
            if let Some(last) = k.last {
                let timeout = if k.repeats == 0 {
                    times.first
                } else {
                    times.gap
                };
                if now.saturating_duration_since(last) >= timeout {
                    *k = Held::default();
                }
            }
        }
    }

    pub fn is_held(&self, key: Key) -> bool {
        self.keys[key.index()].last.is_some()
    }

    /// The keys held, for display.
    pub fn held(&self) -> Vec<Key> {
        Key::ALL.into_iter().filter(|k| self.is_held(*k)).collect()
    }

    /// The speed scale, 0.1 to 1.
    pub fn scale(&self) -> f64 {
        f64::from(self.tenths) / 10.0
    }

    pub fn faster(&mut self) {
        self.tenths = (self.tenths + 1).min(*SCALE_STEPS.end());
    }

    pub fn slower(&mut self) {
        self.tenths = self.tenths.saturating_sub(1).max(*SCALE_STEPS.start());
    }

    /// The target at `now`: ± the maxima (scaled) for the keys held, opposite keys cancelling.
    pub fn target(&mut self, now: Instant, limits: &Limits) -> Twist {
        self.expire(now);
        let axis =
            |plus: Key, minus: Key| f64::from(self.is_held(plus) as i8 - self.is_held(minus) as i8);
        let s = self.scale();
        Twist {
            v: axis(Key::Forward, Key::Back) * limits.max_speed * s,
            omega: axis(Key::Left, Key::Right) * limits.max_yaw_rate * s,
        }
    }
}
