//! The drive loop: input → target → ramped command stream, the daemon's state on screen, and
//! a zero velocity on every way out.

use std::io::{self, IsTerminal, Write};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use crossterm::event::{self, Event};
use ipc_types::CommandKind;

use super::bounds::DaemonBounds;
use super::client::{Answer, CommandStream};
use super::gamepad::{Gamepad, PadAction};
use super::keyboard::{action_of, Action, Key, KeyHold};
use super::options::DriveArgs;
use super::sender::{Sender, SEND_PERIOD};
use super::terminal::{self, Terminal};
use super::ui::{self, View};
use super::{Limits, Twist};
use crate::command;
use crate::live::Monitor;

/// How long the way out waits for the daemon's answer to the closing zero.
const ZERO_ANSWER_TIMEOUT: Duration = Duration::from_millis(300);
const DRAW_PERIOD: Duration = Duration::from_millis(100);
const STATUS_LINE_PERIOD: Duration = Duration::from_secs(1);
/// The longest the loop sleeps: how late a key or a gamepad event can be seen.
const POLL_KEYS: Duration = Duration::from_millis(10);
const POLL_GAMEPAD: Duration = Duration::from_millis(5);

const KEY_HELP: &str = "W/↑ forward  S/↓ back  A/← left  D/→ right  +/- speed  \
                        space STOP  Esc E-STOP (drives idle: the robot falls)  q quit";

enum Input {
    Keys(KeyHold),
    // One of them, for the whole run: boxed only to keep the sizes alike.
    Pad(Box<Gamepad>),
}

/// Why the loop ended.
enum End {
    Quit(&'static str),
    Signal(&'static str),
    Failed(anyhow::Error),
}

fn say(text: &str) {
    // Never panic on a closed stderr (a hung-up terminal).
    let _ = writeln!(io::stderr(), "balanced-monitor drive: {text}");
}

fn signal_name(sig: usize) -> &'static str {
    match sig as i32 {
        signal_hook::consts::SIGINT => "SIGINT",
        signal_hook::consts::SIGTERM => "SIGTERM",
        signal_hook::consts::SIGHUP => "SIGHUP (the terminal hung up)",
        _ => "a signal",
    }
}

/// The panic path: a zero velocity through a client of its own, then the terminal back, then
/// the panic's message.
fn install_panic_hook(prefix: &str) {
    let prefix = prefix.to_string();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let zero = command::request(CommandKind::SetVelocity, 0.0, 0.0);
        let sent = command::send(&prefix, zero, ZERO_ANSWER_TIMEOUT);
        terminal::restore();
        match sent {
            Ok(a) => say(&format!(
                "panicked: zero velocity sent ({})",
                if a.accepted == 1 {
                    "accepted"
                } else {
                    "rejected"
                }
            )),
            Err(e) => say(&format!("panicked: zero velocity not confirmed: {e}")),
        }
        previous(info);
    }));
}

/// `balanced-monitor drive`: exit 0 after q, Ctrl-C or a signal, 1 on an error (the daemon,
/// the terminal, the gamepad), 2 when keyboard driving has no terminal.
pub fn run(prefix: &str, args: &DriveArgs) -> Result<ExitCode> {
    let (stdin_tty, stdout_tty) = (io::stdin().is_terminal(), io::stdout().is_terminal());
    if args.gamepad.is_none() && !(stdin_tty && stdout_tty) {
        let which = if stdin_tty {
            "standard output"
        } else {
            "standard input"
        };
        say(&format!(
            "{which} is not a terminal: keyboard driving needs one (run it in a terminal, \
             `ssh -t` for a remote one), or drive with --gamepad; nothing was sent"
        ));
        return Ok(ExitCode::from(2));
    }
    let input = match &args.gamepad {
        None => Input::Keys(KeyHold::new(args.hold_times())),
        Some(device) => {
            let now = Instant::now();
            let pad = match device {
                Some(path) => Gamepad::open(path, args.mapping(), now)?,
                None => Gamepad::find(args.mapping(), now)?,
            };
            say(&format!(
                "gamepad {} ({}): hold {:?} to drive, {:?} e-stops",
                pad.path.display(),
                pad.name,
                args.enable_button,
                args.estop_button
            ));
            Input::Pad(Box::new(pad))
        }
    };
    let monitor = Monitor::attach(prefix)?;
    let bounds = match DaemonBounds::fetch(prefix, Duration::from_millis(500)) {
        Ok(b) => b.unwrap_or_default(),
        Err(e) => {
            say(&format!(
                "the daemon's bounds are unknown ({e}): the flags' limits apply"
            ));
            DaemonBounds::default()
        }
    };
    let limits = args.limits().within(&bounds);
    let stream = CommandStream::open(prefix)?;
    let signal = Arc::new(AtomicUsize::new(0));
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register_usize(sig, Arc::clone(&signal), sig as usize)
            .context("installing signal handlers")?;
    }
    install_panic_hook(prefix);
    let terminal = if stdin_tty && stdout_tty {
        Some(Terminal::enter().context("setting up the terminal")?)
    } else {
        None
    };
    let mut drive = Drive {
        prefix,
        panic_at: args
            .panic_after_ms
            .map(|ms| Instant::now() + Duration::from_millis(ms)),
        input,
        monitor,
        bounds,
        limits,
        sender: Sender::new(limits, SEND_PERIOD),
        stream,
        enhanced: terminal.as_ref().is_some_and(|t| t.enhanced),
        tty: terminal.is_some(),
        message: None,
    };
    if drive.tty {
        drive.message = Some("ready".into());
    } else {
        say(&format!(
            "ready: {} m/s, {} rad/s at most, a status line a second on standard output",
            limits.max_speed, limits.max_yaw_rate
        ));
    }
    let end = drive.run(&signal);

    // Every way out: zero first (again if the daemon was too busy to take it), then the
    // terminal.
    let mut answers = Vec::new();
    for _ in 0..3 {
        drive
            .stream
            .send(CommandKind::SetVelocity, Twist::ZERO, Instant::now());
        answers = drive.stream.settle(ZERO_ANSWER_TIMEOUT);
        if !answers.iter().any(busy_zero) {
            break;
        }
    }
    drop(terminal);
    let zero = closing_zero(&answers);
    match end {
        End::Quit(why) | End::Signal(why) => {
            say(&format!("{why}: {zero}"));
            Ok(ExitCode::SUCCESS)
        }
        End::Failed(e) => {
            say(&format!("{e:#}: {zero}"));
            Ok(ExitCode::from(1))
        }
    }
}

/// A zero the daemon could not take now (its loop's input channel full).
fn busy_zero(a: &Answer) -> bool {
    a.kind == CommandKind::SetVelocity
        && a.asked.is_zero()
        && !a.accepted
        && a.reason.contains("busy")
}

fn closing_zero(answers: &[Answer]) -> String {
    match answers
        .iter()
        .rev()
        .find(|a| a.kind == CommandKind::SetVelocity && a.asked.is_zero())
    {
        Some(a) if a.accepted => "zero velocity sent and accepted".into(),
        Some(a) => format!("zero velocity sent, rejected: {}", a.reason),
        None => "zero velocity sent, no answer from the daemon".into(),
    }
}

struct Drive<'a> {
    prefix: &'a str,
    panic_at: Option<Instant>,
    input: Input,
    monitor: Monitor,
    bounds: DaemonBounds,
    limits: Limits,
    sender: Sender,
    stream: CommandStream,
    enhanced: bool,
    /// The screen is drawn (otherwise a status line a second, and messages on stderr).
    tty: bool,
    message: Option<String>,
}

impl Drive<'_> {
    /// Shows `text` on the screen, or says it without one.
    fn note(&mut self, text: String) {
        if !self.tty {
            say(&text);
        }
        self.message = Some(text);
    }

    fn run(&mut self, signal: &AtomicUsize) -> End {
        let tty = self.tty;
        let mut out = io::stdout();
        let mut last_draw: Option<Instant> = None;
        let mut last_refresh = Instant::now();
        let mut last_retry = Instant::now();
        loop {
            let now = Instant::now();
            let sig = signal.load(Ordering::Relaxed);
            if sig != 0 {
                return End::Signal(signal_name(sig));
            }
            if self.panic_at.is_some_and(|t| now >= t) {
                panic!("--panic-after-ms: the panic path, on request");
            }
            if tty {
                // A hung-up terminal is no terminal any more (its ioctls fail): the link
                // dropped, whether or not SIGHUP came.
                if !io::stdin().is_terminal() {
                    return End::Failed(anyhow::anyhow!("the terminal hung up"));
                }
                match self.keys(now) {
                    Ok(Some(end)) => return end,
                    Ok(None) => {}
                    Err(e) => return End::Failed(anyhow::Error::new(e).context("the terminal")),
                }
            }
            if let Err(e) = self.gamepad(now) {
                return End::Failed(e.into());
            }
            let target = match &mut self.input {
                Input::Keys(keys) => keys.target(now, &self.limits),
                Input::Pad(pad) => pad.state.target(&self.limits),
            };
            if let Some(cmd) = self.sender.tick(now, target) {
                self.stream.send(CommandKind::SetVelocity, cmd, now);
            }
            let refused_before = self.stream.last_refusal.as_ref().map(|r| r.reason.clone());
            let answers = self.stream.poll(now);
            if !tty {
                if let Some(r) = &self.stream.last_refusal {
                    if refused_before.as_ref() != Some(&r.reason) {
                        say(&format!("refused: {} {}", r.kind.name(), r.reason));
                    }
                }
            }
            for answer in answers {
                // Refused motion (not running, the lease's ramp): the ramp starts again from
                // rest once the daemon takes commands.
                if !answer.accepted && !answer.asked.is_zero() {
                    self.sender.cut();
                }
                if busy_zero(&answer) {
                    self.sender.zero_again();
                }
            }
            if now.saturating_duration_since(last_refresh) >= SEND_PERIOD {
                last_refresh = now;
                if let Err(e) = self.monitor.refresh() {
                    return End::Failed(e.into());
                }
            }
            if now.saturating_duration_since(last_retry) >= Duration::from_secs(1) {
                last_retry = now;
                self.monitor.cleanup_dead_nodes();
                let _ = self.monitor.retry_missing();
            }
            let period = if tty { DRAW_PERIOD } else { STATUS_LINE_PERIOD };
            if last_draw.is_none_or(|t| now.saturating_duration_since(t) >= period) {
                last_draw = Some(now);
                let view = self.view(now, target);
                let drawn = if tty {
                    ui::draw(&mut out, &ui::lines(&view))
                } else {
                    writeln!(out, "{}", ui::status_line(&view))
                };
                if let Err(e) = drawn {
                    return End::Failed(anyhow::Error::new(e).context("drawing"));
                }
            }
            let wait = match self.input {
                Input::Keys(_) => POLL_KEYS,
                Input::Pad(_) => POLL_GAMEPAD,
            };
            // Until the next command while streaming; never zero: crossterm reads the terminal
            // only in a poll that may wait.
            let wait = match self.sender.next_due() {
                Some(t) if self.sender.is_streaming() => wait.min(t.saturating_duration_since(now)),
                _ => wait,
            }
            .max(Duration::from_millis(1));
            if tty {
                // Wakes as soon as a key arrives.
                if let Err(e) = event::poll(wait) {
                    return End::Failed(anyhow::Error::new(e).context("the terminal"));
                }
            } else {
                std::thread::sleep(wait);
            }
        }
    }

    /// Takes every waiting terminal event.
    fn keys(&mut self, now: Instant) -> io::Result<Option<End>> {
        // A bounded batch, so that the loop goes on sending under a flood of keys.
        for _ in 0..64 {
            if !event::poll(Duration::ZERO)? {
                break;
            }
            let action = match event::read()? {
                Event::Key(k) => action_of(&k),
                Event::FocusLost => {
                    if let Input::Keys(keys) = &mut self.input {
                        keys.release_all();
                    }
                    None
                }
                _ => None,
            };
            let Some(action) = action else { continue };
            match (action, &mut self.input) {
                (Action::Quit, _) => return Ok(Some(End::Quit("quit"))),
                (Action::Stop, input) => {
                    if let Input::Keys(keys) = input {
                        keys.release_all();
                    }
                    let zero = self.sender.stop_now(now);
                    self.stream.send(CommandKind::SetVelocity, zero, now);
                    self.note("stop: zero velocity sent".into());
                }
                (Action::EStop, input) => {
                    if let Input::Keys(keys) = input {
                        keys.release_all();
                    }
                    self.estop(now);
                }
                (Action::Hold(key), Input::Keys(keys)) => keys.hold(key, now),
                (Action::Release(key), Input::Keys(keys)) => keys.release(key),
                (Action::Faster, Input::Keys(keys)) => keys.faster(),
                (Action::Slower, Input::Keys(keys)) => keys.slower(),
                _ => {}
            }
        }
        Ok(None)
    }

    fn estop(&mut self, now: Instant) {
        self.sender.stop_now(now);
        self.stream.send(CommandKind::EStop, Twist::ZERO, now);
        self.note("E-STOP sent: the drives idle; arm again to balance".into());
    }

    fn gamepad(&mut self, now: Instant) -> Result<(), super::gamepad::GamepadError> {
        let Input::Pad(pad) = &mut self.input else {
            return Ok(());
        };
        let silence = pad.state.mapping().silence;
        for action in pad.poll(now)? {
            match action {
                PadAction::EStop => self.estop(now),
                PadAction::EnableReleased => {
                    self.sender.cut();
                    self.note("enable released: zero".into());
                }
                PadAction::Silent => {
                    self.sender.cut();
                    self.note(format!(
                        "the gamepad said nothing for {} ms with enable held: zero; \
                         press enable again to drive",
                        silence.as_millis()
                    ));
                }
            }
        }
        Ok(())
    }

    fn view(&mut self, now: Instant, target: Twist) -> View<'_> {
        let input = match &self.input {
            Input::Keys(keys) => {
                let held: Vec<&str> = keys
                    .held()
                    .iter()
                    .map(|k| match k {
                        Key::Forward => "forward",
                        Key::Back => "back",
                        Key::Left => "left",
                        Key::Right => "right",
                    })
                    .collect();
                let t = keys.times();
                format!(
                    "keys [{}]  speed {:.0} %  {}",
                    held.join(" "),
                    keys.scale() * 100.0,
                    if self.enhanced {
                        "(key releases reported)".to_string()
                    } else {
                        format!(
                            "(no key releases from this terminal: held {} ms after a press, \
                             {} ms after a repeat)",
                            t.first.as_millis(),
                            t.gap.as_millis()
                        )
                    }
                )
            }
            Input::Pad(pad) => {
                let (s, t) = pad.state.sticks();
                let m = pad.state.mapping();
                format!(
                    "gamepad {} ({})  enable {:?} {}  sticks speed {:+.2} turn {:+.2}",
                    pad.path.display(),
                    pad.name,
                    m.enable,
                    match (pad.state.engaged(), pad.state.enable_down()) {
                        (true, _) => "HELD: driving",
                        (false, true) => "held, press again to drive",
                        (false, false) => "released",
                    },
                    s,
                    t
                )
            }
        };
        let snapshot_age =
            |t_ns: u64| crate::tap::monotonic_ns().saturating_sub(t_ns) as f64 * 1e-6;
        let daemon_gone = self.monitor.daemon_gone();
        let state = self.monitor.last_state();
        let help = match self.input {
            Input::Keys(_) => KEY_HELP,
            Input::Pad(_) => {
                "hold the enable button and move the sticks · e-stop button or Esc E-STOP \
                 (drives idle: the robot falls) · space STOP · q quit"
            }
        };
        View {
            prefix: self.prefix,
            input,
            help,
            limits: &self.limits,
            bounds: &self.bounds,
            target,
            commanded: self.sender.commanded(),
            streaming: self.sender.is_streaming(),
            state_age_ms: state.map(|s| snapshot_age(s.t_ns)),
            state,
            health: self.monitor.last_health(),
            daemon_gone,
            stream: &self.stream,
            message: self.message.as_deref(),
            now,
        }
    }
}
