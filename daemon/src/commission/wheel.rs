//! The two checks of a wheel that move it: a turn by the operator's hand (the independent
//! witness of `drives.*_direction`: torque and encoder both flip with it, so only something
//! outside the drive can tell forward from backward), and a bounded torque pulse on the axis
//! armed alone (the sign of the drive against its encoder, the scale against τ/Jr).

use std::io::Write;
use std::time::{Duration, Instant};

use drivers::{AxisState, CanBus};

use super::errors;
use super::judge::{side, slope, Hand, Pulse};
use super::session::{sleep_until, Abort, Session, REPEAT, SETTLE};

/// A wheel slower than this is at rest, rad/s.
const STILL_RAD_S: f64 = 0.2;
/// …for this long once the hand let go.
const STILL_FOR: Duration = Duration::from_millis(300);
/// The longest the check waits for the wheel to come to rest after a hand's turn (a wheel
/// in good bearings coasts for longer: the pulse fits its acceleration from any start speed).
const SETTLE_MAX: Duration = Duration::from_secs(1);
/// How long a drive may take to send a first encoder estimate.
const ENCODER_WAIT: Duration = Duration::from_millis(500);
/// How long an axis may take to report Idle after its pulse.
const IDLE_WAIT: Duration = Duration::from_secs(1);
/// A pulse ends at once when the latest encoder estimate is older than this, or than
/// [`ENCODER_STALE_PERIODS`] of the drive's encoder period, whichever is larger: the speed
/// limit, the pulse's only early end, needs the encoder.
pub const ENCODER_STALE_MIN: Duration = Duration::from_millis(50);
pub const ENCODER_STALE_PERIODS: u32 = 3;

/// How old the latest encoder estimate may be while torque is on, for a drive that sends one
/// every `encoder_period`.
pub fn encoder_stale_limit(encoder_period: Duration) -> Duration {
    ENCODER_STALE_MIN.max(encoder_period * ENCODER_STALE_PERIODS)
}

/// The machine-readable prefix of every line that asks the operator to do something.
pub const ACTION: &str = "ACTION: ";
/// The prefix of every progress line.
pub const STEP: &str = "STEP: ";

/// Writes one line of `prefix` (an [`ACTION`] or a [`STEP`]); stdout is line-buffered.
pub fn say(out: &mut dyn Write, prefix: &str, text: &str) {
    let _ = writeln!(out, "{prefix}{text}");
    let _ = out.flush();
}

/// Waits up to [`ENCODER_WAIT`] for an encoder estimate of wheel `i` sent from now on.
fn fresh_encoder<B: CanBus>(s: &mut Session<B>, i: usize) -> Result<Option<f64>, Abort> {
    let asked = Instant::now();
    let fresh = |s: &Session<B>| s.drives[i].encoder.is_some_and(|e| e.at >= asked);
    if !s.wait_until(ENCODER_WAIT, fresh)? {
        return Ok(None);
    }
    Ok(s.drives[i].encoder.map(|e| e.pos_rad))
}

fn position<B: CanBus>(s: &Session<B>, i: usize) -> f64 {
    s.drives[i].encoder.map_or(f64::NAN, |e| e.pos_rad)
}

/// Asks the operator to turn wheel `i` forward and waits up to `timeout` for its encoder to
/// move more than `min_rad`; then for the wheel to come to rest, and reports the whole turn.
pub fn hand<B: CanBus>(
    s: &mut Session<B>,
    i: usize,
    timeout: Duration,
    min_rad: f64,
    out: &mut dyn Write,
) -> Result<Hand, Abort> {
    let Some(start) = fresh_encoder(s, i)? else {
        return Ok(Hand::Skipped(
            "no encoder estimate from the drive: its axis0.config.can.encoder_msg_rate_ms".into(),
        ));
    };
    say(
        out,
        ACTION,
        &format!(
            "turn the {} wheel forward by hand (within {} s)",
            side(i),
            timeout.as_secs_f64()
        ),
    );
    let moved = s.wait_until(timeout, |s| (position(s, i) - start).abs() > min_rad)?;
    if !moved {
        return Ok(Hand::NotConfirmed {
            rad: position(s, i) - start,
        });
    }
    let mut still_since: Option<Instant> = None;
    s.wait_until(SETTLE_MAX, |s| {
        let still = s.drives[i]
            .encoder
            .is_some_and(|e| e.vel_rad_s.abs() < STILL_RAD_S);
        let now = Instant::now();
        if still {
            now - *still_since.get_or_insert(now) >= STILL_FOR
        } else {
            still_since = None;
            false
        }
    })?;
    Ok(Hand::Moved {
        rad: position(s, i) - start,
    })
}

/// What a pulse may do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseSettings {
    /// At the wheel, forward, N·m.
    pub torque_nm: f64,
    pub duration: Duration,
    /// |wheel speed| that ends the pulse early, rad/s.
    pub speed_limit_rad_s: f64,
    /// `drives.arming_timeout_ms`.
    pub arming_timeout: Duration,
    /// The control period: the torque is streamed at it (and feeds the drive's watchdog).
    pub period: Duration,
}

/// Sends zero torque and idle to axis `i` until its heartbeat reports Idle; an axis that does
/// not confirm it within [`IDLE_WAIT`] is [`Abort::NotIdle`]: nothing else is armed after it.
fn idle_axis<B: CanBus>(s: &mut Session<B>, i: usize) -> Result<(), Abort> {
    let start = Instant::now();
    let mut sent = start;
    s.send_idle_axis(i);
    loop {
        let confirmed = s.wait_until(REPEAT, |s| {
            s.drives[i]
                .heartbeat
                .is_some_and(|h| h.state == AxisState::Idle && h.at >= sent + SETTLE)
        })?;
        if confirmed {
            return Ok(());
        }
        if start.elapsed() >= IDLE_WAIT {
            return Err(Abort::NotIdle(i));
        }
        sent = Instant::now();
        s.send_idle_axis(i);
    }
}

/// How old wheel `i`'s latest encoder estimate is (`None`: it never sent one).
fn encoder_age<B: CanBus>(s: &Session<B>, i: usize) -> Option<Duration> {
    s.drives[i].encoder.map(|e| e.at.elapsed())
}

/// Arms axis `i` alone, streams `torque_nm` at the control rate for `duration` or until the
/// wheel reaches the speed limit, then zero torque and idle. It is not armed without a fresh
/// encoder estimate, and the torque ends at once when the latest is older than `stale`
/// ([`encoder_stale_limit`]). The initial acceleration is the slope of the encoder's velocity
/// over the pulse (its first two periods left out: the drive applies a set-point a period or
/// so after it is sent). An axis that does not confirm Idle afterwards is
/// [`Abort::NotIdle`].
pub fn pulse<B: CanBus>(
    s: &mut Session<B>,
    i: usize,
    p: &PulseSettings,
    stale: Duration,
) -> Result<Pulse, Abort> {
    let fresh = encoder_age(s, i).is_some_and(|age| age <= stale);
    if !fresh && fresh_encoder(s, i)?.is_none() {
        return Ok(Pulse::Skipped(format!(
            "no encoder estimate from the drive for {} ms before the pulse: its \
             axis0.config.can.encoder_msg_rate_ms",
            stale.as_millis()
        )));
    }
    if let Err(why) = s.arm(i, p.arming_timeout, p.period)? {
        idle_axis(s, i)?;
        return Ok(Pulse::Failed(why));
    }
    s.record(true);
    let t0 = Instant::now();
    let mut next = t0;
    let mut fault = None;
    loop {
        s.pump()?;
        if let Some(hb) = s.drives[i].heartbeat.filter(|h| h.at > t0) {
            if hb.error != 0 || hb.state != AxisState::ClosedLoopControl {
                fault = Some(format!(
                    "the axis left closed loop during the pulse ({:?}, errors {})",
                    hb.state,
                    errors::names(hb.error)
                ));
                break;
            }
        }
        match encoder_age(s, i) {
            Some(age) if age <= stale => {}
            age => {
                fault = Some(format!(
                    "the pulse was ended after {} ms: no encoder estimate for {} (limit {} ms)",
                    t0.elapsed().as_millis(),
                    age.map_or("ever".into(), |a| format!("{} ms", a.as_millis())),
                    stale.as_millis()
                ));
                break;
            }
        }
        let fast = s.drives[i]
            .encoder
            .is_some_and(|e| e.at > t0 && e.vel_rad_s.abs() >= p.speed_limit_rad_s);
        if fast || t0.elapsed() >= p.duration {
            break;
        }
        s.torque(i, p.torque_nm);
        sleep_until(&mut next, p.period);
    }
    let t_end = Instant::now();
    s.torque(i, 0.0);
    s.record(false);
    idle_axis(s, i)?;
    if let Some(why) = fault {
        return Ok(Pulse::Failed(why));
    }
    let skip = t0 + 2 * p.period;
    let (ts, vs): (Vec<f64>, Vec<f64>) = s.drives[i]
        .encoders
        .iter()
        .filter(|e| e.at >= skip && e.at <= t_end)
        .map(|e| ((e.at - t0).as_secs_f64(), e.vel_rad_s))
        .unzip();
    match slope(&ts, &vs) {
        Some(accel_rad_s2) => Ok(Pulse::Ran {
            accel_rad_s2,
            samples: ts.len(),
        }),
        None => Ok(Pulse::Failed(format!(
            "{} encoder estimates during the pulse: too few to fit",
            ts.len()
        ))),
    }
}
