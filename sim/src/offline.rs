//! The offline simulator core: plant and controller stepped in lock-step, deterministic.
//! The plant is integrated with RK4 at an internal step finer than the control period, the
//! torques held between control updates (zero-order hold, as a drive would). Any
//! [`TrackingLaw`] can be driven; [`Sensors`] adds measurement noise and latency between the
//! plant and the controller.

use control::kinematics::{pose_error, Pose};
use control::{ControlConfig, Controller, Measurement, Model, PlantState, Reference, TrackingLaw};

use crate::disturbance::Disturbance;
use crate::metrics::Metrics;
use crate::sensors::Sensors;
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
        }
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
        let s = &self.state;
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

    /// One control period: measure, control, then integrate the plant over the period.
    /// Returns the row of this period, or `None` once the robot has fallen.
    pub fn step(&mut self) -> Option<TraceRow> {
        if self.fell_at.is_some() {
            return None;
        }
        let truth = self.measure();
        let m = self.sensors.sense(truth);
        self.measured = m;
        let r = self.reference.sample();
        let out = self.controller.step(&m, &r);
        let d = self.disturbance.at(self.t);
        let s = self.state;
        let error = pose_error(truth.pose, r.pose);
        let row = TraceRow {
            t: self.t,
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
        };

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
        let n = (duration / self.controller.period()).round() as u64;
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
