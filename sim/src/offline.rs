//! The offline simulator core: plant and controller stepped in lock-step, deterministic, or
//! under a seeded model of a computer's timing ([`crate::timing`]).
//! The plant is integrated with RK4 at an internal step finer than the control period, the
//! torques held between control updates (zero-order hold, as a drive would). Any
//! [`TrackingLaw`] can be driven; [`Sensors`] adds measurement noise and latency between the
//! plant and the controller.

use control::kinematics::{pose_error, Pose};
use control::{
    period_timing, ControlConfig, Controller, Measurement, Model, PlantState, Reference, Torques,
    TrackingLaw,
};

use crate::disturbance::Disturbance;
use crate::metrics::Metrics;
use crate::sensors::Sensors;
use crate::timing::{LoopClock, TimingModel};
use records::TraceRow;

/// Largest plant integration step, s: a quarter of the 1 kHz period.
pub const MAX_PLANT_STEP_S: f64 = 2.5e-4;

/// Plant and controller in lock-step.
#[derive(Debug, Clone)]
pub struct OfflineSim<C = Controller> {
    plant: Model,
    controller: C,
    reference: Reference,
    disturbance: Disturbance,
    tilt_limit: f64,
    state: PlantState,
    t: f64,
    substeps: usize,
    fell_at: Option<f64>,
    sensors: Sensors,
    /// What the controller was handed in the last period (the row holds the truth).
    measured: Measurement,
    /// The computer's timing, when the run is not lock-step.
    timed: Option<Timed>,
}

/// Which step the controller is told a period had.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepRule {
    /// The measured one (`control::period_timing`), as the daemon runs it.
    Measured,
    /// Always the nominal h, whatever the timing: how a controller that ignores its clock
    /// fares, for comparison.
    Nominal,
}

/// A run under a timing model: the loop's clock, the plant's own time in ns, the sensor sample.
#[derive(Debug, Clone)]
struct Timed {
    clock: LoopClock,
    rule: StepRule,
    period_ns: u64,
    /// The plant's time, ns.
    t_ns: u64,
    prev_woke_ns: Option<u64>,
    /// The state at the newest sensor sample (the last grid point).
    sampled: PlantState,
    /// The torques the wheels apply now.
    applied: Torques,
    reference_moving: bool,
}

impl<C: TrackingLaw> OfflineSim<C> {
    /// The robot starts at the origin, at rest, upright (paper §IV). Sensors are perfect.
    pub fn new(
        plant: Model,
        controller: C,
        reference: Reference,
        disturbance: Disturbance,
        tilt_limit: f64,
    ) -> Self {
        let substeps = ((controller.period() / MAX_PLANT_STEP_S).ceil() as usize).max(2);
        Self {
            plant,
            controller,
            reference,
            disturbance,
            tilt_limit,
            state: PlantState::default(),
            t: 0.0,
            substeps,
            fell_at: None,
            sensors: Sensors::perfect(),
            measured: Measurement::default(),
            timed: None,
        }
    }

    /// Runs under `model`'s timing instead of lock-step: late wake-ups, missed periods, sensor
    /// samples as old as the wake-up is late; the controller is told the step `rule` gives.
    pub fn with_timing(mut self, model: TimingModel, rule: StepRule) -> Self {
        let period_ns = (self.controller.period() * 1e9).round() as u64;
        self.timed = Some(Timed {
            clock: LoopClock::new(model, period_ns),
            rule,
            period_ns,
            t_ns: 0,
            prev_woke_ns: None,
            sampled: self.state,
            applied: Torques::default(),
            reference_moving: false,
        });
        self
    }

    /// Replaces the perfect sensors.
    pub fn with_sensors(mut self, sensors: Sensors) -> Self {
        self.sensors = sensors;
        self
    }

    pub fn state(&self) -> &PlantState {
        &self.state
    }

    pub fn fell_at(&self) -> Option<f64> {
        self.fell_at
    }

    /// The measurement the controller was handed in the last [`OfflineSim::step`]: what a
    /// recording of the daemon holds (noise and latency included), where the row holds the truth.
    pub fn measured(&self) -> &Measurement {
        &self.measured
    }

    /// The true state as the controller's measurement would be with perfect sensors.
    fn measure(&self) -> Measurement {
        measurement_of(&self.state)
    }

    /// One period under the timing model: the plant runs on to the loop's next wake-up under
    /// the torques held since the previous one, then the controller reads the newest sample.
    fn step_timed(&mut self) -> Option<TraceRow> {
        let timed = self.timed.as_mut()?;
        let wake = timed.clock.next_wake();
        self.integrate_to(wake.woke_ns);
        if self.fell_at.is_some() {
            return None;
        }
        let timed = self.timed.as_mut()?;
        let h = self.controller.period();
        let timing = period_timing(timed.prev_woke_ns, wake.woke_ns, timed.period_ns, h);
        timed.prev_woke_ns = Some(wake.woke_ns);
        let (dt, wall_dt) = match timed.rule {
            StepRule::Measured => (timing.dt, timing.wall_dt),
            StepRule::Nominal => (h, h),
        };
        if std::mem::take(&mut timed.reference_moving) {
            self.reference.advance(wall_dt);
        }
        let m = self.sensors.sense(measurement_of(&timed.sampled));
        self.measured = m;
        let r = self.reference.sample();
        let out = self.controller.step_timed(&m, &r, dt);
        timed.reference_moving = true;
        timed.applied = out.applied;
        let t = wake.woke_ns as f64 * 1e-9;
        Some(self.row(t, &r, &out))
    }

    /// Integrates the plant to `to_ns` under the held torques, keeping the state at each grid
    /// point passed as the newest sensor sample.
    fn integrate_to(&mut self, to_ns: u64) {
        let Some(timed) = self.timed.as_mut() else {
            return;
        };
        let dist = self.disturbance;
        while timed.t_ns < to_ns && self.fell_at.is_none() {
            let next_grid = (timed.t_ns / timed.period_ns + 1) * timed.period_ns;
            let end = next_grid.min(to_ns);
            let (t0, span) = (timed.t_ns as f64 * 1e-9, (end - timed.t_ns) as f64 * 1e-9);
            let n = ((span / MAX_PLANT_STEP_S).ceil() as usize).max(1);
            let hs = span / n as f64;
            for j in 0..n {
                self.state =
                    self.plant
                        .rk4_step(&self.state, t0 + j as f64 * hs, hs, timed.applied, |t| {
                            dist.at(t)
                        });
            }
            timed.t_ns = end;
            self.t = end as f64 * 1e-9;
            if end.is_multiple_of(timed.period_ns) {
                timed.sampled = self.state;
            }
            if !self.state.is_finite() || self.state.theta.abs() > self.tilt_limit {
                self.fell_at = Some(self.t);
            }
        }
    }

    /// The row of a period at `t`: the truth now, what the controller computed.
    fn row(&self, t: f64, r: &control::RefSample, out: &control::ControlOutput) -> TraceRow {
        let d = self.disturbance.at(t);
        let s = self.state;
        let truth = measurement_of(&s);
        let error = pose_error(truth.pose, r.pose);
        TraceRow {
            t,
            x_world: s.px,
            y_world: s.py,
            delta: s.delta,
            x_ref: r.pose.x,
            y_ref: r.pose.y,
            delta_ref: r.pose.delta,
            x_e: error.x_e,
            y_e: error.y_e,
            delta_e: error.delta_e,
            v: s.v,
            theta: s.theta,
            theta_dot: s.theta_dot,
            omega: s.omega,
            v_c: out.command.v_c,
            omega_c: out.command.omega_c,
            c_theta: out.applied.c_theta,
            c_delta: out.applied.c_delta,
            tau_right: out.wheels.right,
            tau_left: out.wheels.left,
            d1: d[0],
            d2: d[1],
            d3: d[2],
            d1_hat: out.estimate.d_hat[0],
            d2_hat: out.estimate.d_hat[1],
            d3_hat: out.estimate.d_hat[2],
        }
    }

    /// One control period: measure, control, then integrate the plant over the period.
    /// Returns the row of this period, or `None` once the robot has fallen.
    pub fn step(&mut self) -> Option<TraceRow> {
        if self.fell_at.is_some() {
            return None;
        }
        if self.timed.is_some() {
            return self.step_timed();
        }
        let truth = self.measure();
        let m = self.sensors.sense(truth);
        self.measured = m;
        let r = self.reference.sample();
        let out = self.controller.step(&m, &r);
        let row = self.row(self.t, &r, &out);

        let h = self.controller.period();
        let hs = h / self.substeps as f64;
        let dist = self.disturbance;
        for j in 0..self.substeps {
            let t = self.t + j as f64 * hs;
            self.state = self
                .plant
                .rk4_step(&self.state, t, hs, out.applied, |t| dist.at(t));
        }
        self.reference.advance(h);
        self.t += h;
        if !self.state.is_finite() || self.state.theta.abs() > self.tilt_limit {
            self.fell_at = Some(self.t);
        }
        Some(row)
    }

    /// Runs for `duration` seconds (or until the robot falls), handing each row to `sink`.
    pub fn run(&mut self, duration: f64, mut sink: impl FnMut(&TraceRow)) {
        let h = self.controller.period();
        if self.timed.is_some() {
            // Periods at the times the loop woke, until the last one before `duration`.
            while let Some(row) = self.step().filter(|row| row.t < duration - 0.5 * h) {
                sink(&row);
            }
            return;
        }
        let n = (duration / h).round() as u64;
        for _ in 0..n {
            match self.step() {
                Some(row) => sink(&row),
                None => break,
            }
        }
    }
}

/// A run with the plant and the controller both built from `cfg`, the robot starting at the
/// origin at rest: its rows (one per period, until it falls) and its metrics.
pub fn simulate(
    cfg: &ControlConfig,
    reference: Reference,
    disturbance: Disturbance,
    seconds: f64,
) -> (Vec<TraceRow>, Metrics) {
    let sim = OfflineSim::new(
        Model::new(cfg.robot),
        Controller::from_config(cfg),
        reference,
        disturbance,
        cfg.limits.tilt_rad,
    );
    run_to_end(sim, seconds)
}

/// Runs `sim` for `seconds` (or until the robot falls): its rows and its metrics.
pub fn run_to_end<C: TrackingLaw>(
    mut sim: OfflineSim<C>,
    seconds: f64,
) -> (Vec<TraceRow>, Metrics) {
    let n = (seconds / sim.controller.period()).round() as usize;
    let mut rows = Vec::with_capacity(n);
    sim.run(seconds, |row| rows.push(*row));
    let metrics = Metrics::from_rows(&rows, sim.fell_at());
    (rows, metrics)
}

/// The true state as a controller's measurement with perfect sensors.
fn measurement_of(s: &PlantState) -> Measurement {
    Measurement {
        pose: Pose {
            x: s.px,
            y: s.py,
            delta: s.delta,
        },
        v: s.v,
        theta: s.theta,
        theta_dot: s.theta_dot,
        omega: s.omega,
    }
}
