//! Commands from another computer over Zenoh (docs/remote.md, "Driving from another
//! computer"): iceoryx2's link cannot carry request-response, so the viewer forwards each
//! request of its local `{prefix}/command` service as a Zenoh query ([`viewer`]) and the robot
//! hands it to the daemon's own command service as an ordinary client ([`robot`]).
//!
//! What both sides agree on lives here: the two keys, the bytes on the wire, and the checks
//! that keep a flood or a late request away from the daemon.

pub mod robot;
pub mod viewer;

use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use ipc_types::{CommandKind, CommandRequest, CommandResponse, IpcError, ServiceNames, Text};
use thiserror::Error;
use zenoh::qos::Priority;

/// A request older than this is refused, never handed to the daemon: after a stalled link
/// delivers its backlog, or a viewer that did not run, the robot must not replay an old
/// velocity.
pub const MAX_AGE: Duration = Duration::from_millis(200);

/// The robot's rate limit: at most [`BUDGET`] requests on each key in every period of this
/// length; the rest are answered "busy" without reaching the daemon.
pub const BUDGET_PERIOD: Duration = Duration::from_millis(100);
/// Requests per key and [`BUDGET_PERIOD`]: 100 a second, five times a 20 Hz operator's renewals.
pub const BUDGET: u32 = 10;

/// The key of arm, disarm, e-stop and velocity requests: admitted only from the certificates
/// named with `--drive-allow`.
pub fn command_key(names: &ServiceNames) -> String {
    format!("balanced/{}/command", names.prefix())
}

/// The key of e-stops: admitted from every authenticated viewer, and only e-stops are taken.
pub fn estop_key(names: &ServiceNames) -> String {
    format!("balanced/{}/estop", names.prefix())
}

/// Which of the two keys a request came on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Command,
    EStop,
}

impl Channel {
    /// The key a request of `kind` goes on: e-stops on their own, so that a viewer that may not
    /// drive can still stop the robot.
    pub fn of(kind: CommandKind) -> Self {
        match kind {
            CommandKind::EStop => Channel::EStop,
            _ => Channel::Command,
        }
    }

    pub fn key(self, names: &ServiceNames) -> String {
        match self {
            Channel::Command => command_key(names),
            Channel::EStop => estop_key(names),
        }
    }

    /// The Zenoh priority of its queries, and so of their replies (Zenoh answers a query at
    /// its own priority): above the telemetry (`Data`), so that a link the telemetry fills still
    /// carries the operator's commands, and an e-stop above everything, so that it overtakes the
    /// viewer's own queued commands. Each viewer has its own link: one that floods the robot
    /// crowds out only its own telemetry.
    pub fn priority(self) -> Priority {
        match self {
            Channel::Command => Priority::InteractiveHigh,
            Channel::EStop => Priority::RealTime,
        }
    }
}

/// The command path could not be set up.
#[derive(Debug, Error)]
pub enum DriveError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("cannot declare the Zenoh queryable {key}: {detail}")]
    Declare { key: String, detail: String },
    #[error("cannot serve {service} on this computer: {detail} (a daemon, or another `balanced-tunnel viewer --drive`, serves it already?)")]
    Server { service: String, detail: String },
    #[error("cannot start the command thread: {0}")]
    Thread(String),
}

/// Version byte of both messages.
const WIRE_VERSION: u8 = 1;
/// Length of an encoded [`Request`].
pub const REQUEST_LEN: usize = 48;
/// Longest encoded [`Answer`]: the header and the reason.
pub const ANSWER_MAX_LEN: usize = 4 + ipc_types::payloads::TEXT_LEN;

/// Why bytes from the other side were refused.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum WireError {
    #[error("{what} of {len} bytes, expected {expected}")]
    Length {
        what: &'static str,
        len: usize,
        expected: &'static str,
    },
    #[error("{what} of version {found}, this tunnel speaks version {WIRE_VERSION}")]
    Version { what: &'static str, found: u8 },
    #[error("unknown command code {0}")]
    Kind(u8),
    #[error("reserved bytes of a request are not zero")]
    Reserved,
    #[error("the answer's `accepted` is {0}, not 0 or 1")]
    Accepted(u8),
    #[error("the answer's reason is not UTF-8")]
    Reason,
}

/// One request on the wire: the daemon's [`CommandRequest`] with who sent it and when, by the
/// sender's own monotonic clock (the robot compares it with earlier requests of the same
/// sender, never with its own clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    pub kind: CommandKind,
    pub v: f64,
    pub omega: f64,
    /// The viewer's session, so that each viewer's clock is compared only with itself.
    pub sender: u64,
    /// The viewer's monotonic clock when it sent the request, µs.
    pub sent_us: u64,
    /// The viewer's count of requests, for logs.
    pub seq: u64,
}

impl Request {
    /// The request of `command`; an unknown kind is refused here rather than on the robot.
    pub fn of(
        command: &CommandRequest,
        sender: u64,
        sent_us: u64,
        seq: u64,
    ) -> Result<Self, WireError> {
        let kind =
            CommandKind::try_from(command.kind).map_err(|_| WireError::Kind(command.kind))?;
        Ok(Self {
            kind,
            v: command.v,
            omega: command.omega,
            sender,
            sent_us,
            seq,
        })
    }

    /// What the daemon's command service takes.
    pub fn command(&self) -> CommandRequest {
        CommandRequest {
            kind: self.kind.code(),
            v: self.v,
            omega: self.omega,
            ..Default::default()
        }
    }

    /// Little-endian, fixed layout: version, kind, 6 reserved bytes, v, ω, sender, sent_us, seq.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut out = [0u8; REQUEST_LEN];
        out[0] = WIRE_VERSION;
        out[1] = self.kind.code();
        out[8..16].copy_from_slice(&self.v.to_le_bytes());
        out[16..24].copy_from_slice(&self.omega.to_le_bytes());
        out[24..32].copy_from_slice(&self.sender.to_le_bytes());
        out[32..40].copy_from_slice(&self.sent_us.to_le_bytes());
        out[40..48].copy_from_slice(&self.seq.to_le_bytes());
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() != REQUEST_LEN {
            return Err(WireError::Length {
                what: "a request",
                len: bytes.len(),
                expected: "48",
            });
        }
        if bytes[0] != WIRE_VERSION {
            return Err(WireError::Version {
                what: "a request",
                found: bytes[0],
            });
        }
        if bytes[2..8].iter().any(|b| *b != 0) {
            return Err(WireError::Reserved);
        }
        let kind = CommandKind::try_from(bytes[1]).map_err(|_| WireError::Kind(bytes[1]))?;
        let word = |at: usize| <[u8; 8]>::try_from(&bytes[at..at + 8]).expect("8 bytes");
        Ok(Self {
            kind,
            v: f64::from_le_bytes(word(8)),
            omega: f64::from_le_bytes(word(16)),
            sender: u64::from_le_bytes(word(24)),
            sent_us: u64::from_le_bytes(word(32)),
            seq: u64::from_le_bytes(word(40)),
        })
    }
}

/// Who gave an [`Answer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// The daemon's command service: its own verdict.
    Daemon = 0,
    /// The robot's tunnel, which refused before the daemon saw the request.
    Tunnel = 1,
}

/// The robot's answer to one [`Request`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    pub response: CommandResponse,
    pub origin: Origin,
}

impl Answer {
    /// A refusal of the robot's tunnel; `mode` is the daemon's last known one.
    pub fn refusal(mode: u8, reason: &str) -> Self {
        Self {
            response: CommandResponse {
                accepted: 0,
                mode,
                reason: Text::new(reason),
                ..Default::default()
            },
            origin: Origin::Tunnel,
        }
    }

    /// Version, accepted, mode, origin, then the reason's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let reason = self.response.reason.as_str().as_bytes();
        let mut out = Vec::with_capacity(4 + reason.len());
        out.extend_from_slice(&[
            WIRE_VERSION,
            self.response.accepted,
            self.response.mode,
            self.origin as u8,
        ]);
        out.extend_from_slice(reason);
        out
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() < 4 || bytes.len() > ANSWER_MAX_LEN {
            return Err(WireError::Length {
                what: "an answer",
                len: bytes.len(),
                expected: "4 to 100",
            });
        }
        if bytes[0] != WIRE_VERSION {
            return Err(WireError::Version {
                what: "an answer",
                found: bytes[0],
            });
        }
        if bytes[1] > 1 {
            return Err(WireError::Accepted(bytes[1]));
        }
        let reason = std::str::from_utf8(&bytes[4..]).map_err(|_| WireError::Reason)?;
        Ok(Self {
            response: CommandResponse {
                accepted: bytes[1],
                mode: bytes[2],
                reason: Text::new(reason),
                ..Default::default()
            },
            origin: if bytes[3] == Origin::Daemon as u8 {
                Origin::Daemon
            } else {
                Origin::Tunnel
            },
        })
    }
}

/// At most `max` requests in every fixed window of `period`.
#[derive(Debug)]
pub struct Budget {
    period: Duration,
    max: u32,
    window: Option<Instant>,
    used: u32,
}

impl Budget {
    pub fn new(period: Duration, max: u32) -> Self {
        Self {
            period,
            max,
            window: None,
            used: 0,
        }
    }

    /// Takes one request's worth at `now`; false when this window's budget is spent.
    pub fn take(&mut self, now: Instant) -> bool {
        let fresh = match self.window {
            Some(start) => now.saturating_duration_since(start) >= self.period,
            None => true,
        };
        if fresh {
            self.window = Some(now);
            self.used = 0;
        }
        if self.used >= self.max {
            return false;
        }
        self.used += 1;
        true
    }
}

/// How late requests arrive, from the senders' own clocks: no clock of the viewer is ever
/// compared with the robot's. For each sender the smallest `arrival - sent` seen so far is the
/// link's fastest crossing plus the two clocks' offset; a request's lateness is how much longer
/// it took than that. The baseline creeps up by [`Freshness::DRIFT`] of the time since it was
/// set, so that a viewer clock slower than the robot's is followed rather than read as a
/// growing delay.
#[derive(Debug, Default)]
pub struct Freshness {
    /// (sender, baseline µs, robot µs when it was set, robot µs last heard).
    senders: Vec<(u64, i128, u64, u64)>,
}

impl Freshness {
    /// Ten times the drift of two ordinary crystals (±50 ppm each).
    pub const DRIFT: f64 = 1e-3;
    /// Senders remembered; the one heard from least recently is forgotten first.
    pub const SENDERS: usize = 32;

    /// How much later than its fastest request `sent_us` arrived at `now_us` (the robot's
    /// clock), updating the sender's baseline.
    pub fn lateness(&mut self, sender: u64, sent_us: u64, now_us: u64) -> Duration {
        let crossing = i128::from(now_us) - i128::from(sent_us);
        let Some(entry) = self.senders.iter_mut().find(|e| e.0 == sender) else {
            if self.senders.len() >= Self::SENDERS {
                let oldest = (0..self.senders.len())
                    .min_by_key(|&i| self.senders[i].3)
                    .expect("not empty");
                self.senders.swap_remove(oldest);
            }
            self.senders.push((sender, crossing, now_us, now_us));
            return Duration::ZERO;
        };
        entry.3 = now_us;
        let since = now_us.saturating_sub(entry.2) as f64;
        let baseline = entry.1 + (since * Self::DRIFT) as i128;
        if crossing <= baseline {
            entry.1 = crossing;
            entry.2 = now_us;
            return Duration::ZERO;
        }
        Duration::from_micros(u64::try_from(crossing - baseline).unwrap_or(u64::MAX))
    }
}

/// What happened to the requests one side saw, for its log.
#[derive(Debug, Default)]
pub struct Counters {
    /// Requests that arrived (robot: queries; viewer: local requests).
    pub received: AtomicU64,
    /// Handed on (robot: to the daemon; viewer: to the robot).
    pub forwarded: AtomicU64,
    /// Accepted by the daemon.
    pub accepted: AtomicU64,
    /// Refused by the daemon (or, seen from the viewer, by the robot's tunnel as well).
    pub refused: AtomicU64,
    /// Over the rate limit, or with every slot to the daemon taken.
    pub busy: AtomicU64,
    /// Older than [`MAX_AGE`].
    pub stale: AtomicU64,
    /// Not an e-stop on the e-stop key.
    pub not_estop: AtomicU64,
    /// Bytes that are no request (or no answer).
    pub malformed: AtomicU64,
    /// No answer: from the daemon (robot) or from the robot (viewer).
    pub unanswered: AtomicU64,
}

impl Counters {
    pub fn add(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }

    pub fn snapshot(&self) -> Counts {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Counts {
            received: get(&self.received),
            forwarded: get(&self.forwarded),
            accepted: get(&self.accepted),
            refused: get(&self.refused),
            busy: get(&self.busy),
            stale: get(&self.stale),
            not_estop: get(&self.not_estop),
            malformed: get(&self.malformed),
            unanswered: get(&self.unanswered),
        }
    }
}

/// A snapshot of [`Counters`], written as `key=value` pairs.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    pub received: u64,
    pub forwarded: u64,
    pub accepted: u64,
    pub refused: u64,
    pub busy: u64,
    pub stale: u64,
    pub not_estop: u64,
    pub malformed: u64,
    pub unanswered: u64,
}

impl Counts {
    /// Requests that were not carried out, for whatever reason.
    pub fn not_done(&self) -> u64 {
        self.refused + self.busy + self.stale + self.not_estop + self.malformed + self.unanswered
    }
}

impl fmt::Display for Counts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "received={} forwarded={} accepted={} refused={} busy={} stale={} not_estop={} malformed={} unanswered={}",
            self.received,
            self.forwarded,
            self.accepted,
            self.refused,
            self.busy,
            self.stale,
            self.not_estop,
            self.malformed,
            self.unanswered
        )
    }
}

/// Where a side's log lines go.
pub type Log = std::sync::Arc<dyn Fn(String) + Send + Sync>;

/// Writes the counts at most once per [`Report::EVERY`], and only when a request was not
/// carried out since the last line: a flood costs one line a second, not one a request.
#[derive(Debug, Default)]
pub struct Report {
    last: Option<Instant>,
    written: Counts,
}

impl Report {
    pub const EVERY: Duration = Duration::from_secs(1);

    /// The line to write at `now`, if one is due.
    pub fn due(&mut self, now: Instant, counts: Counts) -> Option<String> {
        if counts.not_done() == self.written.not_done() {
            return None;
        }
        if self
            .last
            .is_some_and(|last| now.saturating_duration_since(last) < Self::EVERY)
        {
            return None;
        }
        self.last = Some(now);
        self.written = counts;
        Some(format!("commands {counts}"))
    }
}

/// A monotonic clock in µs from an arbitrary origin: only differences between two readings of
/// the same process mean anything.
#[derive(Debug, Clone, Copy)]
pub struct Clock(Instant);

impl Default for Clock {
    fn default() -> Self {
        Self(Instant::now())
    }
}

impl Clock {
    pub fn us(&self, at: Instant) -> u64 {
        u64::try_from(at.saturating_duration_since(self.0).as_micros()).unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod tests;
