//! `balanced commission`: the robot on its stand, wheels free, before its first balance. It
//! listens (heartbeats, Get_Version, axis errors, the IMU's frame rates and its figures at
//! rest), asks the operator to turn each wheel forward by hand, drives each wheel with a small
//! bounded torque pulse, and prints one table: what was measured, what was expected, pass or
//! FAIL, and for a failure the configuration line to change (docs/daemon.md, "Commissioning").
//!
//! The judging is pure ([`judge`]); the bus side is generic over [`drivers::CanBus`]
//! ([`session`], [`wheel`]). Whatever ends a run, the drives are left idle, and their
//! heartbeats confirm it before the process exits.

pub mod errors;
pub mod judge;
pub mod session;
pub mod table;
pub mod wheel;

#[cfg(test)]
mod scripted_tests;
#[cfg(test)]
mod tests;

use std::io::Write;
use std::time::{Duration, Instant};

use drivers::{BusSpec, BusSpecError, CanBus, OpenError, RecvError};
use ipc_types::instance::{InstanceError, InstanceLock};
use settings::daemon::CommissionConfig;
use thiserror::Error;

use crate::config::DaemonConfig;
use crate::signals::{SignalError, StopSignals};
use judge::{max_gap, side, Expected, Findings, HeartbeatFigures, ImuFigures, Stats};
use session::{Abort, Session, IDLE_CONFIRM};
use wheel::{say, PulseSettings, STEP};

/// How a run ended that got as far as the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Every check ran and passed, and both drives confirmed Idle.
    Passed,
    /// A check failed or did not run (the table says which), or a drive did not confirm Idle.
    Failed,
    /// SIGINT, SIGTERM, SIGHUP or SIGQUIT: the drives were idled.
    Interrupted,
}

impl Outcome {
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Passed => 0,
            Outcome::Failed => 1,
            Outcome::Interrupted => 130,
        }
    }
}

/// Why commissioning refused to start, or could not go on.
#[derive(Debug, Error)]
pub enum CommissionError {
    #[error(
        "{path}: balanced commission needs a [commission] section (docs/daemon.md, Commissioning)"
    )]
    NoSection { path: String },
    /// Another daemon (or commissioning) holds the prefix.
    #[error(transparent)]
    Instance(#[from] InstanceError),
    #[error(transparent)]
    BusSpec(#[from] BusSpecError),
    #[error(transparent)]
    Bus(#[from] OpenError),
    #[error(transparent)]
    Signals(#[from] SignalError),
    /// A command frame for the drives that commissioning did not send: another controller
    /// holds the bus. The drives were idled.
    #[error("another controller on the bus: {0}; stop it first (the drives were idled)")]
    Foreign(String),
    /// The bus failed while commissioning; the drives were idled as far as it let us.
    #[error("the bus failed: {0}")]
    BusFailed(RecvError),
}

impl CommissionError {
    /// 2 for a refusal (configuration, bus, another controller), 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            CommissionError::Signals(_) | CommissionError::BusFailed(_) => 1,
            _ => 2,
        }
    }
}

/// What a run does, from the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    pub expected: Expected,
    pub observe: Duration,
    pub hand_timeout: Duration,
    pub pulse: PulseSettings,
}

impl Plan {
    pub fn new(cfg: &DaemonConfig, c: &CommissionConfig) -> Self {
        let d = &cfg.sections.drives;
        let ms = |v: f64| Duration::from_secs_f64(v * 1e-3);
        Self {
            expected: Expected {
                heartbeat_timeout_ms: d.heartbeat_timeout_ms,
                directions: [d.right_direction, d.left_direction],
                gear_ratio: f64::from(d.gear_ratio),
                pitch_sign: cfg.sections.imu.pitch_sign,
                jr: cfg.control.robot.jr,
                commission: *c,
            },
            observe: ms(c.observe_ms),
            hand_timeout: Duration::from_secs_f64(c.hand_timeout_s),
            pulse: PulseSettings {
                torque_nm: c.pulse_torque_nm,
                duration: ms(c.pulse_ms),
                speed_limit_rad_s: c.pulse_speed_limit_rad_s,
                arming_timeout: ms(d.arming_timeout_ms),
                period: Duration::from_nanos(cfg.period_ns()),
            },
        }
    }
}

/// `balanced commission`: takes the instance lock `run` takes (so that it never runs while
/// the daemon of this configuration drives the bus, nor the daemon while it does), opens the
/// bus, runs every check and writes the table to `out`.
pub fn run(
    cfg: &DaemonConfig,
    bus_override: Option<BusSpec>,
    out: &mut dyn Write,
) -> Result<Outcome, CommissionError> {
    let c = cfg
        .sections
        .commission
        .ok_or_else(|| CommissionError::NoSection {
            path: cfg.path.display().to_string(),
        })?;
    let _instance = InstanceLock::acquire(&cfg.sections.ipc.prefix)?;
    let spec = match bus_override {
        Some(spec) => spec,
        None => BusSpec::parse(&cfg.sections.bus.default)?,
    };
    // An interactive tool: a dropped ssh link (SIGHUP) or Ctrl-\ (SIGQUIT) must idle the
    // drives too, not end the process with torque on.
    let signals = StopSignals::install_interactive()?;
    let endpoint = format!("balanced-commission-{}", std::process::id());
    let bus = spec.open(&endpoint, &cfg.nodes.controller_rx_ids())?;
    let session = Session::new(bus, cfg.nodes, cfg.wheels, cfg.imu, signals.flag());
    say(out, STEP, &format!("commissioning on {spec}"));
    commission(session, &Plan::new(cfg, &c), out)
}

/// Runs the checks on `s`, idles the drives and confirms it, writes the table and the idle
/// line to `out`.
pub fn commission<B: CanBus>(
    mut s: Session<B>,
    plan: &Plan,
    out: &mut dyn Write,
) -> Result<Outcome, CommissionError> {
    let mut findings = Findings::default();
    let ended = checks(&mut s, plan, out, &mut findings);
    // Idle first: a stalled output (a pipe into a pager) must not hold the last torque on.
    let idle = s.idle_and_confirm(IDLE_CONFIRM);
    drop(s);
    if let Err(e) = &ended {
        say(
            out,
            STEP,
            &format!("stopped: {e}; the drives were told to idle"),
        );
    }
    let table = judge::table(&findings, &plan.expected);
    let _ = write!(out, "{table}");
    let words: Vec<String> = idle
        .iter()
        .enumerate()
        .map(|(i, ok)| {
            if *ok {
                format!("{} Idle", side(i))
            } else {
                format!("{} NOT confirmed Idle", side(i))
            }
        })
        .collect();
    let _ = writeln!(
        out,
        "drives: {} (from their heartbeats, {} ms at most)",
        words.join(", "),
        IDLE_CONFIRM.as_millis()
    );
    let _ = out.flush();
    match ended {
        Err(Abort::Interrupted) => Ok(Outcome::Interrupted),
        Err(Abort::Foreign(frame)) => Err(CommissionError::Foreign(frame)),
        Err(Abort::Bus(e)) => Err(CommissionError::BusFailed(e)),
        Err(Abort::NotIdle(_)) => Ok(Outcome::Failed),
        Ok(()) if table.all_pass() && idle == [true, true] => Ok(Outcome::Passed),
        Ok(()) => Ok(Outcome::Failed),
    }
}

/// How often Get_Version is asked again while a drive has not answered.
const VERSION_RETRY: Duration = Duration::from_millis(250);

fn checks<B: CanBus>(
    s: &mut Session<B>,
    plan: &Plan,
    out: &mut dyn Write,
    f: &mut Findings,
) -> Result<(), Abort> {
    listen(s, plan, out, f)?;
    // Whether each drive sent an encoder estimate during its hand check.
    let mut hand_encoder = [false; 2];
    for (i, seen) in hand_encoder.iter_mut().enumerate() {
        let asked = Instant::now();
        f.hand[i] = Some(if heard(f, i) {
            wheel::hand(
                s,
                i,
                plan.hand_timeout,
                plan.expected.commission.hand_min_rad,
                out,
            )?
        } else {
            judge::Hand::Skipped("the drive does not answer".into())
        });
        *seen = s.drives[i].encoder.is_some_and(|e| e.at >= asked);
    }
    for (i, seen) in hand_encoder.into_iter().enumerate() {
        if let Some(why) = not_drivable(f, i, seen) {
            f.pulse[i] = Some(judge::Pulse::Skipped(why.into()));
            continue;
        }
        let p = &plan.pulse;
        say(
            out,
            STEP,
            &format!(
                "stand clear: torque pulse of {} N·m on the {} wheel, at most {} ms or {} rad/s",
                p.torque_nm,
                side(i),
                p.duration.as_millis(),
                p.speed_limit_rad_s
            ),
        );
        match wheel::pulse(s, i, p, encoder_stale(f, i)) {
            Err(Abort::NotIdle(w)) => {
                f.pulse[i] = Some(judge::Pulse::Failed(format!(
                    "the {} axis did not confirm Idle: the checks after it were not run",
                    side(w)
                )));
                return Err(Abort::NotIdle(w));
            }
            result => f.pulse[i] = Some(result?),
        }
    }
    Ok(())
}

fn heard(f: &Findings, i: usize) -> bool {
    f.heartbeats[i].is_some_and(|h| h.count > 0)
}

/// Why drive `i` is not given a torque pulse, if it is not. `hand_encoder`: it sent an encoder
/// estimate during its hand check.
fn not_drivable(f: &Findings, i: usize, hand_encoder: bool) -> Option<&'static str> {
    if !heard(f, i) {
        return Some("the drive does not answer");
    }
    if f.heartbeats[i].is_some_and(|h| h.errors != 0) {
        return Some("the drive reports axis errors");
    }
    match f.firmware[i] {
        Some(Some(fw)) if fw[0] == 0 && fw[1] == 6 => {}
        _ => return Some("the drive is not known to run firmware 0.6"),
    }
    // The speed limit, the pulse's only early end, needs the encoder.
    if f.encoders[i].unwrap_or(0) == 0 {
        return Some(
            "no encoder estimate during the observation: the drive's \
             axis0.config.can.encoder_msg_rate_ms",
        );
    }
    if !hand_encoder {
        return Some(
            "no encoder estimate during the hand check: the drive's \
             axis0.config.can.encoder_msg_rate_ms",
        );
    }
    None
}

/// How old drive `i`'s latest encoder estimate may be during its pulse: from its rate in the
/// observation window.
fn encoder_stale(f: &Findings, i: usize) -> Duration {
    let period_s = match (f.encoders[i], f.heartbeats[i]) {
        (Some(n), Some(h)) if n > 0 => h.window_s / n as f64,
        _ => 0.0,
    };
    wheel::encoder_stale_limit(Duration::from_secs_f64(period_s))
}

/// The listening window: heartbeats, Get_Version (asked again until answered), IMU frames.
fn listen<B: CanBus>(
    s: &mut Session<B>,
    plan: &Plan,
    out: &mut dyn Write,
    f: &mut Findings,
) -> Result<(), Abort> {
    say(
        out,
        STEP,
        &format!(
            "listening for {} ms: heartbeats, Get_Version, IMU frames (keep the robot still)",
            plan.observe.as_millis()
        ),
    );
    s.record(true);
    let start = Instant::now();
    s.request_versions();
    let mut asked = start;
    while start.elapsed() < plan.observe {
        s.wait(Duration::from_millis(10))?;
        if asked.elapsed() >= VERSION_RETRY && s.drives.iter().any(|d| d.firmware.is_none()) {
            asked = Instant::now();
            s.request_versions();
        }
    }
    let window_s = start.elapsed().as_secs_f64();
    s.record(false);
    for (i, d) in s.drives.iter().enumerate() {
        let times: Vec<f64> = d
            .heartbeats
            .iter()
            .map(|t| (*t - start).as_secs_f64())
            .collect();
        f.heartbeats[i] = Some(HeartbeatFigures {
            count: times.len(),
            window_s,
            max_gap_s: max_gap(&times, window_s),
            errors: d.errors,
        });
        f.firmware[i] = Some(d.firmware);
        f.encoders[i] = Some(d.encoders.len());
    }
    f.imu = Some(ImuFigures {
        window_s,
        pitch_frames: s.imu.pitch_frames,
        yaw_frames: s.imu.yaw_frames,
        pitch: Stats::of(&s.imu.pitch),
        pitch_rate: Stats::of(&s.imu.pitch_rate),
        yaw_rate: Stats::of(&s.imu.yaw_rate),
    });
    Ok(())
}
