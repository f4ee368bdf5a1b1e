//! Reference trajectories: the pose q_r of (6) driven by a velocity profile z_r(t).

use thiserror::Error;

use crate::excitation::Excitation;
use crate::kinematics::{Pose, RefSample};

/// Why a point of a velocity table was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PointFault {
    #[error("{name} is not finite ({value})")]
    NotFinite { name: &'static str, value: f64 },
    #[error("first t must be 0 (got {t})")]
    FirstNotZero { t: f64 },
    #[error("t must increase (got {t} after {prev})")]
    NotIncreasing { t: f64, prev: f64 },
}

/// Why a velocity table could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TableError {
    /// The point at `index` (0 = the first) is refused.
    #[error("point {index}: {fault}")]
    Point { index: usize, fault: PointFault },
    #[error("a velocity table needs at least one point")]
    Empty,
}

/// A time-stamped velocity profile, linear between rows and held after the last one.
#[derive(Debug, Clone, PartialEq)]
pub struct VelocityTable {
    t: Vec<f64>,
    v: Vec<f64>,
    omega: Vec<f64>,
}

impl VelocityTable {
    /// Builds a table from its points (t, v, ω) in s, m/s, rad/s: all finite, times starting at
    /// 0 and increasing. The points are taken one at a time and the first refused one stops the
    /// build, so that a reader handing them over as it parses them reports the first fault in
    /// the order of its input.
    pub fn from_points(
        points: impl IntoIterator<Item = (f64, f64, f64)>,
    ) -> Result<Self, TableError> {
        let mut table = Self {
            t: Vec::new(),
            v: Vec::new(),
            omega: Vec::new(),
        };
        for (t, v, omega) in points {
            let index = table.t.len();
            let bad = |fault: PointFault| TableError::Point { index, fault };
            for (name, value) in [("t", t), ("v", v), ("omega", omega)] {
                if !value.is_finite() {
                    return Err(bad(PointFault::NotFinite { name, value }));
                }
            }
            match table.t.last() {
                None if t != 0.0 => return Err(bad(PointFault::FirstNotZero { t })),
                Some(&prev) if t <= prev => return Err(bad(PointFault::NotIncreasing { t, prev })),
                _ => {}
            }
            table.t.push(t);
            table.v.push(v);
            table.omega.push(omega);
        }
        if table.t.is_empty() {
            return Err(TableError::Empty);
        }
        Ok(table)
    }

    /// The rows (t, v, ω) as given.
    pub fn rows(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        (0..self.t.len()).map(|i| (self.t[i], self.v[i], self.omega[i]))
    }

    /// (v, ω, v̇, ω̇) at time t; `cursor` remembers the segment so that sequential lookups are O(1).
    fn at(&self, t: f64, cursor: &mut usize) -> (f64, f64, f64, f64) {
        let n = self.t.len();
        while *cursor + 1 < n && t >= self.t[*cursor + 1] {
            *cursor += 1;
        }
        while *cursor > 0 && t < self.t[*cursor] {
            *cursor -= 1;
        }
        let i = *cursor;
        if i + 1 >= n || t < self.t[0] {
            return (self.v[i], self.omega[i], 0.0, 0.0);
        }
        let dt = self.t[i + 1] - self.t[i];
        let a = (t - self.t[i]) / dt;
        let dv = (self.v[i + 1] - self.v[i]) / dt;
        let dw = (self.omega[i + 1] - self.omega[i]) / dt;
        (
            self.v[i] + a * (self.v[i + 1] - self.v[i]),
            self.omega[i] + a * (self.omega[i + 1] - self.omega[i]),
            dv,
            dw,
        )
    }
}

/// Where z_r(t) comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// Constant (v_r, ω_r): a line when ω_r = 0, a circle otherwise (paper §IV).
    Constant { v: f64, omega: f64 },
    /// A time-stamped table.
    Table(VelocityTable),
    /// The sweeps of an identification run.
    Excitation(Excitation),
}

/// A linear change of (v, ω) from (v0, ω0) at `t0` to (v1, ω1) at `t1`, both together (so that
/// a change to or from rest stays on the arc it is on), held at (v1, ω1) after `t1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    t0: f64,
    t1: f64,
    v0: f64,
    omega0: f64,
    v1: f64,
    omega1: f64,
}

impl Ramp {
    /// From (v0, ω0) at t0 to (v1, ω1) as fast as `accel` m/s² and `yaw_accel` rad/s² allow
    /// (the slower of the two rules); a limit that is not a positive number makes it a step.
    fn new(
        t0: f64,
        (v0, omega0): (f64, f64),
        (v1, omega1): (f64, f64),
        limits: (f64, f64),
    ) -> Self {
        let span = ((v1 - v0).abs() / limits.0).max((omega1 - omega0).abs() / limits.1);
        let span = if span.is_finite() && span > 0.0 {
            span
        } else {
            0.0
        };
        Self {
            t0,
            t1: t0 + span,
            v0,
            omega0,
            v1,
            omega1,
        }
    }

    /// (v, ω, v̇, ω̇) at t.
    fn at(&self, t: f64) -> (f64, f64, f64, f64) {
        if t >= self.t1 {
            return (self.v1, self.omega1, 0.0, 0.0);
        }
        let span = self.t1 - self.t0;
        let left = ((self.t1 - t) / span).min(1.0);
        let (dv, dw) = (self.v1 - self.v0, self.omega1 - self.omega0);
        (
            self.v1 - dv * left,
            self.omega1 - dw * left,
            dv / span,
            dw / span,
        )
    }
}

/// The reference robot of (6): a pose integrated along a velocity profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    profile: Profile,
    pose: Pose,
    t: f64,
    cursor: usize,
    /// A commanded velocity and how it is reached; overrides the profile.
    commanded: Option<Ramp>,
    /// Overrides the profile and any command once the reference is told to come to rest.
    stop: Option<Ramp>,
}

impl Reference {
    pub fn new(profile: Profile, start: Pose) -> Self {
        Self {
            profile,
            pose: start,
            t: 0.0,
            cursor: 0,
            commanded: None,
            stop: None,
        }
    }

    /// Case 1 of the paper: v_r = 0.2 m/s, ω_r = 0, q_r0 = (0.28, 0.52, 0).
    pub fn paper_line() -> Self {
        Self::new(
            Profile::Constant { v: 0.2, omega: 0.0 },
            Pose {
                x: 0.28,
                y: 0.52,
                delta: 0.0,
            },
        )
    }

    /// Case 2 of the paper: v_r = 0.2 m/s, ω_r = 0.1 rad/s, q_r0 = (0.5, −0.2, π/3).
    pub fn paper_circle() -> Self {
        Self::new(
            Profile::Constant { v: 0.2, omega: 0.1 },
            Pose {
                x: 0.5,
                y: -0.2,
                delta: std::f64::consts::FRAC_PI_3,
            },
        )
    }

    pub fn time(&self) -> f64 {
        self.t
    }

    fn velocity(&mut self, t: f64) -> (f64, f64, f64, f64) {
        if let Some(ramp) = self.stop.as_ref().or(self.commanded.as_ref()) {
            return ramp.at(t);
        }
        match &self.profile {
            Profile::Constant { v, omega } => (*v, *omega, 0.0, 0.0),
            Profile::Table(table) => table.at(t, &mut self.cursor),
            Profile::Excitation(e) => e.at(t),
        }
    }

    /// From now on, bring (v_r, ω_r) to rest at no more than `decel` m/s² and `yaw_decel`
    /// rad/s², along the present arc. The profile is kept (nothing is freed in a control
    /// cycle); a reference already coming to rest keeps its ramp.
    pub fn ramp_to_rest(&mut self, decel: f64, yaw_decel: f64) {
        if self.stop.is_some() {
            return;
        }
        let (v0, omega0, _, _) = self.velocity(self.t);
        self.stop = Some(Ramp::new(
            self.t,
            (v0, omega0),
            (0.0, 0.0),
            (decel, yaw_decel),
        ));
    }

    /// Whether the reference has been told to come to rest ([`Reference::ramp_to_rest`]).
    pub fn is_stopping(&self) -> bool {
        self.stop.is_some()
    }

    /// Whether the reference velocity is zero now.
    pub fn at_rest(&mut self) -> bool {
        let (v, omega, _, _) = self.velocity(self.t);
        v == 0.0 && omega == 0.0
    }

    /// From now on, track the constant velocity (v, ω) from the current reference pose, reached
    /// from the present velocity at no more than `accel` m/s² and `yaw_accel` rad/s² (a step
    /// when either is not a positive number). Replaces a ramp to rest.
    pub fn command_velocity(&mut self, v: f64, omega: f64, accel: f64, yaw_accel: f64) {
        let (v0, omega0, _, _) = self.velocity(self.t);
        self.stop = None;
        self.commanded = Some(Ramp::new(
            self.t,
            (v0, omega0),
            (v, omega),
            (accel, yaw_accel),
        ));
    }

    /// The reference now.
    pub fn sample(&mut self) -> RefSample {
        let (v, omega, v_dot, omega_dot) = self.velocity(self.t);
        RefSample {
            pose: self.pose,
            v,
            omega,
            v_dot,
            omega_dot,
        }
    }

    /// Moves the reference on by h along (6), integrating the arc exactly for the velocity at
    /// the middle of the step.
    pub fn advance(&mut self, h: f64) {
        let (v, omega, _, _) = self.velocity(self.t + 0.5 * h);
        let d0 = self.pose.delta;
        let d1 = d0 + omega * h;
        if (omega * h).abs() > 1e-9 {
            self.pose.x += v / omega * (d1.sin() - d0.sin());
            self.pose.y -= v / omega * (d1.cos() - d0.cos());
        } else {
            let dm = 0.5 * (d0 + d1);
            self.pose.x += v * h * dm.cos();
            self.pose.y += v * h * dm.sin();
        }
        self.pose.delta = d1;
        self.t += h;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_circle_stays_on_its_circle() {
        let mut r = Reference::paper_circle();
        let start = r.sample().pose;
        // Centre of the circle of radius v/ω to the left of the start heading.
        let rad = 0.2 / 0.1;
        let (cx, cy) = (
            start.x - rad * start.delta.sin(),
            start.y + rad * start.delta.cos(),
        );
        for _ in 0..40_000 {
            r.advance(1e-3);
        }
        let p = r.sample().pose;
        assert!((((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt() - rad).abs() < 1e-9);
        assert!((p.delta - (start.delta + 0.1 * 40.0)).abs() < 1e-9);
    }

    #[test]
    fn the_line_moves_along_its_heading() {
        let mut r = Reference::paper_line();
        for _ in 0..10_000 {
            r.advance(1e-3);
        }
        let p = r.sample().pose;
        assert!((p.x - (0.28 + 0.2 * 10.0)).abs() < 1e-9 && (p.y - 0.52).abs() < 1e-12);
    }

    #[test]
    fn a_table_interpolates_and_holds() {
        let table = VelocityTable::from_points([(0.0, 0.0, 0.0), (2.0, 0.4, 0.2), (4.0, 0.4, 0.0)])
            .unwrap();
        let mut r = Reference::new(Profile::Table(table), Pose::default());
        let s = r.sample();
        assert_eq!((s.v, s.omega, s.v_dot, s.omega_dot), (0.0, 0.0, 0.2, 0.1));
        for _ in 0..1000 {
            r.advance(1e-3);
        }
        let s = r.sample();
        assert!((s.v - 0.2).abs() < 1e-9 && (s.omega - 0.1).abs() < 1e-9);
        for _ in 0..2000 {
            r.advance(1e-3);
        }
        let s = r.sample();
        assert!((s.v - 0.4).abs() < 1e-9 && (s.omega - 0.1).abs() < 1e-9 && s.omega_dot == -0.1);
        for _ in 0..5000 {
            r.advance(1e-3);
        }
        let s = r.sample();
        assert_eq!((s.v, s.omega, s.v_dot), (0.4, 0.0, 0.0));
        // Travelled distance is the integral of v: 0.4 + 0.8 + 0.4·4 = 2.8 m of arc.
        assert!(s.pose.x.is_finite() && s.pose.y > 0.0);
    }

    #[test]
    fn a_ramp_to_rest_stops_on_the_same_arc_within_its_deceleration() {
        let mut r = Reference::paper_circle();
        for _ in 0..1000 {
            r.advance(1e-3);
        }
        r.ramp_to_rest(0.5, 1.0);
        // v = 0.2 at 0.5 m/s² takes 0.4 s; ω = 0.1 at 1 rad/s² 0.1 s: the slower one rules.
        let s = r.sample();
        assert!((s.v - 0.2).abs() < 1e-12 && (s.omega - 0.1).abs() < 1e-12);
        assert!((s.v_dot + 0.5).abs() < 1e-9 && (s.omega_dot + 0.25).abs() < 1e-9);
        let mut steps = 0;
        while !r.at_rest() {
            let before = r.sample();
            r.advance(1e-3);
            let after = r.sample();
            assert!(
                before.v - after.v <= 0.5e-3 + 1e-12,
                "decelerates at most 0.5 m/s²"
            );
            // The curvature ω/v stays the circle's while it slows.
            if after.v > 1e-6 {
                assert!((after.omega / after.v - 0.5).abs() < 1e-9);
            }
            steps += 1;
            assert!(steps < 1000, "comes to rest");
        }
        assert!(
            (400..=401).contains(&steps),
            "{steps} steps of 1 ms for 0.4 s"
        );
        let p = r.sample().pose;
        for _ in 0..1000 {
            r.advance(1e-3);
        }
        assert_eq!(r.sample().pose, p, "stays at rest");
        r.command_velocity(0.1, 0.0, f64::INFINITY, f64::INFINITY);
        assert!(!r.at_rest(), "a new velocity replaces the ramp");
    }

    #[test]
    fn a_commanded_velocity_is_reached_within_its_acceleration_and_never_steps() {
        let mut r = Reference::new(Profile::Constant { v: 0.0, omega: 0.0 }, Pose::default());
        r.command_velocity(0.3, -0.4, 0.5, 1.0);
        // v: 0.3 at 0.5 m/s² takes 0.6 s; ω: 0.4 at 1 rad/s² 0.4 s: both arrive at 0.6 s.
        let s = r.sample();
        assert_eq!(
            (s.v, s.omega),
            (0.0, 0.0),
            "starts from the present velocity"
        );
        assert!((s.v_dot - 0.5).abs() < 1e-12 && (s.omega_dot + 0.4 / 0.6).abs() < 1e-12);
        let mut last = r.sample();
        for _ in 0..1000 {
            r.advance(1e-3);
            let s = r.sample();
            assert!(
                (s.v - last.v).abs() <= 0.5e-3 + 1e-12,
                "{} → {}",
                last.v,
                s.v
            );
            assert!((s.omega - last.omega).abs() <= 1e-3 + 1e-12);
            last = s;
        }
        assert_eq!((last.v, last.omega, last.v_dot), (0.3, -0.4, 0.0));
        // Half-way down to a new command, a stop ramp takes over from where it is.
        r.command_velocity(0.1, 0.0, 0.5, 1.0);
        for _ in 0..200 {
            r.advance(1e-3);
        }
        let before = r.sample();
        assert!((before.v - 0.2).abs() < 1e-9, "{}", before.v);
        r.ramp_to_rest(0.5, 1.0);
        let after = r.sample();
        assert_eq!((after.v, after.omega), (before.v, before.omega), "no step");
        assert!(r.is_stopping());
        r.command_velocity(0.2, 0.0, 0.5, 1.0);
        assert!(!r.is_stopping(), "a command replaces the stop");
        assert_eq!(r.sample().v, before.v, "…from where the stop left it");
    }

    #[test]
    fn bad_points_are_named_by_their_index() {
        let nan = (1.0, 0.1, f64::NAN);
        let err = VelocityTable::from_points([(0.0, 0.0, 0.0), nan]).unwrap_err();
        assert!(
            matches!(
                err,
                TableError::Point {
                    index: 1,
                    fault: PointFault::NotFinite { name: "omega", .. }
                }
            ),
            "{err}"
        );
        let err = VelocityTable::from_points([(0.5, 0.0, 0.0)]).unwrap_err();
        assert_eq!(err.to_string(), "point 0: first t must be 0 (got 0.5)");
        let err = VelocityTable::from_points([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.2, 0.0)])
            .unwrap_err();
        assert_eq!(err.to_string(), "point 2: t must increase (got 1 after 1)");
        assert_eq!(VelocityTable::from_points([]), Err(TableError::Empty));
    }
}
