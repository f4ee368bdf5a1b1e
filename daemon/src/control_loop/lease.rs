//! The velocity lease (docs/daemon.md, "The velocity lease"): commanded motion holds only
//! while an operator keeps renewing it. A pure state machine on the loop's clock, like
//! [`crate::safety`]: the loop asks it about each velocity command and once a period.

use std::fmt::Write;

use ipc_types::{LeaseState, Text, NO_VELOCITY_COMMAND};

/// What the lease says of a velocity command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Track it.
    Take,
    /// The lease ran out and the reference is still coming to rest: motion starts again only
    /// from rest. A zero velocity is let through as this, asking for what already happens.
    Ignore,
    /// Refused: not from rest after the lease ran out.
    Refuse,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lease {
    lease_ns: u64,
    state: LeaseState,
    /// The last velocity command taken (or let through) since arming.
    renewed_ns: Option<u64>,
}

impl Lease {
    pub fn new(lease_ns: u64) -> Self {
        Self {
            lease_ns,
            state: LeaseState::None,
            renewed_ns: None,
        }
    }

    /// Balancing starts again: nothing is held, nothing was commanded.
    pub fn reset(&mut self) {
        self.state = LeaseState::None;
        self.renewed_ns = None;
    }

    pub fn state(&self) -> LeaseState {
        self.state
    }

    pub fn lease_ns(&self) -> u64 {
        self.lease_ns
    }

    /// Whether a non-zero velocity command would be refused now: the lease ran out and the
    /// reference is not yet at rest.
    pub fn blocks(&self, reference_at_rest: bool) -> bool {
        self.state == LeaseState::Expired && !reference_at_rest
    }

    /// A velocity command (v, ω) at `now_ns`. A non-zero one is held for the lease from now; a
    /// zero one holds nothing (rest needs no operator).
    pub fn command(&mut self, now_ns: u64, v: f64, omega: f64, reference_at_rest: bool) -> Verdict {
        let zero = v == 0.0 && omega == 0.0;
        if self.blocks(reference_at_rest) {
            if zero {
                self.renewed_ns = Some(now_ns);
                return Verdict::Ignore;
            }
            return Verdict::Refuse;
        }
        self.renewed_ns = Some(now_ns);
        self.state = if zero {
            LeaseState::None
        } else {
            LeaseState::Held
        };
        Verdict::Take
    }

    /// Once a period while balancing: true in the period the held motion's lease runs out.
    pub fn expires(&mut self, now_ns: u64) -> bool {
        let out = self.state == LeaseState::Held
            && self
                .renewed_ns
                .is_some_and(|at| now_ns.saturating_sub(at) >= self.lease_ns);
        if out {
            self.state = LeaseState::Expired;
        }
        out
    }

    /// The event's sentence when the lease ran out with the reference at (v, ω); formatted into
    /// a fixed buffer, as everything in the cycle.
    pub fn expiry_text(&self, v: f64, omega: f64) -> Text {
        let mut t = Text::empty();
        let _ = write!(
            t,
            "velocity lease of {} ms expired: coming to rest from {v:.2} m/s, {omega:.2} rad/s",
            self.lease_ns / 1_000_000
        );
        t
    }

    /// Time since the last velocity command, µs, saturating; [`NO_VELOCITY_COMMAND`] when none
    /// came since arming.
    pub fn age_us(&self, now_ns: u64) -> u32 {
        self.renewed_ns.map_or(NO_VELOCITY_COMMAND, |at| {
            u32::try_from(now_ns.saturating_sub(at) / 1000).unwrap_or(NO_VELOCITY_COMMAND - 1)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn motion_holds_for_the_lease_from_its_last_renewal() {
        let mut lease = Lease::new(500 * MS);
        assert_eq!(lease.age_us(0), NO_VELOCITY_COMMAND);
        assert_eq!(lease.command(0, 0.3, 0.0, true), Verdict::Take);
        assert_eq!(lease.state(), LeaseState::Held);
        for t in (50..=450).step_by(50) {
            assert!(!lease.expires(t * MS));
            assert_eq!(lease.command(t * MS, 0.3, 0.0, false), Verdict::Take);
        }
        assert!(!lease.expires(949 * MS), "renewed at 450 ms");
        assert_eq!(lease.age_us(949 * MS), 499_000);
        assert!(lease.expires(950 * MS));
        assert_eq!(lease.state(), LeaseState::Expired);
        assert!(!lease.expires(951 * MS), "expires once");
        assert_eq!(
            lease.expiry_text(0.3, -0.05).as_str(),
            "velocity lease of 500 ms expired: coming to rest from 0.30 m/s, -0.05 rad/s"
        );
    }

    #[test]
    fn after_expiry_motion_starts_again_only_from_rest() {
        let mut lease = Lease::new(100 * MS);
        lease.command(0, 0.3, 0.1, true);
        assert!(lease.expires(100 * MS));
        assert!(lease.blocks(false));
        assert_eq!(lease.command(150 * MS, 0.3, 0.1, false), Verdict::Refuse);
        assert_eq!(
            lease.command(160 * MS, 0.0, 0.0, false),
            Verdict::Ignore,
            "a stop asks for what happens already"
        );
        assert_eq!(lease.state(), LeaseState::Expired);
        assert!(!lease.blocks(true));
        assert_eq!(lease.command(900 * MS, 0.2, 0.0, true), Verdict::Take);
        assert_eq!(lease.state(), LeaseState::Held);
    }

    #[test]
    fn rest_needs_no_lease_and_arming_forgets_it() {
        let mut lease = Lease::new(100 * MS);
        lease.command(0, 0.3, 0.0, true);
        assert_eq!(lease.command(50 * MS, 0.0, 0.0, false), Verdict::Take);
        assert_eq!(lease.state(), LeaseState::None);
        assert!(!lease.expires(10_000 * MS), "nothing held, nothing expires");
        lease.reset();
        assert_eq!(lease.age_us(10_000 * MS), NO_VELOCITY_COMMAND);
    }

    #[test]
    fn the_age_saturates() {
        let mut lease = Lease::new(100 * MS);
        lease.command(0, 0.0, 0.1, true);
        assert_eq!(lease.age_us(u64::MAX), NO_VELOCITY_COMMAND - 1);
    }
}
