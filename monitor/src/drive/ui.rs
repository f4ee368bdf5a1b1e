//! What the driver sees: one status screen, built as lines from plain values (so that the
//! drawing has no logic to test), drawn in place.

use std::io::{self, Write};
use std::time::Instant;

use crossterm::cursor::MoveTo;
use crossterm::queue;
use crossterm::style::Print;
use crossterm::terminal::{Clear, ClearType};
use ipc_types::{Cause, HealthLevel, HealthSample, Mode, StateSample};

use records::StateRecord;

use super::bounds::DaemonBounds;
use super::client::CommandStream;
use super::{Limits, Twist};
use crate::live::lease_line;

/// Everything on the screen.
pub struct View<'a> {
    pub prefix: &'a str,
    /// The input line: keys held, or the gamepad and its sticks.
    pub input: String,
    /// The help line.
    pub help: &'a str,
    pub limits: &'a Limits,
    pub bounds: &'a DaemonBounds,
    pub target: Twist,
    pub commanded: Twist,
    pub streaming: bool,
    pub state: Option<&'a StateSample>,
    pub state_age_ms: Option<f64>,
    pub health: Option<&'a HealthSample>,
    pub daemon_gone: bool,
    pub stream: &'a CommandStream,
    pub message: Option<&'a str>,
    pub now: Instant,
}

fn bound(x: Option<f64>) -> String {
    x.map_or("?".into(), |x| format!("{x}"))
}

/// The screen's lines.
pub fn lines(v: &View) -> Vec<String> {
    let mut o = Vec::new();
    o.push(format!(
        "balanced-monitor drive · prefix {:?}{}",
        v.prefix,
        if v.daemon_gone { " · DAEMON GONE" } else { "" }
    ));
    o.push(v.help.to_string());
    o.push(String::new());
    match v.state {
        Some(s) => {
            let mode = Mode::try_from(s.mode).map_or("?", |m| m.name());
            let cause = Cause::try_from(s.cause).map_or("?", |c| c.name());
            o.push(format!(
                "mode      {mode:<10} ({cause})   state {:.0} ms old",
                v.state_age_ms.unwrap_or(0.0)
            ));
            o.push(format!(
                "measured  v {:>+7.3} m/s   ω {:>+7.3} rad/s   pose ({:.2}, {:.2}) m",
                s.v, s.omega, s.x_world, s.y_world
            ));
            o.push(format!(
                "reference v {:>+7.3} m/s   ω {:>+7.3} rad/s",
                s.v_ref, s.omega_ref
            ));
            o.push(format!("lease     {}", lease_line(&StateRecord::from(s))));
        }
        None => o.push("mode      (no state sample yet)".into()),
    }
    o.push(format!(
        "commanded v {:>+7.3} m/s   ω {:>+7.3} rad/s   target v {:>+7.3}  ω {:>+7.3}   {}",
        v.commanded.v,
        v.commanded.omega,
        v.target.v,
        v.target.omega,
        if v.streaming {
            "SENDING"
        } else {
            "at rest, not sending"
        }
    ));
    o.push(format!(
        "limits    {} m/s  {} rad/s  {} m/s²  {} rad/s²   (daemon: {} m/s  {} rad/s  {} m/s²  {} rad/s²)",
        v.limits.max_speed,
        v.limits.max_yaw_rate,
        v.limits.accel,
        v.limits.yaw_accel,
        bound(v.bounds.max_speed),
        bound(v.bounds.max_yaw_rate),
        bound(v.bounds.accel),
        bound(v.bounds.yaw_accel),
    ));
    o.push(match v.health {
        Some(h) => format!(
            "battery   {:.2} V  {:.0} %  health {}",
            h.battery_v,
            h.soc * 100.0,
            HealthLevel::try_from(h.level).map_or("?", |l| l.name())
        ),
        None => "battery   (no health sample)".into(),
    });
    o.push(format!("input     {}", v.input));
    let c = &v.stream.counts;
    o.push(format!(
        "commands  sent {}  accepted {}  refused {}  unanswered {}{}",
        c.sent,
        c.accepted,
        c.refused,
        c.unanswered,
        v.stream
            .last_answer
            .as_ref()
            .map_or(String::new(), |a| format!(
                "   last answer {:.1} ms",
                a.round_trip.as_secs_f64() * 1e3
            ))
    ));
    o.push(match &v.stream.last_refusal {
        Some(r) => format!(
            "refused   {} ({:+.3}, {:+.3}) {:.1} s ago: {}",
            r.kind.name(),
            r.asked.v,
            r.asked.omega,
            v.now.saturating_duration_since(r.at).as_secs_f64(),
            r.reason
        ),
        None => "refused   —".into(),
    });
    if let Some(e) = &v.stream.last_error {
        o.push(format!("error     {e}"));
    }
    if let Some(m) = v.message {
        o.push(String::new());
        o.push(m.to_string());
    }
    o
}

/// One line for a log without a terminal.
pub fn status_line(v: &View) -> String {
    let (mode, vv, vr) = v.state.map_or(("?", 0.0, 0.0), |s| {
        (
            Mode::try_from(s.mode).map_or("?", |m| m.name()),
            s.v,
            s.v_ref,
        )
    });
    format!(
        "mode {mode} v {vv:+.3} v_ref {vr:+.3} commanded ({:+.3}, {:+.3}) {} · {}",
        v.commanded.v,
        v.commanded.omega,
        if v.streaming { "sending" } else { "at rest" },
        v.input
    )
}

/// Draws `lines` from the top left, clearing what is left of the previous screen.
pub fn draw(out: &mut impl Write, lines: &[String]) -> io::Result<()> {
    for (i, line) in lines.iter().enumerate() {
        queue!(
            out,
            MoveTo(0, i as u16),
            Print(line),
            Clear(ClearType::UntilNewLine)
        )?;
    }
    queue!(out, Clear(ClearType::FromCursorDown))?;
    out.flush()
}
